"""Task-space laws: PD + gravity, inverse dynamics with an analytic Jacobian, SE(3) inverse
dynamics. The reference is the pose of ``task_frame``: T_d (a pin.SE3), the twist V_d (6,) and
acceleration A_d (6,) as [ṗ_d; ω_d] and [p̈_d; ω̇_d] in the base frame (6-D vectors are
linear first, then angular, as in Pinocchio and geometry_msgs/Twist).

Between the Pinocchio calls, each law's step is one compiled call (motion_control.core.kernels).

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

from motion_control.core import kernels
from motion_control.core.errors import GainError, ModelError
from motion_control.core.gains import Gains, format_vector, per_joint, positive
from motion_control.core.laws.base import ControlLaw
from motion_control.core.model import RobotModel
from motion_control.core.orientation import AxisAngle, OrientationRep

LWA, LOCAL = pin.LOCAL_WORLD_ALIGNED, pin.LOCAL
TASK_DIM = 6


@dataclass(frozen=True)
class TaskGains:
    """Diagonal 6-D gains [x, y, z, rx, ry, rz], each (6,); integral_limit bounds |∫X_e|."""

    kp: np.ndarray
    kv: np.ndarray
    ki: np.ndarray
    integral_limit: np.ndarray

    def __repr__(self) -> str:
        return (f"TaskGains(kp={format_vector(self.kp)}, kv={format_vector(self.kv)}, "
                f"ki={format_vector(self.ki)})")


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

    def __repr__(self) -> str:
        posture = "held at start" if self.posture is None else format_vector(self.posture)
        return (f"TaskConfig({self.frame!r}, {self.gains!r}, {self.orientation!r}, "
                f"nullspace kp={format_vector(self.nullspace_kp)} "
                f"kv={format_vector(self.nullspace_kv)}, posture {posture}, "
                f"damping {self.damping:g} below w = {self.manipulability_threshold:g})")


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

    def __init__(self, robot: RobotModel, gains: Gains, task: TaskConfig) -> None:
        super().__init__(robot, gains)
        model = robot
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
        n = model.n
        # the kernels' constants and results (motion_control.core.kernels: P and out)
        self._P = kernels.params(task.orientation.code, task.manipulability_threshold,
                                 task.damping, self.tkp, self.tkv, self.nkp, self.nkv,
                                 np.zeros(n) if self.posture is None else self.posture)
        self._out = np.zeros(2 * TASK_DIM + 2 + 2 * n)
        self._out[2 * TASK_DIM] = np.nan
        self.error, self.error_rate = self._out[:TASK_DIM], self._out[TASK_DIM:2 * TASK_DIM]
        self._result = self._out[2 * TASK_DIM + 2:2 * TASK_DIM + 2 + n]  # τ or y (n,)
        self._qdd0 = self._out[2 * TASK_DIM + 2 + n:]
        self.jacobian = np.zeros((TASK_DIM, n))
        self._zero = np.zeros(n)
        self._zero6 = np.zeros(TASK_DIM)

    @property
    def manipulability(self) -> float:
        """w = sqrt(det J Jᵀ) at the last step (nan before the first)."""
        return float(self._out[2 * TASK_DIM])

    @property
    def damping_sq(self) -> float:
        """λ² of the damped inverse at the last step."""
        return float(self._out[2 * TASK_DIM + 1])

    def torque(self, q: np.ndarray, v: np.ndarray, T_d: pin.SE3, V_d: np.ndarray,
               A_d: np.ndarray, dt: float) -> np.ndarray:
        raise NotImplementedError

    def distance(self, q: np.ndarray, T_d: pin.SE3) -> float:
        """‖log(T(q)⁻¹ T_d)‖: how far the task frame at q is from the reference pose (m and
        rad; the guard's measure of progress). Forward kinematics on the law's data, which
        every torque() call recomputes."""
        pin.forwardKinematics(self.model, self.data, q)
        T = pin.updateFramePlacement(self.model, self.data, self.fid)
        return float(np.linalg.norm(pin.log6(T.actInv(T_d)).vector))

    @staticmethod
    def non_finite_reference(T_d: pin.SE3, V_d: np.ndarray, A_d: np.ndarray) -> str:
        """The name of the first non-finite part of the task reference, or ""."""
        for name, x in (("pose", T_d.homogeneous), ("twist", V_d), ("acceleration", A_d)):
            if not np.isfinite(x).all():
                return name
        return ""

    def hold_posture(self, q: np.ndarray) -> None:
        """Make q (n,) the null-space posture unless ``task.posture`` fixed one."""
        if not self._posture_given:
            self._set_posture(q)

    def pose(self, q: np.ndarray) -> pin.SE3:
        """T(q), the pose of the task frame in the base frame (a copy)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, self.fid))

    def _kinematics(self, q, v, reference):
        """Forward kinematics with q̈ = 0: (T, J, V, J̇ q̇) of the task frame in ``reference``
        (for LWA: V = [ṗ; ω], J̇q̇ the classical acceleration [p̈; ω̇] at q̈ = 0)."""
        model, data, fid = self.model, self.data, self.fid
        pin.forwardKinematics(model, data, q, v, self._zero)
        T = pin.updateFramePlacement(model, data, fid)
        pin.computeJointJacobians(model, data)
        J = pin.getFrameJacobian(model, data, fid, reference)
        V = J.dot(v)
        if reference == LWA:
            drift = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
        else:
            drift = pin.getFrameAcceleration(model, data, fid, LOCAL).vector
        self.jacobian = J
        return T, J, V, drift

    def _set_posture(self, q: np.ndarray) -> None:
        self.posture = np.array(q, dtype=float)
        n = self.robot.n
        self._P[15 + 2 * n:] = self.posture

    def _params(self, q: np.ndarray) -> np.ndarray:
        """The kernels' P, with the null-space posture: the first configuration seen unless
        one was set."""
        if self.posture is None:
            self._set_posture(q)
        return self._P
