"""PD laws with model compensation: feedforward, gravity compensation, PD+."""

from __future__ import annotations

import pinocchio as pin

from motion_control.laws.base import ControlLaw, register


@register
class PDFeedforward(ControlLaw):
    """τ = K_p e + K_v ė + M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + g(q_d).

    The feedforward is RNEA along the reference: rnea(q_d, q̇_d, q̈_d).
    """

    name = "pd_feedforward"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        ff = pin.rnea(self.m, self.d, q_d, v_d, a_d)
        return self.kp * (q_d - q) + self.kv * (v_d - v) + ff


@register
class PDGravity(ControlLaw):
    """τ = K_p e + K_v ė + g(q)."""

    name = "pd_gravity"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        g = pin.computeGeneralizedGravity(self.m, self.d, q)
        return self.kp * (q_d - q) + self.kv * (v_d - v) + g


@register
class PDPlus(ControlLaw):
    """τ = K_p e + K_v ė + M(q) q̈_d + C(q, q̇) q̇_d + g(q).

    Computed as rnea(q, q̇, q̈_d) + C(q, q̇)(q̇_d − q̇), with C the Christoffel matrix for which
    Ṁ − 2C is skew-symmetric (the property PD+'s Lyapunov proof uses).
    """

    name = "pd_plus"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        ed = v_d - v
        C = pin.computeCoriolisMatrix(self.m, self.d, q, v)
        corr = C @ ed
        return pin.rnea(self.m, self.d, q, v, a_d) + corr + self.kp * (q_d - q) + self.kv * ed
