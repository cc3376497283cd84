"""PD with gravity compensation (the lecture's "PD + gravity compensation")."""

from __future__ import annotations

import pinocchio as pin

from motion_control.core.laws.base import ControlLaw, register


@register
class PDGravity(ControlLaw):
    """τ = K_p e + K_v ė + g(q).

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("pd_gravity", robot, make_gains(7, kp=100.0, kv=20.0))
    >>> q, z = robot.lower * 0 + 0.3, robot.lower * 0
    >>> bool(abs(law.torque(q, z, q, z, z, dt=0.001) - robot.gravity(q)).max() < 1e-12)
    True
    """

    name = "pd_gravity"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        return self.kp * (q_d - q) + self.kv * (v_d - v) + g
