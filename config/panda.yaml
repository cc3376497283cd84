# motion_control parameters for the Franka panda (pybullet_data franka_panda/panda.urdf).
# The fingers are not controlled: locked in the controller's reduced model, held by the sim.
# Load with: --ros-args --params-file config/panda.yaml; -p after it overrides any value.
/**:
  ros__parameters:
    robot: panda
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
             panda_joint6, panda_joint7]
    initial_positions: [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]

    # motion_controller (the sim ignores these)
    use_sim_time: true
    controller: inverse_dynamics
    kp: [773.3, 1145.4, 833.3, 673.8, 329.2, 294.8, 240.0]
    kv: [77.33, 114.54, 83.33, 67.38, 32.92, 29.48, 24.0]
    ki: [4639.8, 6872.5, 5000.0, 4042.6, 1975.3, 1769.1, 1440.0]
    integral_limit: 0.5
    natural_frequency: 20.0
    damping_ratio: 1.0
    state_timeout: 0.1
    stale_command: zero

    # sim_bridge: mode (lockstep), time_step (0.001) and injections keep their defaults.
