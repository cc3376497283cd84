"""PID independent joint control (the lecture's "PID control")."""

from __future__ import annotations

from motion_control.core.laws.base import IntegratingLaw, register


@register
class PID(IntegratingLaw):
    """τ = K_p e + K_v ė + K_i ∫₀ᵗ e dt,  e = q_d − q (∫e clamped to ±integral_limit).

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("pid", robot, make_gains(7, kp=100.0, kv=20.0, ki=50.0))
    >>> z = robot.lower * 0
    >>> law.torque(z, z, z + 0.01, z, z, dt=0.1)[:2]  # K_p e + K_i e dt
    array([1.05, 1.05])
    """

    name = "pid"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        e = q_d - q
        return self.kp * e + self.kv * (v_d - v) + self.ki * self.integral.add(e, dt)
