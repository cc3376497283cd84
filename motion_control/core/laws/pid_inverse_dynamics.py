"""Inverse dynamics with an integral term (the lecture's "PID inverse dynamics")."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motion_control.core import kernels
from motion_control.core.gains import Gains, routh_hurwitz
from motion_control.core.laws.base import IntegratingLaw, register
from motion_control.core.model import RobotModel


@register
class PIDInverseDynamics(IntegratingLaw):
    """τ = M(q) y + C(q, q̇) q̇ + g(q),  y = q̈_d + K_v ė + K_p e + K_i ∫e.

    Closed loop e⃛ + K_v ë + K_p ė + K_i e = 0: Hurwitz iff K_i < K_p K_v (checked).

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("pid_inverse_dynamics", robot,
    ...                make_gains(7, kp=100.0, kv=20.0, ki=300.0))
    >>> make_law("pid_inverse_dynamics", robot, make_gains(7, kp=100.0, kv=20.0, ki=2000.0))
    Traceback (most recent call last):
    ...
    motion_control.core.errors.GainError: ...
    """

    name = "pid_inverse_dynamics"

    @classmethod
    def check(cls, gains: Gains) -> None:
        super().check(gains)
        routh_hurwitz(gains.kp, gains.kv, gains.ki)

    def __init__(self, robot: RobotModel, gains: Gains) -> None:
        super().__init__(robot, gains)
        self._y = np.zeros(robot.n)
        self._acceleration = kernels.compiled("joint_acceleration")

    def torque(self, q, v, q_d, v_d, a_d, dt):
        y = self._y
        self._acceleration(q, v, q_d, v_d, a_d, self.kp, self.kv, y)  # q̈_d + K_v ė + K_p e
        y += self.ki * self.integral.add(q_d - q, dt)
        return pin.rnea(self.model, self.data, q, v, y)
