"""PD+ on the lecture's pendulum: track q_d(t) = 0.5 sin(2t) in pybullet, print the error.

    python examples/pd_plus_pendulum.py
"""

import numpy as np
import pinocchio as pin

from motion_control.core.model import RobotModel
from motion_control.core.robots import builtin_urdf_path
from sim_bridge.world import World, WorldConfig

robot = RobotModel.load(robot="pendulum")  # one revolute joint, a point mass at the tip
model, data = robot.model, robot.data
kp, kv = 100.0, 20.0  # N·m/rad, N·m·s/rad

with World(WorldConfig(str(builtin_urdf_path("pendulum")), initial_positions=[0.0])) as world:
    worst = 0.0
    for _ in range(3000):  # 3 s at 1 ms
        t = world.time
        q_d, v_d, a_d = (np.array([x]) for x in (0.5 * np.sin(2 * t), np.cos(2 * t),
                                                 -2 * np.sin(2 * t)))
        q, v, _ = world.state()
        # τ = K_p e + K_v ė + M(q) q̈_d + C(q, q̇) q̇_d + g(q)
        C = pin.computeCoriolisMatrix(model, data, q, v)
        tau = kp * (q_d - q) + kv * (v_d - v) + pin.rnea(model, data, q, v, a_d) + C @ (v_d - v)
        world.step(tau)
        if t > 1.0:
            worst = max(worst, abs(float(q_d[0] - q[0])))
print(f"PD+ pendulum: max |e| after 1 s = {worst:.2e} rad")
