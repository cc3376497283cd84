"""Task-space inverse dynamics with an analytic Jacobian (the lecture's Method 2)."""

from __future__ import annotations

import pinocchio as pin

from motion_control.core import kernels
from motion_control.core.laws.base import register
from motion_control.core.laws.task_base import LWA, TaskLaw


@register
class TaskInverseDynamics(TaskLaw):
    """τ = M(q) y + C(q, q̇) q̇ + g(q),  y = J_a⁻¹(ẍ_d + K_v ė + K_p e − J̇_a q̇).

    Computed as y = J_g⁻¹([p̈*; ω̇*] − J̇_g q̇), p̈* = p̈_d + K_v ė_p + K_p e_p and ω̇* the
    orientation representation's angular acceleration (see motion_control.core.orientation): the
    same y, since J_a = diag(I, B) J_g. With J_g⁻¹ exact the closed loop is
    ë + K_v ė + K_p e = 0 in the chosen error coordinates. On a redundant arm
    y = q̈₀ + J⁺(a − J̇q̇ − J q̈₀): the task exactly, the posture in the null space.

    >>> import numpy as np
    >>> from motion_control.core import settings
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = settings.build(robot, {"controller": "task_inverse_dynamics"}).law  # derived gains
    >>> q, z, z6 = robot.lower * 0 + 0.3, robot.lower * 0, np.zeros(6)
    >>> law.hold_posture(q)  # the null-space posture: where the arm is
    >>> tau = law.torque(q, z, law.pose(q), z6, z6, dt=0.001)  # at rest on the target pose
    >>> bool(abs(tau - robot.gravity(q)).max() < 1e-9)  # nothing but gravity
    True
    """

    name = "task_inverse_dynamics"

    def torque(self, q, v, T_d, V_d, A_d, dt):
        model, data, fid = self.model, self.data, self.fid
        pin.forwardKinematics(model, data, q, v, self._zero)
        T = pin.updateFramePlacement(model, data, fid)
        pin.computeJointJacobians(model, data)
        J = self.jacobian = pin.getFrameJacobian(model, data, fid, LWA)
        drift = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector  # J̇q̇
        kernels.task_inverse_dynamics_acceleration(self._params(q), T.homogeneous,
                                                   T_d.homogeneous, J, drift, q, v, V_d, A_d,
                                                   self._out)
        return pin.rnea(model, data, q, v, self._result)
