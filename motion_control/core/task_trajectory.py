"""End-effector trajectories interpolated on SE(3) (no rclpy).

A reference sample is (T_d (pin.SE3), V_d (6,), A_d (6,)): the pose of the task frame in the
base frame, [ṗ; ω] and [p̈; ω̇] in the base frame. Between knots k and k+1 (duration T):
- the position is the polynomial of motion_control.core.trajectory (quintic with velocities and
  accelerations, cubic with velocities, non-overshooting cubic Hermite from poses alone);
- the rotation is R(t) = R_k Exp(r(t)), r a polynomial of the same degree in the tangent space
  at R_k, from r = 0 to r = Log(R_kᵀ R_{k+1}), with ṙ, r̈ matching the knots' angular velocity
  and acceleration exactly: ω_b = J_r(r) ṙ, ω̇_b = J_r(r) r̈ + J̇_r ṙ (J_r = pin.Jexp3).
So orientation moves along the geodesic when the knots are at rest, never through Euler angles.
Semantics as joint trajectories: the first knot is the current reference state at
max(now, start), points not after it are dropped, the last pose is held.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from motion_control.core.errors import TrajectoryError
from motion_control.core.task_space import so3_right_jacobian_dot
from motion_control.core.trajectory import (
    check_fields_and_times,
    cubic,
    future_knots,
    knot_velocities,
    quintic,
    quintic_rows,
)

UNIT_TOLERANCE = 1e-3  # |‖q‖ − 1| accepted (and normalised) in an orientation quaternion


@dataclass(frozen=True)
class TaskPoint:
    """A pose (position (3,), quaternion (x, y, z, w)) with optional twist and acceleration
    ((6,) [linear; angular], base frame; empty: not given), at ``time_from_start`` (s)."""

    position: Sequence[float]
    quaternion: Sequence[float]
    twist: Sequence[float] = ()
    acceleration: Sequence[float] = ()
    time_from_start: float = 0.0


def _finite(name: str, values, size: int, i: int) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size != size:
        raise TrajectoryError(f"point {i}: {name} has {arr.size} values, expected {size}")
    if not np.isfinite(arr).all():
        raise TrajectoryError(f"point {i}: {name} has a non-finite value {arr.tolist()}")
    return arr


def unit_quaternion_matrix(quaternion: Sequence[float], where: str = "pose") -> np.ndarray:
    """R (3, 3) of a quaternion (x, y, z, w) that is unit to UNIT_TOLERANCE (then normalised);
    anything else (zero, NaN, far from unit) raises TrajectoryError."""
    qv = np.asarray(quaternion, dtype=float).reshape(-1)
    if qv.size != 4 or not np.isfinite(qv).all():
        raise TrajectoryError(f"{where}: orientation {qv.tolist()} is not 4 finite numbers")
    norm = float(np.sqrt(qv @ qv))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise TrajectoryError(f"{where}: orientation quaternion has norm {norm:.6g}; it must be "
                              f"a unit quaternion (within {UNIT_TOLERANCE})")
    x, y, z, w = qv / norm
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


def validate_task_points(points: Sequence[TaskPoint]) -> str:
    """Check the points whole; return their field set "p", "pv" or "pva"."""
    if not points:
        raise TrajectoryError("task trajectory has no points")
    fields = check_fields_and_times(
        [(len(p.twist) > 0, len(p.acceleration) > 0, p.time_from_start) for p in points])
    for i, p in enumerate(points):
        _finite("position", p.position, 3, i)
        unit_quaternion_matrix(p.quaternion, f"point {i}")
        if "v" in fields:
            _finite("twist", p.twist, 6, i)
        if "a" in fields:
            _finite("acceleration", p.acceleration, 6, i)
    return fields


def _hermite_angular_velocities(times: np.ndarray, R: list[np.ndarray],
                                w_start: np.ndarray) -> list[np.ndarray]:
    """Body angular velocities at the knots of a poses-only path: the mean of the two
    neighbouring constant-rate rotations where they agree in direction (positive dot product),
    zero where they do not and at the last knot (the rotational analogue of knot_velocities)."""
    slopes = [pin.log3(R[k].T @ R[k + 1]) / (times[k + 1] - times[k]) for k in range(len(R) - 1)]
    w = [w_start] + [np.zeros(3) for _ in range(len(R) - 1)]
    for k in range(1, len(R) - 1):
        left, right = slopes[k - 1], slopes[k]
        if left @ right > 0:
            w[k] = 0.5 * (left + right)
    return w


class TaskTrajectory:
    """A piecewise SE(3) reference for the task frame (see the module docstring)."""

    def __init__(self, points: Sequence[TaskPoint], start_time: float, now: float,
                 start_state: tuple[pin.SE3, np.ndarray, np.ndarray]) -> None:
        """``start_state`` = (T (pin.SE3), V (6,), A (6,)) of the reference at ``now``."""
        self.fields = validate_task_points(points)
        V0, A0 = (np.asarray(x, dtype=float) for x in start_state[1:])
        T0 = pin.SE3(start_state[0]).homogeneous
        self.knots, keep = future_knots([p.time_from_start for p in points], start_time, now)
        P = np.array([T0[:3, 3]] + [np.asarray(points[i].position, float) for i in keep])
        R = [T0[:3, :3]] + [unit_quaternion_matrix(points[i].quaternion) for i in keep]
        zero6 = np.zeros(6)
        if "v" in self.fields:
            V = np.array([V0] + [np.asarray(points[i].twist, float) for i in keep])
            Wb = [Rk.T @ Vk[3:] for Rk, Vk in zip(R, V, strict=True)]
        else:
            V = np.zeros((len(P), 6))
            V[:, :3] = knot_velocities(self.knots, P, V0[:3])
            Wb = _hermite_angular_velocities(self.knots, R, T0[:3, :3].T @ V0[3:])
        if "a" in self.fields:
            A = np.array([A0] + [np.asarray(points[i].acceleration, float) for i in keep])
        else:
            A = np.array([A0] + [zero6] * len(keep))
        dWb = [Rk.T @ Ak[3:] for Rk, Ak in zip(R, A, strict=True)]
        coeffs = []
        for k in range(len(self.knots) - 1):
            dt = self.knots[k + 1] - self.knots[k]
            Rrel = R[k].T @ R[k + 1]
            r1 = pin.log3(Rrel)
            Jinv = pin.Jlog3(Rrel)  # J_r(r1)⁻¹
            dr1 = Jinv @ Wb[k + 1]
            ddr1 = Jinv @ (dWb[k + 1] - so3_right_jacobian_dot(r1, dr1))
            x0 = np.concatenate((P[k], np.zeros(3)))
            x1 = np.concatenate((P[k + 1], r1))
            v0 = np.concatenate((V[k, :3], Wb[k]))
            v1 = np.concatenate((V[k + 1, :3], dr1))
            if "a" in self.fields:
                a0 = np.concatenate((A[k, :3], dWb[k]))
                a1 = np.concatenate((A[k + 1, :3], ddr1))
                coeffs.append(quintic(x0, v0, a0, x1, v1, a1, dt))
            else:
                coeffs.append(cubic(x0, v0, x1, v1, dt))
        self.coeffs = np.array(coeffs)  # (segments, 6, 6): [p; r] channels
        self.rotations = R
        self._knots = self.knots.tolist()
        self.end_time = float(self.knots[-1])
        self.final = pin.SE3(R[-1], P[-1])
        self.start = pin.SE3(T0)
        self._zero = zero6

    def sample(self, t: float) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """(T_d, V_d (6,), A_d (6,)) at time t; holds the last pose after the end and the
        start pose before the first knot."""
        if t >= self.end_time:
            return self.final, self._zero, self._zero
        if t < self._knots[0]:
            return self.start, self._zero, self._zero
        k = max(bisect.bisect_right(self._knots, t) - 1, 0)
        s = max(t - self._knots[k], 0.0)
        x, dx, ddx = quintic_rows(self.coeffs[k], s)
        r, dr, ddr = x[3:], dx[3:], ddx[3:]
        Jr = pin.Jexp3(r)
        R = self.rotations[k].dot(pin.exp3(r))
        V = np.concatenate((dx[:3], R.dot(Jr.dot(dr))))
        A = np.concatenate((ddx[:3], R.dot(Jr.dot(ddr) + so3_right_jacobian_dot(r, dr))))
        return pin.SE3(R, x[:3]), V, A


class TaskReference:
    """The task-space reference: holds a pose until a trajectory or a target replaces it."""

    def __init__(self, hold: pin.SE3) -> None:
        self.hold = pin.SE3(hold)
        self.trajectory: TaskTrajectory | None = None
        self._zero = np.zeros(6)

    def hold_at(self, T: pin.SE3) -> None:
        """Drop any trajectory and hold T."""
        self.hold = pin.SE3(T)
        self.trajectory = None

    def start(self, points: Sequence[TaskPoint], start_time: float, now: float) -> TaskTrajectory:
        """Accept a trajectory from the reference state at ``now``; on error nothing changes."""
        traj = TaskTrajectory(points, start_time, now, self.sample(now))
        self.trajectory = traj
        return traj

    def sample(self, t: float) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        if self.trajectory is None:
            return self.hold, self._zero, self._zero
        return self.trajectory.sample(t)

    @property
    def end_time(self) -> float:
        return -np.inf if self.trajectory is None else self.trajectory.end_time
