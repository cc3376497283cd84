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
    wall-clock matter, the guard catching it is not. Nor is a controller's process stalled
    for over command_timeout (Fast DDS at the start, see the README): the sim then applies zero
    torque as specified and the arm drops; its /diagnostics count the spell."""
    result = soak.run(seconds, realtime, log_dir=tmp_path, quiet=True)
    assert result.alive
    assert result.switches >= int(seconds // 5) and result.trajectories >= int(seconds) - 1
    assert len(result.max_errors()) >= 2  # more than one law ran
    assert not result.failures(realtime, timing=False), (
        result.failures(realtime, timing=False),
        [(w.t, w.rss, w.law, w.max_error, w.missed, w.guard_trips, w.zero_torque)
         for w in result.windows],
        _warnings(tmp_path))


def _warnings(log_dir: Path) -> dict[str, list[str]]:
    """The nodes' WARN and ERROR lines (the last 20 of each log): a failed run's tmp_path is
    gone once pytest has made three more, and these say what happened (a sim that zeroed
    the torque after command_timeout, a guard trip, a refused switch)."""
    return {f.name: [ln for ln in f.read_text(errors="replace").splitlines()
                     if "WARN" in ln or "ERROR" in ln][-20:] for f in sorted(log_dir.glob("*.log"))}


def _windows(errors, trips=(), spells=()):
    """One-second windows of a realtime joint-law run with these errors (rad); ``trips`` and
    ``spells`` are the windows at which the guard's and the sim's cumulative counts rise."""
    return soak.Result(windows=[
        soak.Window(t=float(i + 1), rss=(1000, 1000), law="inverse_dynamics", max_error=e,
                    missed=0, guard_trips=sum(1 for k in trips if k <= i),
                    zero_torque=sum(1 for k in spells if k <= i))
        for i, e in enumerate(errors)])


@pytest.mark.parametrize(("trips", "spells", "fails"), [
    ((), (), True),  # beyond the bound and nothing held the arm: the law's fault
    ((3,), (), False),  # the guard tripped (reported up to 2 windows later)
    ((), (2,), False),  # the sim went to zero torque: the controller stalled
    ((), (7,), True),  # a spell long after the window does not excuse it
    ((), (1,), True),  # nor one counted in the window before it (it had come before)
    ((), (0,), False),  # a spell in the first window (against the count at the start)
])
def test_a_realtime_window_beyond_the_bound_fails_unless_the_guard_or_the_sim_held(
        trips, spells, fails):
    first = 0 in spells  # the CI failure's case: the first window
    errors = [0.01] * 8
    errors[0 if first else 2] = 0.43
    r = _windows(errors, trips, spells)
    bad = r.failures(realtime=True, timing=False)
    assert bool(bad) == fails, bad
    if fails:
        assert "0.43 > 0.2 at t = 3 s" in bad[0]
    assert r.failures(realtime=True, timing=True)  # the benchmark excuses nothing


def test_a_spell_already_counted_when_the_run_began_excuses_no_window():
    r = _windows([0.43] + [0.01] * 7, spells=(0,))
    r.at_start = (0, 1)
    assert r.failures(realtime=True, timing=False)
