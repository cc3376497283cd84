"""Model-free laws: PD and PID independent joint control."""

from __future__ import annotations

from motion_control.laws.base import ControlLaw, IntegratingLaw, register


@register
class PD(ControlLaw):
    """τ = K_p e + K_v ė,  e = q_d − q."""

    name = "pd"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        return self.kp * (q_d - q) + self.kv * (v_d - v)


@register
class PID(IntegratingLaw):
    """τ = K_p e + K_v ė + K_i ∫₀ᵗ e dt."""

    name = "pid"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        e = q_d - q
        return self.kp * e + self.kv * (v_d - v) + self.ki * self.integral.add(e, dt)



