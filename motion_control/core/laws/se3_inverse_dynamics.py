"""SE(3) inverse dynamics in the end-effector frame (the lecture's geometric task law)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from motion_control.core import kernels
from motion_control.core.errors import GainError
from motion_control.core.gains import Gains
from motion_control.core.laws.base import Integrator, register
from motion_control.core.laws.task_base import LOCAL, TaskConfig, TaskLaw
from motion_control.core.model import RobotModel


@register
class SE3InverseDynamics(TaskLaw):
    """τ = Jᵀ(Λ y + η),  y = d/dt([Ad_{T⁻¹T_d}] 𝒱_d) + K_p X_e + K_v 𝒱_e (+ K_i ∫X_e),
    X_e = log(T⁻¹ T_d),  𝒱_e = [Ad_{T⁻¹T_d}] 𝒱_d − 𝒱,  all in the EE frame (J the body
    Jacobian, 𝒱 the body twist).

    d/dt([Ad_{T_e}] 𝒱_d) = [Ad_{T_e}] 𝒱̇_d − ad_𝒱([Ad_{T_e}] 𝒱_d), T_e = T⁻¹T_d.
    Λ = (J M⁻¹ Jᵀ)⁻¹ and η = Λ(J M⁻¹ h − J̇ q̇) are the task-space inertia and bias, so that
    𝒱̇ = y. Computed as τ = h + M q̈₀ + JᵀΛ(y − J̇q̇ − J q̈₀): equal to the seed's form when J
    is square (Jᵀ Λ J M⁻¹ = I); on a redundant arm the extra terms are the null-space posture
    and the null-space part of h (the elbow's own gravity). Near a singularity
    Λ = (J M⁻¹ Jᵀ + λ² I)⁻¹.

    >>> import numpy as np
    >>> from motion_control.core import settings
    >>> from motion_control.core.model import RobotModel
    >>> robot = RobotModel.load(robot="iiwa")
    >>> law = settings.build(robot, {"controller": "se3_inverse_dynamics"}).law  # derived gains
    >>> q, z, z6 = robot.lower * 0 + 0.3, robot.lower * 0, np.zeros(6)
    >>> law.hold_posture(q)  # the null-space posture: where the arm is
    >>> tau = law.torque(q, z, law.pose(q), z6, z6, dt=0.001)  # at rest on the target pose
    >>> bool(abs(tau - robot.gravity(q)).max() < 1e-9)  # nothing but gravity
    True
    """

    name = "se3_inverse_dynamics"

    def __init__(self, robot: RobotModel, gains: Gains, task: TaskConfig) -> None:
        super().__init__(robot, gains, task)
        self.integrates = bool((self.tki > 0).any())
        if self.integrates:  # per axis s³ + K_v s² + K_p s + K_i: Hurwitz iff K_i < K_p K_v
            bad = np.flatnonzero(self.tki >= self.tkp * self.tkv)
            if bad.size:
                i = int(bad[0])
                raise GainError(f"se3_inverse_dynamics needs task.ki < task.kp task.kv on every "
                                f"axis (Routh-Hurwitz); axis {i}: {self.tki[i]:g} >= "
                                f"{self.tkp[i] * self.tkv[i]:g}")
        self.integral = Integrator(task.gains.integral_limit)

    def reset(self) -> None:
        self.integral.reset()

    def torque(self, q, v, T_d, V_d, A_d, dt):
        model, data, fid = self.model, self.data, self.fid
        pin.forwardKinematics(model, data, q, v, self._zero)
        T = pin.updateFramePlacement(model, data, fid)
        pin.computeJointJacobians(model, data)
        J = self.jacobian = pin.getFrameJacobian(model, data, fid, LOCAL)
        drift = pin.getFrameAcceleration(model, data, fid, LOCAL).vector  # J̇q̇ (body)
        Te = T.actInv(T_d)
        X_e = pin.log6(Te).vector
        ki_term = self.tki * self.integral.add(X_e, dt) if self.integrates else self._zero6
        kernels.se3_inverse_dynamics_torque(
            self._params(q), Te.action, X_e, J, drift, T_d.rotation, q, v, V_d, A_d, ki_term,
            pin.computeMinverse(model, data, q), self._out)
        return self._result + pin.rnea(model, data, q, v, self._qdd0)

    def task_dynamics(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Λ (6, 6), η (6,)) in the EE frame: Λ = (J M⁻¹ Jᵀ)⁻¹, η = Λ(J M⁻¹ h − J̇ q̇)."""
        _, J, _, drift = self._kinematics(q, v, LOCAL)
        J, drift = J.copy(), drift.copy()
        M = pin.crba(self.model, self.data, q)
        h = pin.nonLinearEffects(self.model, self.data, q, v)
        Minv_JT = np.linalg.solve(M, J.T)
        Lam = np.linalg.inv(J @ Minv_JT)
        return Lam, Lam @ (Minv_JT.T @ h - drift)
