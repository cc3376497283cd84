"""The ROS shells: nodes that decode messages, call the core and publish (rclpy here only)."""
