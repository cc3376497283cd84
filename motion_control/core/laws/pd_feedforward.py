"""PD with feedforward compensation (the lecture's "PD + feedforward")."""

from __future__ import annotations

import pinocchio as pin

from motion_control.core.laws.base import ControlLaw, register


@register
class PDFeedforward(ControlLaw):
    """τ = K_p e + K_v ė + M(q_d) q̈_d + C(q_d, q̇_d) q̇_d + g(q_d).

    The feedforward is the inverse dynamics along the reference: rnea(q_d, q̇_d, q̈_d).

    >>> from motion_control.core.laws import make_law
    >>> from motion_control.core.gains import make_gains
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = make_law("pd_feedforward", robot, make_gains(7, kp=100.0, kv=20.0))
    >>> z = robot.lower * 0
    >>> bool(abs(law.torque(z + 0.1, z, z, z, z, dt=0.001) - (robot.gravity(z) - 10)).max()
    ...      < 1e-12)  # g at the reference, not at q
    True
    """

    name = "pd_feedforward"

    def torque(self, q, v, q_d, v_d, a_d, dt):
        feedforward = pin.rnea(self.model, self.data, q_d, v_d, a_d)
        return self.kp * (q_d - q) + self.kv * (v_d - v) + feedforward
