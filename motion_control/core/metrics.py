"""Tracking metrics and the per-law table the demo and the report print."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass
class Segment:
    """Tracking statistics of one law over one stretch of a run."""

    law: str
    duration: float  # s
    rms_error: float  # rad, RMS over time of ‖e‖
    max_error: float  # rad, max over time and joints of |e_i|
    saturations: int  # steps with a clamped joint
    loop_rate: float  # commands per second of wall time (nan when not measured)
    period_p50_ms: float = float("nan")  # between commands, wall time
    period_p99_ms: float = float("nan")


def segment(law: str, t: np.ndarray, e: np.ndarray, saturations: int = 0,
            wall_time: float = float("nan")) -> Segment:
    """Statistics of error samples e (K, n) taken at times t (K,)."""
    if len(t) == 0:
        return Segment(law, 0.0, float("nan"), float("nan"), saturations, float("nan"))
    norms = np.linalg.norm(e, axis=1)
    rate = len(t) / wall_time if wall_time and np.isfinite(wall_time) else float("nan")
    return Segment(law, float(t[-1] - t[0]), float(np.sqrt(np.mean(norms**2))),
                   float(np.abs(e).max()), int(saturations), rate)


def table(segments: Sequence[Segment]) -> str:
    """A Markdown table, one row per segment."""
    rows = ["| law | duration [s] | RMS ‖e‖ [rad] | max ‖e‖∞ [rad] | saturated steps | "
            "loop rate [Hz] |", "|---|---:|---:|---:|---:|---:|"]
    for s in segments:
        rate = "-" if not np.isfinite(s.loop_rate) else f"{s.loop_rate:,.0f}"
        rows.append(f"| {s.law} | {s.duration:.2f} | {s.rms_error:.2e} | {s.max_error:.2e} | "
                    f"{s.saturations} | {rate} |")
    return "\n".join(rows)
