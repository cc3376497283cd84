# An example for: send_trajectory --file config/trajectory_example.yaml
# Fields as in trajectory_msgs/JointTrajectory; velocities/accelerations optional (same in every
# point); time_from_start in seconds. Joints not listed keep their current reference.
joint_names: [lbr_iiwa_joint_2, lbr_iiwa_joint_4, lbr_iiwa_joint_6]
points:
  - positions: [0.7, -1.3, 1.0]
    time_from_start: 1.5
  - positions: [0.3, -0.8, 0.6]
    time_from_start: 3.0
  - positions: [0.5, -1.0, 0.8]
    time_from_start: 4.0
