"""One control step around any law: state validation, the law, finiteness, effort clamp."""

from __future__ import annotations

import numpy as np

from motion_control.core import kernels
from motion_control.core.errors import StateError
from motion_control.core.guard import DivergenceGuard
from motion_control.core.kernels import CLAMPED, FAST, NOT_FINITE
from motion_control.core.laws.base import ControlLaw


class ControlLoop:
    """τ = clamp(law(q, q̇, q_d, q̇_d, q̈_d), −τ_max, τ_max), never non-finite.

    A non-finite or wrongly-shaped state raises StateError and nothing is commanded; the law's
    state (integrator) is not advanced past that point by the caller. ``saturations`` counts
    the steps in which at least one joint was clamped. ``guard`` (motion_control.core.guard) watches
    every step; once ``guard.reason`` is set the caller stops commanding the law.
    """

    def __init__(self, law: ControlLaw, effort_limit: np.ndarray | None = None) -> None:
        self.law = law
        self._torque = law.torque
        n = law.robot.n
        self.n = n
        self._shape = (n,)
        self.set_effort_limit(law.robot.effort_limit if effort_limit is None else effort_limit)
        self.saturations = 0
        self.steps = 0
        self.guard = DivergenceGuard(law.robot.velocity_limit)
        self._window_q = np.zeros(n)  # where the arm was when the guard's window began
        self._check = kernels.compiled("clamp_check")

    def set_effort_limit(self, limit: np.ndarray) -> None:
        """τ_max (n,), all > 0; inf means unlimited."""
        limit = np.array(limit, dtype=float).reshape(-1)
        if limit.size == 1:
            limit = np.full(self.n, limit[0])
        if limit.size != self.n or np.isnan(limit).any() or (limit <= 0).any():
            raise ValueError(f"effort_limit must be 1 or {self.n} positive values, got "
                             f"{limit.tolist()}")
        self.upper, self.lower = limit, -limit

    def __repr__(self) -> str:
        return (f"ControlLoop({self.law.name}, n={self.n}, steps={self.steps}, "
                f"saturations={self.saturations}, {self.guard!r})")

    def set_law(self, law: ControlLaw) -> None:
        """Switch law; the new one starts with its integrators at zero (bumpless for ∫e)."""
        law.reset()
        self.law = law
        self._torque = law.torque
        self.guard.reset()

    def step(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray,
             a_d: np.ndarray, dt: float = 0.0) -> np.ndarray:
        """The clamped torque (n,) for state (q, q̇) and reference (q_d, q̇_d, q̈_d)."""
        if q.shape != self._shape or v.shape != self._shape:
            raise StateError(f"state has {q.shape} positions and {v.shape} velocities; "
                             f"expected ({self.n},) each")
        tau = self._torque(q, v, q_d, v_d, a_d, dt)
        # NaN/inf anywhere in the state propagate into τ, so one check on τ covers them all;
        # the clamp, the saturation and the guard's speed test are the same compiled pass.
        out = np.empty(self.n)
        guard = self.guard
        code = self._check(tau, v, self.upper, guard.free, out)
        if code & NOT_FINITE:
            self._raise_non_finite(q, v, q_d, v_d, a_d)
        self.steps += 1
        if not guard.started:
            guard.start()
            self._window_q = q.copy()
        saturated = code & CLAMPED
        self.saturations += saturated
        if code & FAST:
            guard.check_speed(v)
        if guard.observe(saturated, dt):
            self._close_window(q, q_d)
        return out

    def _close_window(self, q: np.ndarray, q_d) -> None:
        """Rule 2: did the arm get closer to the reference (as it is now) over the window?"""
        law = self.law
        self.guard.close_window(law.distance(self._window_q, q_d), law.distance(q, q_d))
        self._window_q = q.copy()

    def _raise_non_finite(self, q, v, q_d, v_d, a_d) -> None:
        check_state(q, v)
        bad = self.law.non_finite_reference(q_d, v_d, a_d)
        if bad:
            raise StateError(f"non-finite reference {bad}; no command computed")
        raise StateError("the law's torque is not finite (state out of range?); "
                         "no command computed")


def check_state(q: np.ndarray, v: np.ndarray) -> None:
    """StateError naming the first non-finite position or velocity; nothing else happens."""
    for name, x in (("position", q), ("velocity", v)):
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            raise StateError(f"non-finite {name} at joint index {int(bad[0])}: "
                             f"{x[bad[0]]}; no command computed")
