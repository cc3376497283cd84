"""Approximate inverse dynamics: computed torque on an imperfect model (M̂, ĥ)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motion_control.core import kernels
from motion_control.core.gains import Gains
from motion_control.core.laws.base import ControlLaw, register
from motion_control.core.model import Mismatch, RobotModel


@register
class ApproximateInverseDynamics(ControlLaw):
    """τ = M̂(q) y + ĥ(q, q̇),  y = q̈_d + K_v ė + K_p e.

    M̂, ĥ come from the model changed by a ``Mismatch`` (mass scale, payload, Coriolis
    dropped: ĥ = ĝ(q)); rnea on the changed model gives M̂ y + ĥ in one call.

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import Mismatch, RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("approximate_inverse_dynamics", robot, make_gains(7, kp=100.0, kv=20.0),
    ...                mismatch=Mismatch(mass_scale=0.5))
    >>> q, z = robot.lower * 0 + 0.3, robot.lower * 0
    >>> bool(abs(law.torque(q, z, q, z, z, dt=0.001) - 0.5 * robot.gravity(q)).max() < 1e-10)
    True
    """

    name = "approximate_inverse_dynamics"

    def __init__(self, robot: RobotModel, gains: Gains, mismatch: Mismatch | None = None) -> None:
        super().__init__(robot, gains)
        self.mismatch = mismatch or Mismatch()
        approx = robot.with_mismatch(self.mismatch)
        self.model, self.data = approx.model, approx.data
        self._zero = np.zeros(robot.n)
        self._y = np.zeros(robot.n)
        self._acceleration = kernels.compiled("joint_acceleration")

    def __repr__(self) -> str:
        return f"{super().__repr__()[:-1]}, {self.mismatch!r})"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        y = self._y
        self._acceleration(q, v, q_d, v_d, a_d, self.kp, self.kv, y)  # q̈_d + K_v ė + K_p e
        v_model = self._zero if self.mismatch.drop_coriolis else v  # ĥ = ĝ(q) without C
        return pin.rnea(self.model, self.data, q, v_model, y)
