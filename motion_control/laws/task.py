"""Task-space laws: PD + gravity, inverse dynamics with an analytic Jacobian, SE(3) inverse
dynamics. The reference is the pose of ``task_frame``: T_d (a pin.SE3), the twist V_d (6,) and
acceleration A_d (6,) as [ṗ_d; ω_d] and [p̈_d; ω̇_d] in the base frame (6-D vectors are
linear first, then angular, as in Pinocchio and geometry_msgs/Twist).

Small-matrix products use ndarray.dot: at these sizes it costs half of ``@`` here.

The seed assumes a non-redundant arm away from singularities. Here J⁻¹ is applied as
Jᵀ(J Jᵀ + λ² I)⁻¹ with λ = 0 above the manipulability threshold w₀ (so a 6-DoF arm runs the
seed's laws exactly) and λ² = λ_max²(1 − w/w₀)² below it; a 7-DoF arm adds a joint posture
acceleration q̈₀ = K_p,n(q₀ − q) − K_v,n q̇ in the null space of J.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin

from motion_control.errors import GainError, ModelError
from motion_control.gains import Gains, per_joint, positive
from motion_control.laws.base import ControlLaw, Integrator, register
from motion_control.model import RobotModel
from motion_control.orientation import AxisAngle, OrientationRep
from motion_control.task_space import (
    cross,
    damped_solve,
    manipulability,
    manipulability_damping,
    motion_cross,
    spd_solve,
)

LWA, LOCAL = pin.LOCAL_WORLD_ALIGNED, pin.LOCAL
TASK_DIM = 6


@dataclass(frozen=True)
class TaskGains:
    """Diagonal 6-D gains [x, y, z, rx, ry, rz], each (6,); integral_limit bounds |∫X_e|."""

    kp: np.ndarray
    kv: np.ndarray
    ki: np.ndarray
    integral_limit: np.ndarray


def make_task_gains(kp=100.0, kv=20.0, ki=0.0, natural_frequency=None, damping_ratio=1.0,
                    integral_limit=np.inf) -> TaskGains:
    """Validated 6-D gains (one value or six); ω, ζ give K_p = ω², K_v = 2ζω when ω is set."""
    kp_v = positive("task.kp", per_joint("task.kp", kp, TASK_DIM), "K_p")
    kv_v = positive("task.kv", per_joint("task.kv", kv, TASK_DIM), "K_v")
    zeta = positive("task.damping_ratio",
                    per_joint("task.damping_ratio", damping_ratio, TASK_DIM), "ζ")
    if natural_frequency is not None and np.any(np.asarray(natural_frequency, dtype=float) != 0):
        omega = positive("task.natural_frequency",
                         per_joint("task.natural_frequency", natural_frequency, TASK_DIM), "ω")
        kp_v, kv_v = omega**2, 2.0 * zeta * omega
    ki_v = per_joint("task.ki", ki, TASK_DIM)
    if (ki_v < 0).any():
        raise GainError(f"task.ki must be >= 0, got {ki_v.tolist()}")
    lim = per_joint("task.integral_limit", integral_limit, TASK_DIM, allow_inf=True)
    if (lim <= 0).any():
        raise GainError(f"task.integral_limit must be positive, got {lim.tolist()}")
    return TaskGains(kp_v, kv_v, ki_v, lim)


def make_nullspace_gains(kp, kv, n: int) -> tuple[np.ndarray, np.ndarray]:
    """K_p,n and K_v,n (n,) each (one value or one per joint), both >= 0 (0: no posture)."""
    nkp = per_joint("task.nullspace_kp", kp, n)
    nkv = per_joint("task.nullspace_kv", kv, n)
    if (nkp < 0).any() or (nkv < 0).any():
        raise GainError(f"task.nullspace_kp and task.nullspace_kv must be >= 0, got "
                        f"{nkp.tolist()} and {nkv.tolist()}")
    return nkp, nkv


@dataclass(frozen=True)
class TaskConfig:
    """What a task law needs besides the joint gains.

    frame: the end-effector frame; gains: 6-D; orientation: the error representation (analytic
    laws); nullspace_kp, nullspace_kv (n,): posture gains (1/s², 1/s); posture (n,) or None
    (None: hold the configuration the law starts from); damping λ_max and
    manipulability_threshold w₀ of the damped inverse.
    """

    frame: str
    gains: TaskGains
    orientation: OrientationRep
    nullspace_kp: np.ndarray
    nullspace_kv: np.ndarray
    posture: np.ndarray | None = None
    damping: float = 0.05
    manipulability_threshold: float = 0.01


def default_task_config(model: RobotModel, frame: str, **kw) -> TaskConfig:
    """A TaskConfig with the package defaults (ω = 10 rad/s, critically damped; axis-angle)."""
    kw.setdefault("gains", make_task_gains(natural_frequency=10.0))
    kw.setdefault("orientation", AxisAngle("base"))
    kw.setdefault("nullspace_kp", np.full(model.n, 25.0))
    kw.setdefault("nullspace_kv", np.full(model.n, 10.0))
    return TaskConfig(frame=frame, **kw)


class TaskLaw(ControlLaw):
    """A law on the pose of ``task.frame``: torque(q, q̇, T_d, V_d, A_d, dt).

    After each torque() call: ``error`` and ``error_rate`` (6,) = [e_p; e_R], [ė_p; ė_R],
    ``manipulability`` w = sqrt(det J Jᵀ) and ``damping_sq`` λ² used.
    """

    space: ClassVar[str] = "task"

    def __init__(self, model: RobotModel, gains: Gains, task: TaskConfig) -> None:
        super().__init__(model, gains)
        if model.n < TASK_DIM:
            raise ModelError(f"{self.name} controls a 6-D pose; the model has only {model.n} "
                             f"joints")
        self.fid = model.frame_id(task.frame)
        self.task = task
        g = task.gains
        self.tkp, self.tkv, self.tki = g.kp, g.kv, g.ki
        self.redundant = model.n > TASK_DIM
        self.nkp, self.nkv = make_nullspace_gains(task.nullspace_kp, task.nullspace_kv, model.n)
        self.posture = (None if task.posture is None
                        else per_joint("task.posture", task.posture, model.n).copy())
        self._posture_given = task.posture is not None
        self.error = np.zeros(TASK_DIM)
        self.error_rate = np.zeros(TASK_DIM)
        self.manipulability = np.nan
        self.damping_sq = 0.0
        self.jacobian = np.zeros((TASK_DIM, model.n))
        self._zero = np.zeros(model.n)
        self._zero6 = np.zeros(TASK_DIM)

    def hold_posture(self, q: np.ndarray) -> None:
        """Make q (n,) the null-space posture unless ``task.posture`` fixed one."""
        if not self._posture_given:
            self.posture = np.array(q, dtype=float)

    def pose(self, q: np.ndarray) -> pin.SE3:
        """T(q), the pose of the task frame in the base frame (a copy)."""
        pin.forwardKinematics(self.m, self.d, q)
        return pin.SE3(pin.updateFramePlacement(self.m, self.d, self.fid))

    def _kinematics(self, q, v, reference):
        """Forward kinematics with q̈ = 0: (T, J, V, J̇ q̇) of the task frame in ``reference``
        (for LWA: V = [ṗ; ω], J̇q̇ the classical acceleration [p̈; ω̇] at q̈ = 0)."""
        m, d, fid = self.m, self.d, self.fid
        pin.forwardKinematics(m, d, q, v, self._zero)
        T = pin.updateFramePlacement(m, d, fid)
        pin.computeJointJacobians(m, d)
        J = pin.getFrameJacobian(m, d, fid, reference)
        V = J.dot(v)
        if reference == LWA:
            drift = pin.getFrameClassicalAcceleration(m, d, fid, LWA).vector
        else:
            drift = pin.getFrameAcceleration(m, d, fid, LOCAL).vector
        self.jacobian = J
        return T, J, V, drift

    def _posture_acceleration(self, q, v) -> np.ndarray:
        """q̈₀ = K_p,n (q₀ − q) − K_v,n q̇ (n,) on a redundant arm, else 0."""
        if not self.redundant:
            return self._zero
        if self.posture is None:
            self.posture = np.array(q, dtype=float)
        qdd0 = self.nkp * (self.posture - q)
        qdd0 -= self.nkv * v
        return qdd0

    def _solve(self, J, b) -> np.ndarray:
        """x = Jᵀ (J Jᵀ + λ² I)⁻¹ b (n,): J⁻¹ b on a 6-DoF arm away from singularities."""
        x, self.manipulability, self.damping_sq = damped_solve(
            J.dot(J.T), b, self.task.manipulability_threshold, self.task.damping)
        return x.dot(J)


@register
class TaskPDGravity(TaskLaw):
    """τ = J_aᵀ(q)(K_p e − K_v ẋ) + g(q),  e = x_d − x,  ẋ = J_a q̇  (regulation).

    J_a = diag(I, B) J_g with B the orientation representation's rate matrix, so
    J_aᵀ f = J_gᵀ [f_p; Bᵀ f_R]. The reference twist is not used (the seed's law regulates to a
    constant pose). On a redundant arm τ += N M q̈₀, N = I − Jᵀ(J Jᵀ + λ²I)⁻¹ J, which does not
    disturb the task equilibrium (N τ lies in the null space of J).
    """

    name = "task_pd_gravity"

    def torque(self, q, v, T_d, V_d, A_d, dt):
        m, d, fid = self.m, self.d, self.fid
        pin.forwardKinematics(m, d, q, v)
        T = pin.updateFramePlacement(m, d, fid)
        pin.computeJointJacobians(m, d)
        J = pin.getFrameJacobian(m, d, fid, LWA)
        self.jacobian = J
        V = pin.getFrameVelocity(m, d, fid, LWA).vector
        orient = self.task.orientation
        e, de, _ = orient.evaluate6(T, V, T_d, self._zero6, self._zero6, self.tkp, self.tkv)
        f = self.tkp * e
        f += self.tkv * de  # K_p e − K_v ẋ: ė = −ẋ for a constant target
        f[3:] = orient.rate_matrix(T.rotation, T_d.rotation).T.dot(f[3:])
        tau = f.dot(J)
        tau += pin.computeGeneralizedGravity(m, d, q)
        self.error, self.error_rate = e, de
        if self.redundant:
            tau0 = pin.crba(m, d, q).dot(self._posture_acceleration(q, v))
            tau0 -= self._solve(J, J.dot(tau0))
            tau += tau0
        else:
            self.manipulability = abs(float(np.linalg.det(J)))
        return tau


@register
class TaskInverseDynamics(TaskLaw):
    """τ = M(q) y + C(q, q̇) q̇ + g(q),  y = J_a⁻¹(ẍ_d + K_v ė + K_p e − J̇_a q̇).

    Computed as y = J_g⁻¹([p̈*; ω̇*] − J̇_g q̇), p̈* = p̈_d + K_v ė_p + K_p e_p and ω̇* the
    orientation representation's angular acceleration (see motion_control.orientation): the
    same y, since J_a = diag(I, B) J_g. With J_g⁻¹ exact the closed loop is
    ë + K_v ė + K_p e = 0 in the chosen error coordinates. On a redundant arm
    y = q̈₀ + J⁺(a − J̇q̇ − J q̈₀): the task exactly, the posture in the null space.
    """

    name = "task_inverse_dynamics"

    def torque(self, q, v, T_d, V_d, A_d, dt):
        T, J, V, drift = self._kinematics(q, v, LWA)
        e, de, b = self.task.orientation.evaluate6(T, V, T_d, V_d, A_d, self.tkp, self.tkv)
        b -= drift
        self.error, self.error_rate = e, de
        if not self.redundant:
            return pin.rnea(self.m, self.d, q, v, self._solve(J, b))
        qdd0 = self._posture_acceleration(q, v)
        b -= J.dot(qdd0)
        y = self._solve(J, b)
        y += qdd0
        return pin.rnea(self.m, self.d, q, v, y)


def body_twist(R_d: np.ndarray, V_d: np.ndarray, A_d: np.ndarray) -> tuple[np.ndarray, ...]:
    """The desired body twist 𝒱_d = [R_dᵀ ṗ_d; R_dᵀ ω_d] and its derivative
    𝒱̇_d = [R_dᵀ p̈_d − ω_b × v_b; R_dᵀ ω̇_d] (6,) each, from base-frame [ṗ; ω], [p̈; ω̇]."""
    Vb = V_d.reshape(2, 3).dot(R_d)  # rows (R_dᵀ ṗ)ᵀ, (R_dᵀ ω)ᵀ
    dVb = A_d.reshape(2, 3).dot(R_d)
    dVb[0] -= cross(Vb[1], Vb[0])
    return Vb.ravel(), dVb.ravel()


@register
class SE3InverseDynamics(TaskLaw):
    """τ = Jᵀ(Λ y + η),  y = d/dt([Ad_{T⁻¹T_d}] 𝒱_d) + K_p X_e + K_d 𝒱_e (+ K_i ∫X_e),
    X_e = log(T⁻¹ T_d),  𝒱_e = [Ad_{T⁻¹T_d}] 𝒱_d − 𝒱,  all in the EE frame (J the body
    Jacobian, 𝒱 the body twist).

    d/dt([Ad_{T_e}] 𝒱_d) = [Ad_{T_e}] 𝒱̇_d − ad_𝒱([Ad_{T_e}] 𝒱_d), T_e = T⁻¹T_d.
    Λ = (J M⁻¹ Jᵀ)⁻¹ and η = Λ(J M⁻¹ h − J̇ q̇) are the task-space inertia and bias, so that
    𝒱̇ = y. Computed as τ = h + M q̈₀ + JᵀΛ(y − J̇q̇ − J q̈₀): equal to the seed's form when J
    is square (Jᵀ Λ J M⁻¹ = I); on a redundant arm the extra terms are the null-space posture
    and the null-space part of h (the elbow's own gravity). Near a singularity
    Λ = (J M⁻¹ Jᵀ + λ² I)⁻¹.
    """

    name = "se3_inverse_dynamics"

    def __init__(self, model: RobotModel, gains: Gains, task: TaskConfig) -> None:
        super().__init__(model, gains, task)
        self.integrates = bool((self.tki > 0).any())
        if self.integrates:  # per axis s³ + K_d s² + K_p s + K_i: Hurwitz iff K_i < K_p K_d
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
        T, J, V, drift = self._kinematics(q, v, LOCAL)
        Vd_b, dVd_b = body_twist(T_d.rotation, V_d, A_d)
        Te = T.actInv(T_d)
        Ad = Te.action  # [Ad_{T⁻¹T_d}] (6, 6)
        X_e = pin.log6(Te).vector
        adv = Ad.dot(Vd_b)
        V_e = adv - V
        y = Ad.dot(dVd_b)
        y -= motion_cross(V, adv)  # − ad_𝒱 [Ad] 𝒱_d
        y += self.tkp * X_e
        y += self.tkv * V_e
        if self.integrates:
            y += self.tki * self.integral.add(X_e, dt)
        self.error, self.error_rate = X_e, V_e
        y -= drift
        qdd0 = self._posture_acceleration(q, v)
        if self.redundant:
            y -= J.dot(qdd0)
        JT = J.T
        w, _ = manipulability(J.dot(JT))
        lam2 = manipulability_damping(w, self.task.manipulability_threshold, self.task.damping)
        self.manipulability, self.damping_sq = w, lam2
        lam_inv = J.dot(pin.computeMinverse(self.m, self.d, q)).dot(JT)  # Λ⁻¹ = J M⁻¹ Jᵀ
        if lam2 > 0.0:
            lam_inv += lam2 * np.eye(TASK_DIM)
        tau = spd_solve(lam_inv, y).dot(J)  # Jᵀ Λ (y − J̇q̇ − J q̈₀)
        tau += pin.rnea(self.m, self.d, q, v, qdd0)
        return tau

    def task_dynamics(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Λ (6, 6), η (6,)) in the EE frame: Λ = (J M⁻¹ Jᵀ)⁻¹, η = Λ(J M⁻¹ h − J̇ q̇)."""
        _, J, _, drift = self._kinematics(q, v, LOCAL)
        J, drift = J.copy(), drift.copy()
        M = pin.crba(self.m, self.d, q)
        h = pin.nonLinearEffects(self.m, self.d, q, v)
        Minv_JT = np.linalg.solve(M, J.T)
        Lam = np.linalg.inv(J @ Minv_JT)
        return Lam, Lam @ (Minv_JT.T @ h - drift)
