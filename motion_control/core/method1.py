"""Task space, Method 1 of the lecture: a task trajectory turned into joint references
(q_d, q̇_d, q̈_d), then any joint-space law. No rclpy.

    q_d(t) = T⁻¹(T_d(t)),   q̇_d = J⁺(q_d) 𝒱_d,   q̈_d = J⁺(q_d) (𝒱̇_d − J̇(q_d) q̇_d)

with 𝒱_d = [ṗ_d; ω_d], 𝒱̇_d = [p̈_d; ω̇_d] in the base frame and J the frame Jacobian in the
base-aligned frame (Pinocchio's LOCAL_WORLD_ALIGNED), so J̇ q̇ is the classical acceleration at
q̈ = 0. On a 6-DoF arm J⁺ = J⁻¹ and these are the lecture's formulas. On a redundant arm q_d is
made unique by a null-space posture, q̇_d = J⁺ 𝒱_d + N K_n (q₀ − q_d), N = I − J⁺ J, and
q̈_d = J⁺(𝒱̇_d − J̇ q̇_d) + N (∂q̇_d/∂q) q̇_d: the exact derivative of that q̇_d (its null-space
part by a central difference along q̇_d), so J q̈_d + J̇ q̇_d = 𝒱̇_d holds exactly.

q_d is the integral of q̇_d (midpoint rule, warm-started sample to sample: no branch jumps),
each sample projected onto FK(q) = T_d by minimum-norm Newton steps, so FK(q_d(t_k)) = T_d(t_k)
to ``TOLERANCE``. The lecture's cheaper variant, ``rates="numerical"``, differentiates the q_d
samples instead (central differences, O(dt²)).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from motion_control.core.errors import MotionControlError
from motion_control.core.task_space import manipulability_damping

LWA = pin.LOCAL_WORLD_ALIGNED
TOLERANCE = 1e-10  # m and rad: the FK residual every sample must reach
NEWTON_STEPS = 20
EPS = 1e-6  # rad: the central difference of the null-space rate along q̇_d
RATES = ("analytic", "numerical")

Sampler = Callable[[float], tuple[pin.SE3, np.ndarray, np.ndarray]]


class Method1Error(MotionControlError):
    """A task trajectory with no joint trajectory inside the limits; nothing was converted."""


@dataclass(frozen=True)
class JointSamples:
    """The joint reference: times t (K,), and q, q̇, q̈ (K, n) at them."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def __repr__(self) -> str:
        return (f"JointSamples({len(self.t)} samples over {self.t[-1] - self.t[0]:.3f} s, "
                f"{self.q.shape[1]} joints)")


class Method1:
    """The conversion for one arm and frame: ``convert`` a sampled task reference.

    robot: a motion_control RobotModel; frame: the task frame; nullspace_kp (n,) K_n (1/s) and
    posture q₀ (n,) for a redundant arm (posture None: the configuration it starts from).

    Example (iiwa, a pose 5 cm lower reached in 1 s)::

        conv = Method1(RobotModel.from_builtin("iiwa"), "lbr_iiwa_link_7")
        samples = conv.convert(task_traj.sample, 0.0, 1.0, 0.005, q_start)
        samples.q[-1]  # FK of it is the last pose to 1e-10
    """

    def __init__(self, robot, frame: str, nullspace_kp: float | np.ndarray = 1.0,
                 posture: np.ndarray | None = None, damping: float = 0.05,
                 manipulability_threshold: float = 0.01) -> None:
        self.robot = robot  # the RobotModel; model, data: its Pinocchio model and own data
        self.model = robot.model
        self.data = self.model.createData()
        self.fid = robot.frame_id(frame)
        self.frame = frame
        self.n = robot.n
        self.redundant = robot.n > 6
        self.kn = np.broadcast_to(np.asarray(nullspace_kp, dtype=float), (robot.n,)).copy()
        self.posture = None if posture is None else np.asarray(posture, dtype=float).copy()
        self.damping, self.threshold = damping, manipulability_threshold

    def __repr__(self) -> str:
        return (f"Method1({self.robot.name}, frame {self.frame}, "
                f"{'redundant: null-space posture' if self.redundant else 'exact J⁻¹'})")

    # ------------------------------------------------------------------ one formula each
    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J(q) (6, n), base-aligned."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.fid, LWA)

    def pinv(self, J: np.ndarray) -> np.ndarray:
        """J⁺ = Jᵀ(J Jᵀ + λ² I)⁻¹ (n, 6): J⁻¹ on a 6-DoF arm, the minimum-norm inverse on 7,
        with λ = 0 while the manipulability w = √det(J Jᵀ) is above the threshold w₀ and
        λ² = λ_max² (1 − w/w₀)² below it, as the task laws (bounded rates near a singularity;
        FK(q_d) = T_d is still demanded of every sample, so a path through one is refused)."""
        JJt = J @ J.T
        w = float(np.sqrt(max(np.linalg.det(JJt), 0.0)))
        lam2 = manipulability_damping(w, self.threshold, self.damping)
        if lam2 > 0.0:
            JJt = JJt + lam2 * np.eye(JJt.shape[0])
        return np.linalg.solve(JJt, J).T

    def rates(self, q: np.ndarray, V: np.ndarray) -> np.ndarray:
        """q̇ = J⁺ 𝒱 + N K_n (q₀ − q) (n,)."""
        J = self.jacobian(q)
        Jp = self.pinv(J)
        v = Jp @ V
        if self.redundant:
            v += (np.eye(self.n) - Jp @ J) @ (self.kn * (self.posture - q))
        return v

    def accelerations(self, q: np.ndarray, v: np.ndarray, V: np.ndarray,
                      A: np.ndarray) -> np.ndarray:
        """q̈ = J⁺(𝒱̇ − J̇ q̇) + N (∂q̇/∂q) q̇ (n,)."""
        model, data = self.model, self.data
        pin.forwardKinematics(model, data, q, v, np.zeros(self.n))
        drift = pin.getFrameClassicalAcceleration(model, data, self.fid, LWA).vector
        J = self.jacobian(q)
        Jp = self.pinv(J)
        a = Jp @ (A - drift)
        if self.redundant:
            dv = (self.rates(q + EPS * v, V) - self.rates(q - EPS * v, V)) / (2 * EPS)
            a += (np.eye(self.n) - Jp @ J) @ dv
        return a

    def project(self, q: np.ndarray, T_d: pin.SE3) -> tuple[np.ndarray, float]:
        """q moved onto FK(q) = T_d by minimum-norm Newton steps; (q, residual ‖log6‖)."""
        model, data, fid = self.model, self.data, self.fid
        err = np.inf
        for _ in range(NEWTON_STEPS):
            pin.framesForwardKinematics(model, data, q)
            Te = data.oMf[fid].actInv(T_d)
            e = pin.log6(Te).vector
            err = float(np.linalg.norm(e))
            if err < TOLERANCE:
                break
            J = pin.Jlog6(Te) @ pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
            q = q + self.pinv(J) @ e
        return q, err

    # ------------------------------------------------------------------ the conversion
    def convert(self, sample: Sampler, t0: float, t1: float, dt: float, q_start: np.ndarray,
                rates: str = "analytic", lower: np.ndarray | None = None,
                upper: np.ndarray | None = None) -> JointSamples:
        """Samples of the joint reference at t0, t0 + dt, …, t1 for the task reference
        ``sample(t) -> (T_d, 𝒱_d, 𝒱̇_d)``, from the configuration q_start (n,).

        Raises Method1Error, naming the time and the joint, when a pose has no solution within
        TOLERANCE or the path leaves the joint limits (lower, upper (n,); default the URDF's).
        """
        if rates not in RATES:
            raise Method1Error(f"rates must be one of {RATES}, got {rates!r}")
        if not dt > 0 or not t1 >= t0:
            raise Method1Error(f"need dt > 0 and t1 >= t0, got dt = {dt}, [{t0}, {t1}]")
        lower = self.robot.lower if lower is None else lower
        upper = self.robot.upper if upper is None else upper
        if self.redundant and self.posture is None:
            self.posture = np.array(q_start, dtype=float)
        k = max(int(np.ceil((t1 - t0) / dt - 1e-9)), 1)
        times = np.minimum(t0 + dt * np.arange(k + 1), t1)
        Q, Vq, Aq = np.zeros((k + 1, self.n)), np.zeros((k + 1, self.n)), np.zeros((k + 1, self.n))
        q = np.asarray(q_start, dtype=float).copy()
        for i, t in enumerate(times):
            T_d, V, A = sample(float(t))
            if i:  # the midpoint rule from the previous sample, then onto the pose exactly
                h = t - times[i - 1]
                mid = sample(float(times[i - 1] + 0.5 * h))[1]
                q = q + h * self.rates(Q[i - 1] + 0.5 * h * Vq[i - 1], mid)
            q, err = self.project(q, T_d)
            if err >= TOLERANCE:
                raise Method1Error(f"at t = {t:.3f} s the pose has no joint solution near the "
                                   f"previous one (residual {err:.3g}); out of reach or through "
                                   f"a singularity")
            bad = np.flatnonzero((q < lower) | (q > upper))
            if bad.size:
                j = int(bad[0])
                limit = lower[j] if q[j] < lower[j] else upper[j]
                raise Method1Error(f"at t = {t:.3f} s the path needs "
                                   f"{self.robot.joint_names[j]} = {q[j]:.4f} rad, beyond its "
                                   f"limit {limit:.4f}")
            Q[i], Vq[i] = q, self.rates(q, V)  # the integration needs q̇ in both variants
            if rates == "analytic":
                Aq[i] = self.accelerations(q, Vq[i], V, A)
        if rates == "numerical":
            Vq, Aq = differentiate(times, Q)
        return JointSamples(times, Q, Vq, Aq)


def differentiate(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q̇, q̈) (K, n) of samples q (K, n) at times t (K,) by second-order finite differences:
    central inside, one-sided at the ends (numpy.gradient with edge_order 2)."""
    if len(t) < 3:
        return np.zeros_like(q), np.zeros_like(q)
    v = np.gradient(q, t, axis=0, edge_order=2)
    return v, np.gradient(v, t, axis=0, edge_order=2)
