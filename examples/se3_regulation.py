"""SE(3) inverse dynamics: regulate the iiwa's flange to a pose 10 cm and 20° away, print the
remaining pose error ‖log(T⁻¹ T_d)‖.

    python examples/se3_regulation.py
"""

import numpy as np
import pinocchio as pin

from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.laws.task_base import default_task_config
from motion_control.core.loop import ControlLoop
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from sim_bridge.world import World, WorldConfig

iiwa = BUILTIN_ROBOTS["iiwa"]
robot = RobotModel.load(robot="iiwa")
q0 = np.array(iiwa.home)
task = default_task_config(robot, iiwa.task_frame)  # ω = 10 rad/s per axis, critically damped
loop = ControlLoop(make_law("se3_inverse_dynamics", robot, make_gains(robot.n), task=task))
T0 = robot.frame_placement(q0, iiwa.task_frame)
T_d = T0 * pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, np.radians(20)), np.array([0.1, 0.0, 0.0]))
zero = np.zeros(6)

config = WorldConfig(str(builtin_urdf_path("iiwa")), initial_positions=q0.tolist())
with World(config) as world:
    for _ in range(2500):  # 2.5 s
        q, v, _ = world.state()
        world.step(loop.step(q, v, T_d, zero, zero, dt=1e-3))
    T = robot.frame_placement(world.state()[0], iiwa.task_frame)
print(f"SE(3) regulation: pose error {np.linalg.norm(pin.log6(T.actInv(T_d)).vector):.2e}")
