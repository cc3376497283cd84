"""Tracking metrics and the per-law table that ``report``, the demo and the offline demo print.

One set of definitions, all norms (never one joint's value beside a norm):

- joint laws: ‖e‖ = ‖q_d − q‖₂ over the joints [rad];
- task laws: ‖e_p‖ = ‖p_d − p‖₂ [m] and ‖e_R‖ = ‖log(R_dᵀR)‖₂ [rad] (the last three entries
  of ~/task_error);
- RMS is over time, max is the largest norm at any one time.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

NAN = float("nan")


class Window:
    """The last ``size`` samples of a series, kept in one preallocated array: ``append`` writes
    in place (no allocation per sample), ``values()`` is a view of the samples held, in no
    particular order (what percentiles and a maximum need).

    /diagnostics reads its windows on the thread that steps the loop: converting a 5,000-sample
    deque to an array took ~90 µs per series (three series and the rest: a /diagnostics publish
    held the controller's loop thread 0.65-1.1 ms, and the answer after it came late);
    partitioning the array itself takes ~20 µs."""

    def __init__(self, size: int) -> None:
        self._a = np.empty(int(size))
        self._count = 0  # samples appended since the start (the next one goes at count % size)

    def append(self, x: float) -> None:
        """Add one sample, replacing the oldest once ``size`` are held."""
        self._a[self._count % len(self._a)] = x
        self._count += 1

    def __len__(self) -> int:
        return min(self._count, len(self._a))

    def values(self) -> np.ndarray:
        """The samples held (len(self),), unordered; a view: copy before keeping it."""
        return self._a[:len(self)]

    def __repr__(self) -> str:
        return f"Window({len(self)} of {len(self._a)} samples)"


def window_figures(values: Collection[float] | Window | np.ndarray, percents: Sequence[float]
                   ) -> list[float]:
    """The ``percents`` percentiles (linear interpolation, as np.percentile) and then the
    maximum of ``values``, or NaN for each when it is empty.

    p-th percentile = x_(i) + f (x_(i+1) − x_(i)), i + f = p/100 (n − 1), x sorted: found by one
    partial sort (np.partition) instead of a sort (np.percentile's first call in a process
    also costs ~9 ms). A Window or an array is partitioned as it is (~20 µs for 5,000
    samples); any other collection is first copied into an array (~90 µs for a 5,000-sample
    deque).
    """
    if isinstance(values, Window):
        values = values.values()
    n = len(values)
    if not n:
        return [NAN] * (len(percents) + 1)
    a = values if isinstance(values, np.ndarray) else np.fromiter(values, float, n)
    pos = [p / 100.0 * (n - 1) for p in percents]
    ranks = sorted({int(x) for x in pos} | {min(int(x) + 1, n - 1) for x in pos} | {n - 1})
    part = np.partition(a, ranks)
    out = []
    for x in pos:
        i = int(x)
        lo, hi = float(part[i]), float(part[min(i + 1, n - 1)])
        out.append(lo + (x - i) * (hi - lo))
    return [*out, float(part[n - 1])]


@dataclass
class Segment:
    """Tracking statistics of one law over one stretch of a run (sim time)."""

    law: str
    space: str  # "joint" or "task"
    start: float  # s, sim time of the first sample
    duration: float  # s, from the first sample to the next segment's first (or the last)
    rms_error: float  # joint: rad, RMS of ‖e‖; task: m, RMS of ‖e_p‖
    max_error: float  # joint: rad, max of ‖e‖; task: m, max of ‖e_p‖
    max_rotation_error: float = NAN  # task: rad, max of ‖e_R‖
    saturations: int = 0  # commands with a joint at its effort limit
    commands: int = 0  # commands computed in the segment
    loop_rate: float = NAN  # commands per second of wall time (nan when not measured)

    def __repr__(self) -> str:
        return (f"Segment({self.law}, {self.space}, {self.start:.3f}+{self.duration:.3f} s, "
                f"max {self.max_error:.3g})")


def joint_segment(law: str, t: np.ndarray, e: np.ndarray, saturations: int = 0,
                  commands: int = 0, wall_time: float = NAN, end: float | None = None
                  ) -> Segment:
    """Statistics of joint errors e (K, n) sampled at sim times t (K,); the segment lasts to
    ``end`` (default t[-1])."""
    if len(t) == 0:
        return Segment(law, "joint", NAN, 0.0, NAN, NAN, NAN, saturations, commands)
    norms = np.linalg.norm(e, axis=1)
    return Segment(law, "joint", float(t[0]), float((t[-1] if end is None else end) - t[0]),
                   float(np.sqrt(np.mean(norms**2))), float(norms.max()), NAN,
                   int(saturations), int(commands), rate(commands, wall_time))


def task_segment(law: str, t: np.ndarray, e: np.ndarray, saturations: int = 0,
                 commands: int = 0, wall_time: float = NAN, end: float | None = None
                 ) -> Segment:
    """Statistics of task errors e (K, 6) = [e_p; e_R] sampled at sim times t (K,)."""
    if len(t) == 0:
        return Segment(law, "task", NAN, 0.0, NAN, NAN, NAN, saturations, commands)
    p, r = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
    return Segment(law, "task", float(t[0]), float((t[-1] if end is None else end) - t[0]),
                   float(np.sqrt(np.mean(p**2))), float(p.max()), float(r.max()),
                   int(saturations), int(commands), rate(commands, wall_time))


def rate(count: int, wall_time: float) -> float:
    """count / wall_time (1/s); nan when not measured."""
    if count < 2 or not np.isfinite(wall_time) or wall_time <= 0:
        return NAN
    return (count - 1) / wall_time


def _num(x: float, unit: str = "") -> str:
    return "-" if not np.isfinite(x) else f"{x:.2e}{' ' + unit if unit else ''}"


LEGEND = ("‖e‖: joint laws ‖q_d − q‖ over the joints [rad], task laws the position error "
          "‖p_d − p‖ [m]; ‖e_R‖: task laws' orientation error [rad]. All norms: RMS over time, "
          "max at any one time. saturated: commands with a joint at its effort limit; rate: "
          "commands per second of wall time.")


def table(segments: Sequence[Segment]) -> str:
    """A Markdown table, one row per segment (plain text too: no escapes in it)."""
    rows = ["| law | space | from [s] | duration [s] | RMS ‖e‖ | max ‖e‖ | max ‖e_R‖ [rad] | "
            "saturated | commands | rate [Hz] |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for s in segments:
        unit = "rad" if s.space == "joint" else "m"
        r = "-" if not np.isfinite(s.loop_rate) else f"{s.loop_rate:,.0f}"
        start = "-" if not np.isfinite(s.start) else f"{s.start:.3f}"
        rows.append(f"| {s.law} | {s.space} | {start} | {s.duration:.3f} | "
                    f"{_num(s.rms_error, unit)} | {_num(s.max_error, unit)} | "
                    f"{_num(s.max_rotation_error)} | {s.saturations} | {s.commands} | {r} |")
    return "\n".join(rows)
