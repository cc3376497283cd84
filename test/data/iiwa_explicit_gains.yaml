# The iiwa parameters the golden bags (test/data/*/) were recorded with, and that the ROS tests
# compute their expected torques from: explicit per-joint gains (K_p = ω² M_ii at the initial pose).
# Users do not need them: config/iiwa.yaml and the derived defaults give every law stable gains.
/**:
  ros__parameters:
    robot: iiwa
    joints: [lbr_iiwa_joint_1, lbr_iiwa_joint_2, lbr_iiwa_joint_3, lbr_iiwa_joint_4,
             lbr_iiwa_joint_5, lbr_iiwa_joint_6, lbr_iiwa_joint_7]
    initial_positions: [0.0, 0.5, 0.0, -1.0, 0.0, 0.8, 0.0]

    # motion_controller (the sim ignores these)
    use_sim_time: true
    controller: inverse_dynamics
    # Model-free laws: K_p = ω² M_ii, K_v = 2ω M_ii at the initial pose, ω = 20 rad/s.
    # (The iiwa wrist's inertia is ~1e-3 kg m²: one kv for all joints would be unstable there.)
    kp: [626.7, 1124.2, 165.6, 214.7, 5.1, 3.5, 0.4]
    kv: [62.67, 112.42, 16.56, 21.47, 0.51, 0.35, 0.04]
    # N m/(rad s) for pid; for pid_inverse_dynamics 1/s³ (must stay < K_p K_v = 2ζω³ = 16000).
    ki: [3760.0, 6744.9, 993.3, 1288.2, 30.3, 21.0, 2.4]
    integral_limit: 0.5
    # These recorded gains (diag-M scaling) fail today's check for pd_plus on joint 3 when a
    # command is held one period (kv[2] = 16.56 must be below 9.4); they were recorded in
    # lockstep, where they are stable. Unchecked here only, so the golden runs replay exactly.
    stability_margin: 0.0
    # Inverse-dynamics family: K_p = ω², K_v = 2ζω.
    natural_frequency: 20.0
    damping_ratio: 1.0
    state_timeout: 0.1
    stale_command: zero

    # sim_bridge: mode (lockstep), time_step (0.001) and injections keep their defaults.

    # Task-space laws (controller: task_pd_gravity, task_inverse_dynamics, se3_inverse_dynamics).
    # 6-D vectors are [x, y, z, rx, ry, rz]: position, then orientation error coordinates.
    task_frame: lbr_iiwa_link_7
    orientation_error: axis_angle  # or euler_zyx (task.euler_method 1|2), quaternion
    task.error_frame: base  # axis_angle/quaternion error expressed in the base or ee frame
    task.natural_frequency: 10.0  # task_inverse_dynamics, se3_inverse_dynamics: K = ω², 2ζω
    # task_pd_gravity: N/m and N m/rad; the light wrist bounds the orientation damping.
    task.kp: [1000.0, 1000.0, 1000.0, 30.0, 30.0, 30.0]
    task.kv: [80.0, 80.0, 80.0, 1.0, 1.0, 1.0]
    task.nullspace_kp: 25.0  # posture q̈₀ = K_p,n (q₀ − q) − K_v,n q̇ in the null space
    task.nullspace_kv: 10.0
    task.damping: 0.05  # λ_max of the damped inverse, used below the manipulability threshold
    task.manipulability_threshold: 0.01
