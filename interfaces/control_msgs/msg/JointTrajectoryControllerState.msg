# A joint trajectory controller's state (control_msgs 5.x, Jazzy; same fields).
std_msgs/Header header

string[] joint_names
trajectory_msgs/JointTrajectoryPoint reference  # the set point
trajectory_msgs/JointTrajectoryPoint feedback   # the measured state
trajectory_msgs/JointTrajectoryPoint error      # reference - feedback
trajectory_msgs/JointTrajectoryPoint output     # the command sent

string[] multi_dof_joint_names
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_reference
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_feedback
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_output
# the speed scaling factor the trajectory runs with
float64 speed_scaling_factor
