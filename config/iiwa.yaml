# motion_control parameters for the KUKA iiwa (pybullet_data kuka_iiwa/model.urdf).
# Load with: --ros-args --params-file config/iiwa.yaml; -p after it overrides any value.
# Only what differs from the defaults: every gain is derived from natural_frequency (20 rad/s)
# and damping_ratio (1) at the configuration the law starts from, and checked (README "Gains").
/**:
  ros__parameters:
    robot: iiwa
    # sim_bridge: start away from the straight-up singularity, with a real gravity load
    initial_positions: [0.0, 0.5, 0.0, -1.0, 0.0, 0.8, 0.0]
    # motion_controller: run on the simulator's clock
    use_sim_time: true
