"""FollowJointTrajectory's semantics, as joint_trajectory_controller (Jazzy) defines them. No
rclpy.

A goal's tolerances come from the parameters (``constraints.<joint>.trajectory`` and
``.goal``, ``constraints.stopped_velocity_tolerance``, ``constraints.goal_time``), overridden
per goal by its ``path_tolerance``, ``goal_tolerance`` and ``goal_time_tolerance``:

- a tolerance of 0 is not checked; in a goal, 0 keeps the default and -1 erases it (0);
- while the trajectory runs (t < its end), |e_i| > path tolerance_i for some joint aborts
  with PATH_TOLERANCE_VIOLATED and the arm holds where it is;
- from its end on, the goal succeeds once every |e_i| ≤ goal tolerance_i (position, and
  velocity ≤ stopped_velocity_tolerance); past end + goal_time (goal_time > 0) it aborts with
  GOAL_TOLERANCE_VIOLATED; goal_time = 0 waits as long as it takes.

e = reference − measured, per joint: position and velocity. The controller measures no
acceleration, so an acceleration tolerance is accepted and never violated.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from motion_control.core.errors import (
    JointNamesError,
    MotionControlError,
    PastTrajectoryError,
    TrajectoryError,
)

# control_msgs/action/FollowJointTrajectory's Result.error_code
SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5

#: JTC's words for the ends of a goal
REACHED = "Goal successfully reached!"
PREEMPTED = "Current goal cancelled due to new incoming action."
CANCELED = "Canceling active action goal because cancel callback received."
PATH_VIOLATED = "Aborted due to path tolerance violation"

QUANTITIES = ("position", "velocity", "acceleration")


def refusal_code(exc: MotionControlError | None, stamped: bool) -> int:
    """The error_code of a goal refused with ``exc`` (its trajectory's header stamped or not):
    INVALID_JOINTS for the joint names, OLD_HEADER_TIMESTAMP for a stamped trajectory wholly in
    the past, INVALID_GOAL for everything else (None included)."""
    if isinstance(exc, JointNamesError):
        return INVALID_JOINTS
    if isinstance(exc, PastTrajectoryError) and stamped:
        return OLD_HEADER_TIMESTAMP
    return INVALID_GOAL


@dataclass(frozen=True)
class Tolerances:
    """A goal's tolerances. path, goal (n, 3): per joint |error| bounds on (position, velocity,
    acceleration), 0 = not checked; goal_time (s): how long after the trajectory's end the goal
    tolerance may take, 0 = no limit."""

    path: np.ndarray
    goal: np.ndarray
    goal_time: float

    def __repr__(self) -> str:
        def rows(a: np.ndarray) -> str:
            return str(np.round(a, 6).tolist())
        return (f"Tolerances(path={rows(self.path)}, goal={rows(self.goal)}, "
                f"goal_time={self.goal_time:g} s)")


def default_tolerances(values: Mapping[str, float], joint_names: Sequence[str]) -> Tolerances:
    """The parameters' tolerances, as JTC reads them: path position from
    ``constraints.<joint>.trajectory``, goal position from ``constraints.<joint>.goal``, goal
    velocity from ``constraints.stopped_velocity_tolerance``, ``constraints.goal_time``."""
    n = len(joint_names)
    path, goal = np.zeros((n, 3)), np.zeros((n, 3))
    for i, j in enumerate(joint_names):
        path[i, 0] = float(values.get(f"constraints.{j}.trajectory", 0.0))
        goal[i, 0] = float(values.get(f"constraints.{j}.goal", 0.0))
        goal[i, 1] = float(values.get("constraints.stopped_velocity_tolerance", 0.01))
    return Tolerances(path, goal, float(values.get("constraints.goal_time", 0.0)))


def _override(base: np.ndarray, entries: Iterable[tuple[str, float, float, float]],
              joint_names: Sequence[str], what: str) -> np.ndarray:
    """``base`` (n, 3) with a goal's JointTolerance entries (name, position, velocity,
    acceleration) applied: > 0 sets, 0 keeps, -1 erases; TrajectoryError for an unknown joint
    or any other value."""
    out = base.copy()
    for name, *vals in entries:
        if name not in joint_names:
            raise JointNamesError(f"{what} names joint {name!r}, which the controller does not "
                                  f"have (it has {list(joint_names)})")
        i = list(joint_names).index(name)
        for k, x in enumerate(vals):
            x = float(x)
            if x == -1.0:
                out[i, k] = 0.0
            elif x > 0.0 and math.isfinite(x):
                out[i, k] = x
            elif x != 0.0:
                raise TrajectoryError(f"{what} for {name!r}: {QUANTITIES[k]} {x} is not a "
                                      f"tolerance (> 0 sets it, 0 keeps the default, -1 "
                                      f"erases it)")
    return out


def goal_tolerances(defaults: Tolerances, joint_names: Sequence[str],
                    path: Iterable[tuple[str, float, float, float]] = (),
                    goal: Iterable[tuple[str, float, float, float]] = (),
                    goal_time: float = 0.0) -> Tolerances:
    """A goal's tolerances: ``defaults`` overridden by its path_tolerance and goal_tolerance
    entries, and by goal_time_tolerance when it is not 0 (it must be finite and ≥ 0)."""
    goal_time = float(goal_time)
    if not math.isfinite(goal_time) or goal_time < 0.0:
        raise TrajectoryError(f"goal_time_tolerance {goal_time} s must be finite and >= 0")
    return Tolerances(_override(defaults.path, path, joint_names, "path_tolerance"),
                      _override(defaults.goal, goal, joint_names, "goal_tolerance"),
                      goal_time if goal_time > 0.0 else defaults.goal_time)


def violations(error: np.ndarray, tolerance: np.ndarray,
               joint_names: Sequence[str]) -> list[str]:
    """Each |error[i, k]| > tolerance[i, k] > 0, in words ('joint_2 position error 0.12 >
    0.1'). error, tolerance (n, 3)."""
    over = (tolerance > 0.0) & (np.abs(error) > tolerance)
    return [f"{joint_names[i]} {QUANTITIES[k]} error {error[i, k]:.4g} > {tolerance[i, k]:.4g}"
            for i, k in zip(*np.nonzero(over), strict=True)]


@dataclass(frozen=True)
class Outcome:
    """How a goal ended: ``status`` 'succeeded' | 'aborted' | 'canceled', the result's
    error_code and error_string."""

    status: str
    code: int
    text: str

    def __repr__(self) -> str:
        return f"Outcome({self.status}, {self.code}, {self.text!r})"


class GoalMonitor:
    """One active goal, judged at every state (plant time, so lockstep runs are
    deterministic). ``end_time``: when the trajectory it follows ends (a topic trajectory that
    replaces it moves this)."""

    def __init__(self, tolerances: Tolerances, joint_names: Sequence[str],
                 end_time: float) -> None:
        self.tolerances = tolerances
        self.joint_names = list(joint_names)
        self.end_time = float(end_time)
        n = len(self.joint_names)
        self._error = np.zeros((n, 3))
        # the path check at every state, only for the quantities that have a tolerance
        # (position alone, usually), on the error scaled by 1/tolerance (0 where none)
        inv = np.divide(1.0, tolerances.path, out=np.zeros((n, 3)), where=tolerances.path > 0)
        self._path_p = inv[:, 0].copy() if inv[:, 0].any() else None
        self._path_v = inv[:, 1].copy() if inv[:, 1].any() else None
        self._checks_path = self._path_p is not None or self._path_v is not None
        self._buf = np.zeros(n)

    def __repr__(self) -> str:
        return f"GoalMonitor(until t = {self.end_time:.3f} s, {self.tolerances!r})"

    def step(self, t: float, q_d: np.ndarray, q: np.ndarray, v_d: np.ndarray,
             v: np.ndarray) -> Outcome | None:
        """The goal's outcome at time t, given the reference and the measured state (n,) each;
        None while it goes on."""
        if t < self.end_time:
            if not self._checks_path or (not self._outside(q_d, q, self._path_p) and
                                         not self._outside(v_d, v, self._path_v)):
                return None
            bad = self._violations(q_d, q, v_d, v, self.tolerances.path)
            if not bad:  # |e| = tol to rounding
                return None
            return Outcome("aborted", PATH_TOLERANCE_VIOLATED,
                           f"{PATH_VIOLATED}: {'; '.join(bad)} at t = {t:.3f} s")
        bad = self._violations(q_d, q, v_d, v, self.tolerances.goal)
        if not bad:
            return Outcome("succeeded", SUCCESSFUL, REACHED)
        late = t - self.end_time - self.tolerances.goal_time
        if self.tolerances.goal_time > 0.0 and late > 0.0:
            return Outcome("aborted", GOAL_TOLERANCE_VIOLATED,
                           f"Aborted due to goal_time_tolerance exceeding by {late:.6f} seconds: "
                           f"{'; '.join(bad)}")
        return None

    def _violations(self, q_d: np.ndarray, q: np.ndarray, v_d: np.ndarray, v: np.ndarray,
                    tolerance: np.ndarray) -> list[str]:
        """``violations`` of the position and velocity errors against ``tolerance`` (n, 3)."""
        e = self._error
        e[:, 0] = q_d - q
        e[:, 1] = v_d - v
        return violations(e, tolerance, self.joint_names)

    def _outside(self, x_d: np.ndarray, x: np.ndarray, inv_tol: np.ndarray | None) -> bool:
        """Whether some |x_d,i − x_i| > tol_i, given 1/tol (0: not checked; None: none is).
        With s = (x_d − x)/tol, Σ s_i² ≤ 1 implies every |s_i| ≤ 1: that one product clears
        a state within tolerance; only beyond it is each joint compared."""
        if inv_tol is None:
            return False
        s = self._buf
        np.subtract(x_d, x, out=s)
        np.multiply(s, inv_tol, out=s)
        if float(np.dot(s, s)) <= 1.0:
            return False
        return bool((np.abs(s) > 1.0).any())
