"""Joint trajectories as joint_trajectory_controller users expect, without rclpy.

Segments between knots are
- quintic where points give positions, velocities and accelerations,
- cubic where they give positions and velocities,
- cubic (Hermite) where they give positions only, with knot velocities chosen so the path
  never overshoots: the mean of the two neighbouring slopes where they have the same sign,
  zero where they change sign (a local extremum) and zero at the last point.
The first segment starts from the current reference state (q, q̇, q̈), so a new trajectory
continues from where the reference is; after the last point the reference holds its position.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion_control.core.errors import JointNamesError, PastTrajectoryError, TrajectoryError


@dataclass(frozen=True)
class Point:
    """A trajectory point; empty velocities/accelerations mean "not given" (the ROS convention)."""

    positions: Sequence[float]
    velocities: Sequence[float] = ()
    accelerations: Sequence[float] = ()
    time_from_start: float = 0.0


def quintic(p0, v0, a0, p1, v1, a1, T) -> np.ndarray:
    """Coefficients c (6, n) of p(s) = Σ c_k s^k on [0, T] matching p, ṗ, p̈ at both ends; with
    the ends (K, n) and T (K, 1), the K segments' at once, c (6, K, n)."""
    dp = p1 - p0
    return np.array([
        p0, v0, 0.5 * a0,
        (20 * dp - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T**2) / (2 * T**3),
        (-30 * dp + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T**2) / (2 * T**4),
        (12 * dp - 6 * (v1 + v0) * T - (a0 - a1) * T**2) / (2 * T**5),
    ])


def cubic(p0, v0, p1, v1, T) -> np.ndarray:
    """Coefficients c (6, n) of the cubic on [0, T] matching p, ṗ at both ends (c4 = c5 = 0);
    with the ends (K, n) and T (K, 1), the K segments' at once, c (6, K, n)."""
    dp = p1 - p0
    z = np.zeros_like(p0)
    return np.array([p0, v0, (3 * dp - (2 * v0 + v1) * T) / T**2,
                     (-2 * dp + (v0 + v1) * T) / T**3, z, z])


def knot_velocities(times: np.ndarray, positions: np.ndarray, v_start: np.ndarray) -> np.ndarray:
    """Velocities (K, n) at knots for a positions-only path: no overshoot, zero at the end."""
    slopes = np.diff(positions, axis=0) / np.diff(times)[:, None]
    v = np.zeros_like(positions)
    v[0] = v_start
    if len(slopes) > 1:
        left, right = slopes[:-1], slopes[1:]
        v[1:-1] = np.where(left * right > 0, 0.5 * (left + right), 0.0)
    return v


def _array(name: str, values: Sequence[float], n: int, i: int) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size != n:
        raise TrajectoryError(f"point {i}: {name} has {arr.size} values for {n} joint names")
    if not np.isfinite(arr).all():
        raise TrajectoryError(f"point {i}: {name} has a non-finite value")
    return arr


def check_fields_and_times(points: Sequence[tuple[bool, bool, float]]) -> str:
    """The field set ("p", "pv" or "pva") that every point must share, from (velocities given,
    accelerations given, time_from_start) per point; TrajectoryError for accelerations without
    velocities, mixed fields, or times that are negative, non-finite or not strictly
    increasing."""
    fields = None
    prev = -np.inf
    for i, (has_v, has_a, t) in enumerate(points):
        f = "p" + ("v" if has_v else "") + ("a" if has_a else "")
        if f == "pa":
            raise TrajectoryError(f"point {i}: accelerations given without velocities")
        if fields is None:
            fields = f
        elif f != fields:
            raise TrajectoryError(f"point {i} gives fields {f!r} but point 0 gives {fields!r}; "
                                  "every point must give the same fields")
        t = float(t)
        if not np.isfinite(t) or t < 0:
            raise TrajectoryError(f"point {i}: time_from_start {t} must be finite and >= 0")
        if t <= prev:
            raise TrajectoryError(f"point {i}: time_from_start {t} is not after the previous "
                                  f"point's {prev}; it must be strictly increasing")
        prev = t
    return fields or "p"


def validate(joint_names: Sequence[str], points: Sequence[Point],
             known: Sequence[str]) -> tuple[list[int], str]:
    """Check a trajectory whole; return the model indices of its joints and its field set
    (``checked``, without the arrays)."""
    indices, fields, _ = checked(joint_names, points, known)
    return indices, fields


def checked(joint_names: Sequence[str], points: Sequence[Point], known: Sequence[str]
            ) -> tuple[list[int], str, dict[str, np.ndarray]]:
    """Check a trajectory whole; return the model indices of its joints, its field set and
    each given field of every point as one array (K, n), by name ("positions", ...).

    Refuses: no names or no points, unknown or duplicate names, lengths that disagree with the
    names, fields present in some points only, accelerations without velocities,
    time_from_start negative, non-finite or not strictly increasing, non-finite values.
    """
    names = list(joint_names)
    if not names:
        raise JointNamesError("trajectory has no joint names")
    if not points:
        raise TrajectoryError("trajectory has no points")
    dup = sorted({j for j in names if names.count(j) > 1})
    if dup:
        raise JointNamesError(f"duplicate joint names {dup}")
    unknown = [j for j in names if j not in known]
    if unknown:
        raise JointNamesError(f"unknown joint names {unknown}; the controller has "
                              f"{list(known)}")
    fields = check_fields_and_times(
        [(len(p.velocities) > 0, len(p.accelerations) > 0, p.time_from_start) for p in points])
    rows = {name: _rows(name, [getattr(p, name) for p in points], len(names))
            for name, given in (("positions", True), ("velocities", "v" in fields),
                                ("accelerations", "a" in fields)) if given}
    return [list(known).index(j) for j in names], fields, rows


def _rows(name: str, rows: Sequence[Sequence[float]], n: int) -> np.ndarray:
    """One field of every point as an array (K, n), checked whole: a row whose length is not n
    or that holds a non-finite value is named (the first such point), as ``_array`` names it.
    One array for all points: per point, the checks cost ~30 µs (a 1,000-point trajectory held
    the controller's loop thread 30 ms for them alone)."""
    for i, r in enumerate(rows):
        if len(r) != n:
            _array(name, r, n, i)  # raises with the point's index
    arr = np.array(rows, dtype=float).reshape(len(rows), n)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        _array(name, rows[i], n, i)  # raises with the point's index
    return arr


def future_knots(time_from_start: Sequence[float], start_time: float,
                 now: float) -> tuple[np.ndarray, list[int]]:
    """Knot times (K,) = [max(now, start), the points' times after it] and the indices of the
    points kept; TrajectoryError when every point is in the past."""
    times = [start_time + float(t) for t in time_from_start]
    first = max(now, start_time)
    keep = [i for i, t in enumerate(times) if t > first]
    if not keep:
        raise PastTrajectoryError(f"every point is in the past (last at t={times[-1]:.6f}, "
                                  f"now t={now:.6f})")
    return np.array([first] + [times[i] for i in keep]), keep


def quintic_rows(c: np.ndarray, s: float) -> np.ndarray:
    """[x(s); ẋ(s); ẍ(s)] (3, n) of x(s) = Σ_k c_k s^k, k = 0..5, for coefficients c (6, n).

    [x; ẋ; ẍ] = B(s) c with B (3, 6) the powers of s and their derivatives: one product
    instead of ~30 small-array operations in Horner form (4 × faster for n = 7).
    """
    s2 = s * s
    s3 = s2 * s
    B = np.array(((1.0, s, s2, s3, s3 * s, s3 * s2),
                  (0.0, 1.0, 2.0 * s, 3.0 * s2, 4.0 * s3, 5.0 * s3 * s),
                  (0.0, 0.0, 2.0, 6.0 * s, 12.0 * s2, 20.0 * s3)))
    return B @ c


class JointTrajectory:
    """A piecewise-polynomial reference for a subset of joints (``indices`` into the model)."""

    def __init__(self, joint_names: Sequence[str], points: Sequence[Point], known: Sequence[str],
                 start_time: float, now: float, start_state: tuple[np.ndarray, ...]) -> None:
        """Build from points (validated whole) starting at ``start_time`` (absolute, s).

        ``start_state`` = (q, q̇, q̈) of these joints at ``now``. The first knot is at
        max(now, start_time): a trajectory stamped in the future holds the start state until
        its start (so it does not depend on when it arrived). Points whose time is not after
        the first knot are dropped, as joint_trajectory_controller does; if none is left the
        trajectory is refused.
        """
        self.indices, self.fields, rows = checked(joint_names, points, known)
        self.joint_names = list(joint_names)
        n = len(self.indices)
        q0, v0, a0 = (np.asarray(x, dtype=float).reshape(n) for x in start_state)
        self.knots, keep = future_knots([p.time_from_start for p in points], start_time, now)
        P = np.vstack([q0, rows["positions"][keep]])
        if "v" in self.fields:
            V = np.vstack([v0, rows["velocities"][keep]])
        else:
            V = knot_velocities(self.knots, P, v0)
        if "a" in self.fields:
            A = np.vstack([a0, rows["accelerations"][keep]])
        # every segment at once: the formulas broadcast over (segments, n), T (segments, 1)
        T = np.diff(self.knots)[:, None]
        if "a" in self.fields:
            c = quintic(P[:-1], V[:-1], A[:-1], P[1:], V[1:], A[1:], T)
        else:
            c = cubic(P[:-1], V[:-1], P[1:], V[1:], T)
        self.coeffs = np.ascontiguousarray(c.transpose(1, 0, 2))  # (segments, 6, n)
        self._segments = list(self.coeffs)  # (6, n) each: no 3-D indexing per step
        self._knots = self.knots.tolist()
        self.final = P[-1].copy()
        self.end_time = float(self.knots[-1])
        self._zero = np.zeros(n)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q̇_d, q̈_d) at time t, each (len(indices),); holds the last point after it."""
        if t >= self.end_time:
            return self.final, self._zero, self._zero
        if t < self._knots[0]:
            c = self.coeffs[0]
            return c[0], self._zero, self._zero  # before the start: hold the start position
        k = max(bisect.bisect_right(self._knots, t) - 1, 0)
        s = max(t - self._knots[k], 0.0)
        p, v, a = quintic_rows(self._segments[k], s)
        return p, v, a


class Reference:
    """The full (n,) reference: each joint follows the latest trajectory that names it.

    Joints that no trajectory has named hold the position the reference started with.
    A partial trajectory leaves the other joints on whatever they were following.
    """

    def __init__(self, joint_names: Sequence[str], hold: np.ndarray) -> None:
        self.joint_names = list(joint_names)
        self.n = len(self.joint_names)
        self.hold = np.asarray(hold, dtype=float).reshape(self.n).copy()
        self._active: list[JointTrajectory] = []
        self._whole: JointTrajectory | None = None  # the sole trajectory, if it drives all
        self._zero = np.zeros(self.n)

    def hold_at(self, q: np.ndarray) -> None:
        """Drop every trajectory and hold q (n,)."""
        self.hold = np.asarray(q, dtype=float).reshape(self.n).copy()
        self._active = []
        self._whole = None

    def start(self, joint_names: Sequence[str], points: Sequence[Point], start_time: float,
              now: float) -> JointTrajectory:
        """Accept a trajectory from the reference at ``now``; on error nothing changes."""
        q, v, a = self.sample(now)
        names = list(joint_names)
        idx = [self.joint_names.index(j) for j in names if j in self.joint_names]
        if len(idx) != len(names) or len(set(names)) != len(names):
            validate(names, points, self.joint_names)  # raises with the reason
        traj = JointTrajectory(names, points, self.joint_names, start_time, now,
                               (q[idx], v[idx], a[idx]))
        claimed = set(traj.indices)
        kept = []
        for old in self._active:
            if claimed.issuperset(old.indices):
                continue
            if claimed.intersection(old.indices):
                # Freeze what the old one still drives by splitting it: its other joints keep it.
                kept.append(_Masked(old, [i for i in old.indices if i not in claimed]))
            else:
                kept.append(old)
        self._active = kept + [traj]
        self._whole = traj if not kept and traj.indices == list(range(self.n)) else None
        return traj

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d, q̇_d, q̈_d) (n,) each at time t."""
        if not self._active:
            return self.hold, self._zero, self._zero
        if self._whole is not None:  # one trajectory drives every joint, in model order
            return self._whole.sample(t)
        q, v, a = self.hold.copy(), np.zeros(self.n), np.zeros(self.n)
        for traj in self._active:
            p, pv, pa = traj.sample(t)
            q[traj.indices] = p
            v[traj.indices] = pv
            a[traj.indices] = pa
        return q, v, a

    @property
    def end_time(self) -> float:
        """When the last active trajectory reaches its final point (−inf when holding)."""
        return max((t.end_time for t in self._active), default=-np.inf)


class _Masked:
    """An older trajectory restricted to the joints a newer one did not take."""

    def __init__(self, traj, keep: list[int]) -> None:
        self.traj = traj
        self.indices = keep
        self._cols = [list(traj.indices).index(i) for i in keep]
        self.end_time = traj.end_time

    def sample(self, t: float):
        p, v, a = self.traj.sample(t)
        return p[self._cols], v[self._cols], a[self._cols]
