"""Model-free laws: PD and PID independent joint control."""

from __future__ import annotations

from motion_control.gains import Gains, require_integral
from motion_control.laws.base import ControlLaw, Integrator, register
from motion_control.model import RobotModel


@register
class PD(ControlLaw):
    """τ = K_p e + K_v ė,  e = q_d − q."""

    name = "pd"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        return self.kp * (q_d - q) + self.kv * (v_d - v)


@register
class PID(ControlLaw):
    """τ = K_p e + K_v ė + K_i ∫₀ᵗ e dt."""

    name = "pid"
    integrates = True

    def __init__(self, model: RobotModel, gains: Gains) -> None:
        super().__init__(model, gains)
        self.integral = Integrator(gains.integral_limit)

    @classmethod
    def check(cls, gains: Gains) -> None:
        require_integral(gains, cls.name)

    def reset(self) -> None:
        self.integral.reset()

    def torque(self, q, v, q_d, v_d, a_d, dt):
        e = q_d - q
        return self.kp * e + self.kv * (v_d - v) + self.ki * self.integral.add(e, dt)



