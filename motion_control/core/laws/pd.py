"""PD independent joint control (the lecture's "PD control")."""

from __future__ import annotations

from motion_control.core.laws.base import ControlLaw, register


@register
class PD(ControlLaw):
    """τ = K_p e + K_v ė,  e = q_d − q.

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("pd", robot, make_gains(7, kp=100.0, kv=20.0))
    >>> q, z = robot.lower * 0, robot.lower * 0
    >>> law.torque(q, z, q + 0.01, z, z, dt=0.001)[:2]  # K_p · 0.01 rad
    array([1., 1.])
    """

    name = "pd"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        return self.kp * (q_d - q) + self.kv * (v_d - v)
