# motion_control parameters for the UFactory xArm 6 (pybullet_data xarm/xarm6_robot.urdf).
# Six joints: the task-space laws run exactly as the seed writes them (J square).
# Load with: --ros-args --params-file config/xarm6.yaml; -p after it overrides any value.
# Only what differs from the defaults (gains are derived and checked: README "Gains").
/**:
  ros__parameters:
    robot: xarm6
    # sim_bridge: away from the q = 0 singularity (wrist and elbow aligned)
    initial_positions: [0.0, 0.2, -1.6, 0.0, 1.2, 0.0]
    use_sim_time: true
    # motion_controller: this arm's example is task space
    controller: task_inverse_dynamics
