"""Inverse dynamics control, also called computed torque (the lecture's "inverse dynamics")."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motion_control.core import kernels
from motion_control.core.gains import Gains
from motion_control.core.laws.base import ControlLaw, register
from motion_control.core.model import RobotModel


@register
class InverseDynamics(ControlLaw):
    """τ = M(q) y + C(q, q̇) q̇ + g(q),  y = q̈_d + K_v ė + K_p e.

    One RNEA: rnea(q, q̇, y), y from one compiled call (kernels.joint_acceleration). The
    closed loop is ë + K_v ė + K_p e = 0.

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("inverse_dynamics", robot, make_gains(7, kp=100.0, kv=20.0))
    >>> q, v, z = robot.lower * 0 + 0.3, robot.lower * 0 + 0.5, robot.lower * 0
    >>> y = 100.0 * (z - q) + 20.0 * (z - v)
    >>> expected = robot.mass_matrix(q) @ y + robot.nonlinear_effects(q, v)
    >>> bool(abs(law.torque(q, v, z, z, z, dt=0.001) - expected).max() < 1e-10)
    True
    """

    name = "inverse_dynamics"

    def __init__(self, robot: RobotModel, gains: Gains) -> None:
        super().__init__(robot, gains)
        self._y = np.zeros(robot.n)
        self._acceleration = kernels.compiled("joint_acceleration")

    def torque(self, q, v, q_d, v_d, a_d, dt):
        y = self._y
        self._acceleration(q, v, q_d, v_d, a_d, self.kp, self.kv, y)
        return pin.rnea(self.model, self.data, q, v, y)
