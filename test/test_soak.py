"""The CI version of bench/soak.py: 20 s of lockstep and 10 s of realtime with a trajectory
every second and a law switch every 5 s (joint and task laws). Same checks as the 10-minute
benchmark but one: nodes alive, RSS growth < 5 % after warm-up, tracking error bounded for
every law. The realtime missed-deadline trend is a wall-clock judgement that failed
intermittently on the shared 2-core CI machine (212/s -> 561/s once): it stays in
bench/soak.py."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(240)

_spec = importlib.util.spec_from_file_location(
    "soak", Path(__file__).resolve().parent.parent / "bench" / "soak.py")
soak = importlib.util.module_from_spec(_spec)
sys.modules["soak"] = soak  # dataclasses look their module up while the class is made
_spec.loader.exec_module(soak)


@pytest.mark.parametrize(("seconds", "realtime"), [(20.0, False), (10.0, True)])
def test_short_soak_keeps_memory_flat_and_every_law_bounded(tmp_path, seconds, realtime):
    """Lockstep: every window's error within its bound. Realtime: the same, except where the
    machine did not keep up and the loop diverged: there the divergence guard must have held
    the arm (a window beyond the bound with no guard trip fails). On this 2-core class the
    controller's reply missed 20-40 % of the 1 kHz periods on some days (issue 12), and
    pd_plus then diverged on joint 3 until the guard's safe hold; whether that happens is a
    wall-clock matter, the guard catching it is not."""
    result = soak.run(seconds, realtime, log_dir=tmp_path, quiet=True)
    assert result.alive
    assert result.switches >= int(seconds // 5) and result.trajectories >= int(seconds) - 1
    assert len(result.max_errors()) >= 2  # more than one law ran
    assert not result.failures(realtime, timing=False), (
        result.failures(realtime, timing=False),
        [(w.t, w.rss, w.law, w.max_error, w.missed, w.guard_trips) for w in result.windows],
        _warnings(tmp_path))


def _warnings(log_dir: Path) -> dict[str, list[str]]:
    """The nodes' WARN and ERROR lines (the last 20 of each log): a failed run's tmp_path is
    gone once pytest has made three more, and these say what happened (a sim that zeroed
    the torque after command_timeout, a guard trip, a refused switch)."""
    return {f.name: [ln for ln in f.read_text(errors="replace").splitlines()
                     if "WARN" in ln or "ERROR" in ln][-20:] for f in sorted(log_dir.glob("*.log"))}
