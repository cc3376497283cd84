"""PD+ (Paden and Panja): PD plus the full model along the measured state."""

from __future__ import annotations

import pinocchio as pin

from motion_control.core.laws.base import ControlLaw, register


@register
class PDPlus(ControlLaw):
    """τ = K_p e + K_v ė + M(q) q̈_d + C(q, q̇) q̇_d + g(q).

    With C the Christoffel matrix (Ṁ − 2C skew-symmetric, the property PD+'s Lyapunov proof
    uses), M q̈_d + C q̇_d + g = rnea(q, q̇, q̈_d) + C (q̇_d − q̇): one RNEA and one C(q, q̇).

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("pd_plus", robot, make_gains(7, kp=100.0, kv=20.0))
    >>> q, v, a = robot.lower * 0 + 0.3, robot.lower * 0 + 0.5, robot.lower * 0 + 1.0
    >>> expected = robot.mass_matrix(q) @ a + robot.coriolis_matrix(q, v) @ v + robot.gravity(q)
    >>> bool(abs(law.torque(q, v, q, v, a, dt=0.001) - expected).max() < 1e-10)
    True
    """

    name = "pd_plus"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        C = pin.computeCoriolisMatrix(self.model, self.data, q, v)
        model_terms = pin.rnea(self.model, self.data, q, v, a_d) + C @ (v_d - v)
        return self.kp * (q_d - q) + self.kv * (v_d - v) + model_terms
