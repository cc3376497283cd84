"""The divergence guard: tells a run-away from a hard but normal move. No rclpy.

Rule (both in plant time, so lockstep runs are deterministic):
1. speed: some joint faster than its URDF velocity limit;
2. no progress: over a window of WINDOW seconds, the command was clamped in at least
   SATURATED_SHARE of the steps and the arm got no closer to the reference: its distance to
   the reference as it is at the window's end (joint ‖q_d − q‖, or the pose error of the task
   frame) is not below the distance from where the arm was at the window's start.
A large step under inverse dynamics saturates but the arm closes in window after window; so
does a reference that moves faster than the saturated arm can follow (its error rises, but
the arm moves towards it). A loop that diverges, chatters at the limits, or cannot reach its
reference (the arm stays, or falls away), trips.
"""

from __future__ import annotations

import math

import numpy as np

WINDOW = 0.1  # s
SATURATED_SHARE = 0.9


class DivergenceGuard:
    """Per-step observer of the control loop; ``reason`` is set once it trips.

    velocity_limit (n,): the URDF limits (0 or inf: none for that joint).
    """

    def __init__(self, velocity_limit: np.ndarray) -> None:
        lim = np.asarray(velocity_limit, dtype=float)
        lim = np.where((lim > 0) & np.isfinite(lim), lim, np.inf)
        self.limit = lim
        #: the smallest limit (rad/s, inf: none): |q̇_i| below it on every joint, rule 1 holds
        self.free = float(lim.min())
        self.reason: str | None = None
        self.reset()

    def __repr__(self) -> str:
        return (f"DivergenceGuard(velocity <= the URDF limits, window "
                f"{WINDOW:g} s, saturated share {SATURATED_SHARE:g}, "
                f"{'tripped: ' + self.reason if self.reason else 'armed'})")

    def reset(self) -> None:
        """Re-arm: a new reference, target or law starts a fresh judgement."""
        self.reason = None
        self._t = 0.0
        self._steps = 0
        self._saturated = 0
        self.started = False  # the first window's start is known (``start``)

    def observe(self, saturated: bool, dt: float) -> bool:
        """One step's count for rule 2; True when a window closes (call ``close_window``
        then). Rule 1 is ``check_speed``, which the loop calls only when some |q̇_i| passed
        ``free``, the smallest limit (its kernel tells): per step this is three additions."""
        self._steps += 1
        self._saturated += saturated
        self._t += dt
        return self._t >= WINDOW

    def check_speed(self, v: np.ndarray) -> None:
        """Rule 1, per joint, for q̇ (n,): trips on the first joint beyond its own limit."""
        over = np.flatnonzero(np.abs(v) > self.limit)
        if over.size:
            i = int(over[0])
            self.reason = (f"joint index {i} moves at {v[i]:.3g} rad/s, beyond its URDF "
                           f"velocity limit ({self.limit[i]:.3g} rad/s)")

    def start(self) -> None:
        """The judgement starts (the first step after ``reset``); the loop keeps where the
        arm was."""
        self.started = True

    def close_window(self, distance_then: float, distance_now: float) -> bool:
        """Rule 2 at a window's end, given the distance to the reference as it is now from
        where the arm was at the window's start, and from where it is; True when it trips."""
        share = self._saturated / max(self._steps, 1)
        self._t, self._steps, self._saturated = 0.0, 0, 0
        if not (math.isfinite(distance_then) and math.isfinite(distance_now)):
            return False
        if share >= SATURATED_SHARE and distance_now >= distance_then:
            self.reason = (f"the command was saturated in {100 * share:.0f} % of the last "
                           f"{WINDOW:g} s and the arm got no closer to the reference "
                           f"({distance_then:.3g} -> {distance_now:.3g}): it cannot follow "
                           f"this reference with these gains and effort limits")
            return True
        return False
