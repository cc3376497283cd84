# motion_control parameters for the UFactory xArm 6 (pybullet_data xarm/xarm6_robot.urdf).
# Six joints: the task-space laws run exactly as the seed writes them (J square).
# Load with: --ros-args --params-file config/xarm6.yaml; -p after it overrides any value.
/**:
  ros__parameters:
    robot: xarm6
    joints: [joint1, joint2, joint3, joint4, joint5, joint6]
    initial_positions: [0.0, 0.2, -1.6, 0.0, 1.2, 0.0]

    # motion_controller (the sim ignores these)
    use_sim_time: true
    controller: task_inverse_dynamics
    # Model-free joint laws: K_p = ω² M_ii, K_v = 2ω M_ii at the initial pose, ω = 20 rad/s.
    kp: [271.67, 431.92, 152.59, 1.58, 3.35, 0.03]
    kv: [27.167, 43.192, 15.259, 0.158, 0.335, 0.003]
    ki: 0.0
    integral_limit: 0.5
    natural_frequency: 20.0
    damping_ratio: 1.0
    state_timeout: 0.1
    stale_command: zero

    task_frame: link6
    orientation_error: axis_angle
    task.error_frame: base
    task.natural_frequency: 10.0
    # task_pd_gravity: the wrist (link6 8e-5 kg m²) takes little orientation damping at 1 kHz.
    task.kp: [300.0, 300.0, 300.0, 2.0, 2.0, 2.0]
    task.kv: [50.0, 50.0, 50.0, 0.1, 0.1, 0.1]
    task.damping: 0.05
    task.manipulability_threshold: 0.01
