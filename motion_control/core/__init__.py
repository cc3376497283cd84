"""The pure core: models, control laws, references, checks and the controller's behaviour.

Nothing here imports rclpy or a ROS message package (test/test_layout.py enforces it), so
every part runs and is tested in-process: ``motion_control.ros`` only decodes messages into
these types and publishes what they return.
"""
