"""The inverse-dynamics (computed-torque) family: exact, approximate, and with an integrator."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motion_control.gains import Gains, routh_hurwitz
from motion_control.laws.base import ControlLaw, IntegratingLaw, register
from motion_control.model import Mismatch, RobotModel


@register
class InverseDynamics(ControlLaw):
    """τ = M(q) y + C(q, q̇) q̇ + g(q),  y = q̈_d + K_v ė + K_p e.

    One RNEA: rnea(q, q̇, y). The closed loop is ë + K_v ė + K_p e = 0.
    """

    name = "inverse_dynamics"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        y = self.kp * (q_d - q)
        y += self.kv * (v_d - v)
        y += a_d
        return pin.rnea(self.m, self.d, q, v, y)


@register
class ApproximateInverseDynamics(ControlLaw):
    """τ = M̂(q) y + ĥ(q, q̇),  y = q̈_d + K_v ė + K_p e.

    M̂, ĥ come from the model changed by a ``Mismatch`` (mass scale, payload, Coriolis
    dropped: ĥ = ĝ(q)). rnea on the changed model gives M̂ y + ĥ in one call.
    """

    name = "approximate_inverse_dynamics"

    def __init__(self, model: RobotModel, gains: Gains, mismatch: Mismatch | None = None) -> None:
        super().__init__(model, gains)
        self.mismatch = mismatch or Mismatch()
        approx = model.with_mismatch(self.mismatch)
        self.m, self.d = approx.model, approx.data
        self._zero = np.zeros(model.n)

    def torque(self, q, v, q_d, v_d, a_d, dt):
        y = self.kp * (q_d - q)
        y += self.kv * (v_d - v)
        y += a_d
        return pin.rnea(self.m, self.d, q, self._zero if self.mismatch.drop_coriolis else v, y)


@register
class PIDInverseDynamics(IntegratingLaw):
    """τ = M(q) y + C(q, q̇) q̇ + g(q),  y = q̈_d + K_v ė + K_p e + K_i ∫e.

    Closed loop e⃛ + K_v ë + K_p ė + K_i e = 0: Hurwitz iff K_i < K_p K_v (checked).
    """

    name = "pid_inverse_dynamics"

    @classmethod
    def check(cls, gains: Gains) -> None:
        super().check(gains)
        routh_hurwitz(gains.kp, gains.kv, gains.ki)

    def torque(self, q, v, q_d, v_d, a_d, dt):
        e = q_d - q
        y = self.kp * e
        y += self.kv * (v_d - v)
        y += a_d
        y += self.ki * self.integral.add(e, dt)
        return pin.rnea(self.m, self.d, q, v, y)
