# An example for: task_to_joint config/task_trajectory_example.yaml --robot iiwa \
#                     --start 0,0.5,0,-1,0,0.8,0 -o /tmp/joint.yaml
# then: send_trajectory --file /tmp/joint.yaml (to any joint trajectory controller).
# The pose of the task frame (default: the robot's end effector) in the base frame; the first
# knot is its pose at --start. Orientation: quaternion x, y, z, w. Optional per point: twist and
# acceleration, [linear; angular] in the base frame.
frame: lbr_iiwa_link_7
points:
  - position: [0.60, 0.05, 0.65]
    orientation: [0.0, 0.9127639, 0.0, 0.4084874]
    time_from_start: 1.0
  - position: [0.55, -0.05, 0.70]
    orientation: [0.0, 0.9659258, 0.0, 0.2588190]
    time_from_start: 2.0
