"""sim_bridge: the pybullet simulator that stands in for the hardware."""
