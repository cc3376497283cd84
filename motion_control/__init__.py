"""motion_control: classic robot-arm motion-control laws on a Pinocchio model.

Pure computation (model, gains, laws, trajectories) lives here free of rclpy; the ROS nodes
are thin shells around it.
"""
