"""Task space PD with gravity compensation (the lecture's task-space Method 2, PD)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motion_control.core import kernels
from motion_control.core.laws.base import register
from motion_control.core.laws.task_base import LWA, TaskLaw


@register
class TaskPDGravity(TaskLaw):
    """τ = J_aᵀ(q)(K_p e − K_v ẋ) + g(q),  e = x_d − x,  ẋ = J_a q̇  (regulation).

    J_a = diag(I, B) J_g with B the orientation representation's rate matrix, so
    J_aᵀ f = J_gᵀ [f_p; Bᵀ f_R]. The reference twist is not used (the seed's law regulates to a
    constant pose). On a redundant arm τ += N M q̈₀, N = I − Jᵀ(J Jᵀ + λ²I)⁻¹ J, which does not
    disturb the task equilibrium (N τ lies in the null space of J).

    >>> import numpy as np
    >>> from motion_control.core import settings
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = settings.build(robot, {"controller": "task_pd_gravity"}).law  # derived gains
    >>> q, z, z6 = robot.lower * 0 + 0.3, robot.lower * 0, np.zeros(6)
    >>> law.hold_posture(q)  # the null-space posture: where the arm is
    >>> tau = law.torque(q, z, law.pose(q), z6, z6, dt=0.001)  # at rest on the target pose
    >>> bool(abs(tau - robot.gravity(q)).max() < 1e-9)  # nothing but gravity
    True
    """

    name = "task_pd_gravity"

    def torque(self, q, v, T_d, V_d, A_d, dt):
        model, data, fid = self.model, self.data, self.fid
        pin.forwardKinematics(model, data, q, v)
        T = pin.updateFramePlacement(model, data, fid)
        pin.computeJointJacobians(model, data)
        J = self.jacobian = pin.getFrameJacobian(model, data, fid, LWA)
        V = pin.getFrameVelocity(model, data, fid, LWA).vector
        g = pin.computeGeneralizedGravity(model, data, q)
        M = pin.crba(model, data, q) if self.redundant else self._no_mass
        kernels.task_pd_gravity_torque(self._params(q), T.homogeneous, T_d.homogeneous, J, V,
                                       q, v, g, M, self._out)
        return self._result

    _no_mass = np.zeros((0, 0))  # M is used only on a redundant arm
