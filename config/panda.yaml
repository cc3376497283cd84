# motion_control parameters for the Franka panda (pybullet_data franka_panda/panda.urdf).
# The fingers are not controlled: locked in the controller's reduced model, held by the sim.
# Load with: --ros-args --params-file config/panda.yaml; -p after it overrides any value.
# Only what differs from the defaults (gains are derived and checked: README "Gains").
/**:
  ros__parameters:
    robot: panda
    # sim_bridge: a common ready pose (joint 4 must stay below 0, its URDF upper limit)
    initial_positions: [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]
    use_sim_time: true
