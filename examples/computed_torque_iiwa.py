"""Computed torque (inverse dynamics) on the iiwa: a 1 s quintic move, through the library's
law and control loop, against pybullet; print the tracking error.

    python examples/computed_torque_iiwa.py
"""

import numpy as np

from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.loop import ControlLoop
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from motion_control.core.trajectory import Point, Reference
from sim_bridge.world import World, WorldConfig

robot = RobotModel.load(robot="iiwa")
q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)
law = make_law("inverse_dynamics", robot, make_gains(robot.n, natural_frequency=20.0))
loop = ControlLoop(law)  # clamps to the URDF effort limits, refuses non-finite torques
reference = Reference(robot.joint_names, q0)
reference.start(robot.joint_names, [Point(q0 + 0.4, (), (), 1.0)], start_time=0.0, now=0.0)

config = WorldConfig(str(builtin_urdf_path("iiwa")), joints=robot.joint_names,
                     initial_positions=q0.tolist())
with World(config) as world:
    worst = 0.0
    for _ in range(1500):
        q, v, _ = world.state()
        q_d, v_d, a_d = reference.sample(world.time)
        world.step(loop.step(q, v, q_d, v_d, a_d, dt=1e-3))  # τ = M(q) y + h(q, q̇)
        worst = max(worst, float(np.abs(q_d - q).max()))
    final = float(np.abs(q0 + 0.4 - world.state()[0]).max())
print(f"computed torque iiwa: max |e| = {worst:.2e} rad, final |e| = {final:.2e} rad")
