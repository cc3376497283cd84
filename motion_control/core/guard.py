"""The divergence guard: tells a run-away from a hard but normal move. No rclpy.

Rule (both in plant time, so lockstep runs are deterministic):
1. speed: some joint faster than its URDF velocity limit;
2. no progress: over a window of WINDOW seconds, the command was clamped in at least
   SATURATED_SHARE of the steps and the error norm (joint ‖q_d − q‖, or the task law's ‖e‖)
   at the window's end is not below its value at the window's start.
A large step under inverse dynamics saturates but its error falls window after window; a loop
that diverges, or chatters at the limits, or cannot reach its reference, trips.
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
        self._free = float(lim.min())  # |q̇_i| below every joint's limit: nothing to check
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
        self._error_start: float | None = None
        self.started = False  # the error at the first window's start is known (``start``)

    def observe(self, v_list: list[float], saturated: bool, dt: float) -> bool:
        """One step: rule 1 on the state's q̇ (a list), and the window's count; True when a
        window closes (call ``close_window`` then). The per-step cost: one call, two builtins
        on a list of n floats, three additions (bench/bench_laws.py measures it)."""
        free = self._free
        if max(v_list) > free or min(v_list) < -free:
            self._check_speed(v_list)
        self._steps += 1
        self._saturated += saturated
        self._t += dt
        return self._t >= WINDOW

    def _check_speed(self, v_list: list[float]) -> None:
        """Rule 1, per joint, once some |q̇_i| passed the smallest limit."""
        over = np.flatnonzero(np.abs(np.asarray(v_list)) > self.limit)
        if over.size:
            i = int(over[0])
            self.reason = (f"joint index {i} moves at {v_list[i]:.3g} rad/s, beyond its URDF "
                           f"velocity limit ({self.limit[i]:.3g} rad/s)")

    def start(self, error_norm: float) -> None:
        """The error when the judgement starts (the first step after ``reset``)."""
        self._error_start = error_norm
        self.started = True

    def close_window(self, error_norm: float) -> bool:
        """Rule 2 at a window's end; True when it trips."""
        share = self._saturated / max(self._steps, 1)
        start = self._error_start
        self._t, self._steps, self._saturated = 0.0, 0, 0
        self._error_start = error_norm
        if start is None or not math.isfinite(error_norm):
            return False
        if share >= SATURATED_SHARE and error_norm >= start:
            self.reason = (f"the command was saturated in {100 * share:.0f} % of the last "
                           f"{WINDOW:g} s and the error did not fall ({start:.3g} -> "
                           f"{error_norm:.3g}): the arm cannot follow this reference with "
                           f"these gains")
            return True
        return False
