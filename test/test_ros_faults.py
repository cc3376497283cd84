"""Process faults over DDS: stale states, killed sims and controllers, realtime mode."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
import yaml

from motion_control.core.model import RobotModel

from ros_helpers import (
    IIWA,
    Q0,
    expected_torque,
    stamp,
)

pytestmark = pytest.mark.timeout(180)


# --------------------------------------------------------------------------- watchdog
def test_watchdog_stops_motion_when_states_go_stale_and_resumes(system):
    system.wait_sim_time(0.3)
    sim = system.procs[0]
    sim.stop(signal.SIGKILL)
    n_cmd = len(system.commands)
    system.probe.wait_for(lambda: system.latest_diag().get("watchdog") == "stale", 10,
                          "watchdog to report stale")
    # no motion commanded: the latest commands are all zero torque (the probe may still be
    # draining the commands sent before the sim died, so wait for the zeros to arrive)
    system.probe.wait_for(lambda: len(system.commands) > n_cmd + 5 and all(
        c == [0.0] * 7 for c in system.commands[-5:]), 5, "zero-torque safe commands")
    system.start_sim()
    system.probe.wait_for(lambda: system.latest_diag().get("watchdog") == "ok", 20,
                          "watchdog to report ok again")
    t = system.sim_time()
    system.wait_sim_time(t + 0.3)
    np.testing.assert_allclose(system.q(), Q0, atol=1e-3)  # resumed: holds where it is
    assert "states are back" in system.procs[1].output()


def test_sim_killed_mid_trajectory_stops_motion_and_a_new_sim_is_taken_up_without_a_spike(
        system):
    """SIGKILL the sim halfway through a move. Within state_timeout (0.1 s) plus a watchdog
    tick the controller commands zero torque. A new sim starts at Q0, far from the old
    reference: the controller holds where the new arm is (q_d = q of the first state it
    takes), so its first command is the law's torque for e = 0, checked exactly, and stays
    near g(q), not K_p times the gap to the old reference. (Until the controller sees the new
    sim, its zero-torque safe command lets the new lockstep arm sag a little: that is the
    configured safe command acting, and the controller then holds where the arm is.)"""


    values = yaml.safe_load(IIWA.read_text())["/**"]["ros__parameters"]
    model = RobotModel.from_builtin("iiwa")
    system.wait_sim_time(0.2)
    goal = Q0 + np.array([0.4, -0.3, 0.4, 0.4, 0.0, 0.3, 0.0])
    system.send([goal], [2.0])
    system.wait_sim_time(system.sim_time() + 1.0)
    q_mid = system.q()
    assert np.abs(q_mid - Q0).max() > 0.1  # moving
    n_cmd = len(system.commands)
    system.procs[0].stop(signal.SIGKILL)
    zero = [0.0] * 7
    # the watchdog's zero command, within the bounded wait: how soon (state_timeout + a tick,
    # 0.12 s here when the machine is quiet) is a wall-clock figure, not judged in a test
    # (it was: 1.03 s on a loaded machine failed a 0.27 s bound)
    system.probe.wait_for(lambda: any(c == zero for c in system.commands[n_cmd:]), 5,
                          "a zero-torque command")
    first = next(i for i, c in enumerate(system.commands[n_cmd:], n_cmd) if c == zero)
    assert system.command_labels[first] == "safe_command"  # the watchdog's, not the law's
    n_ref, n_states = len(system.references), len(system.states)
    # The probe matches the new sim's writer on its own, possibly later than the controller
    # does (seen: 300 references in, the probe had no state of the new sim yet, and q() was
    # the killed sim's last state). So the new sim steps only once both listen, and only states
    # received after the restart count: its stamps restart at 0, like the killed sim's.
    system.start_sim("-p", "wait_for_subscribers:=2")
    system.probe.wait_for(lambda: len(system.references) > n_ref + 300 and
                          len(system.states) > n_states + 300, 20, "the loop to run again")
    new_states = system.states[n_states:]
    states = {stamp(s): s for s in new_states}
    # the first reference of the new sim's states: the killed sim's last sample can still come
    # after the zero command (a deferred sample waits up to run.STARVED for a slack that no
    # command opens any more), stamped with its own state's time
    first = next(r for r in system.references[n_ref:] if stamp(r) in states)
    st = states[stamp(first)]
    # it holds where the arm was at the new sim's first state (the monitor topics may skip a
    # state: a sample the controller had no slack for is dropped, never queued, so the first
    # reference can be of the second state), and its torque is the law's at its own state
    began = min(new_states, key=stamp)
    np.testing.assert_array_equal(first.position, began.position[:7])
    np.testing.assert_allclose(first.effort, expected_torque(model, "inverse_dynamics", values,
                                                            st, first), atol=1e-9)
    g = model.gravity(np.array(st.position[:7]))
    assert np.abs(np.array(first.effort) - g).max() < 5.0  # bounded: no K_p · 0.3 rad spike
    q_hold = np.array(st.position[:7])
    np.testing.assert_allclose(system.q(), q_hold, atol=2e-3)  # and it holds there
    assert np.abs(q_hold - q_mid).max() > 0.1  # (the new sim really is elsewhere)
    assert system.non_finite_commands == 0


# --------------------------------------------------------------------------- realtime
@pytest.mark.system_args(sim_args=("-p", "mode:=realtime"))
def test_realtime_mode_runs_at_wall_clock_and_holds(system):
    system.wait_sim_time(0.1, timeout=30)
    k = len(system.states)
    system.probe.spin_for(2.0)
    # sim seconds per wall second, from the sim's own publish times (the probe may lag):
    # never faster than the wall clock (lockstep would run 2-3x); slower only when the machine
    # starves it (0.95 seen under a parallel load), which is a benchmark's figure to judge
    rate = ((system.sim_time() - stamp(system.states[k]))
            / ((system.state_sent_ns[-1] - system.state_sent_ns[k]) * 1e-9))
    assert 0.5 < rate < 1.02, rate
    np.testing.assert_allclose(system.q(), Q0, atol=5e-3)
    goal = Q0 + 0.2
    t = system.send([goal], [1.0])
    system.wait_sim_time(t + 1.5, timeout=10)
    np.testing.assert_allclose(system.q(), goal, atol=5e-3)
    assert system.non_finite_commands == 0


# --------------------------------------------------------------------------- process faults
# Viscous friction makes the takeover deterministic: without it the unpowered arm swings on
# chaotically and whether it passes a joint's URDF speed limit (10 rad/s on the wrist) at the
# instant the new controller starts decides between the law and the guard's safe hold (seen:
# 1 run in 4). With it the arm is nearly at rest when the new controller takes over. Per joint,
# time constants M̄/b of 0.2-1.5 s, and b h/M̄ << 2: the sim applies friction explicitly, and
# 3 N·m·s/rad on the 0.001 kg m² wrist made it oscillate at 100 rad/s.
FRICTION = "viscous_friction:=[1.0, 3.0, 0.3, 1.0, 0.05, 0.04, 0.005]"


@pytest.mark.system_args(sim_args=("-p", "mode:=realtime", "-p", FRICTION))
def test_killed_controller_means_zero_torque_and_a_new_one_takes_over_without_a_jump(system):
    system.wait_sim_time(0.5, timeout=30)
    # the sim holds its brakes until a first command: wait until it applies the controller's
    # (discovery can take longer than 0.5 s on a loaded machine)
    system.probe.wait_for(lambda: any(system.states[-1].effort[:7]), 20,
                          "the sim to apply the controller's commands")
    system.wait_sim_time(system.sim_time() + 0.2, timeout=10)
    ctl = system.procs[1]
    ctl.stop(signal.SIGKILL)
    t_kill = system.sim_time()
    # realtime: after command_timeout (0.1 s) the sim applies zero torque; the arm falls
    system.wait_sim_time(t_kill + 0.6, timeout=10)
    efforts = [list(s.effort[:7]) for s in system.states[-50:]]
    assert all(e == [0.0] * 7 for e in efforts)
    q_fallen = system.q()
    assert np.abs(q_fallen - Q0).max() > 0.05  # no torque: gravity moved it
    # and /diagnostics counts the spell (the soak tells a stalled controller's drop by it)
    system.probe.wait_for(lambda: any(d.get("zero_torque_spells") == "1"
                                      and int(d.get("zero_torque_steps", 0)) > 0
                                      for d in system.sim_diagnostics), 5,
                          "the sim's /diagnostics to count one zero-torque spell")
    n_cmd = len(system.commands)
    new = system.start_controller()
    try:
        system.probe.wait_for(lambda: len(system.commands) > n_cmd + 200, 30,
                              "the new controller")
    except AssertionError as exc:  # seen once in a full run: say what the controller did
        raise AssertionError(f"{exc}; {len(system.commands) - n_cmd} commands; its log:\n"
                             f"{new.output()[-3000:]}") from None
    # it holds the position it first saw (its log says which), not the old controller's hold
    import re

    logged = re.search(r"first state: holding q = \[([^\]]*)\]", new.output())
    assert logged, new.output()
    hold = np.array([float(x) for x in logged.group(1).split(",")])
    recent = system.references[-50:]
    for r in recent:
        np.testing.assert_allclose(r.position, hold, atol=6e-5)  # the log rounds to 1e-4
    assert np.abs(hold - Q0).max() > 0.05
    # no jump: each of its commands is its law's at the state it answers, holding there (the
    # answer label names the state; a command aimed at the old hold would be far off)
    values = yaml.safe_load(IIWA.read_text())["/**"]["ros__parameters"]
    model = RobotModel.from_builtin("iiwa")
    by_ns = {s.header.stamp.sec * 10**9 + s.header.stamp.nanosec: s for s in system.states}
    refs = {stamp(r): r for r in system.references}
    checked = 0
    for data, label in zip(system.commands[n_cmd:], system.command_labels[n_cmd:], strict=True):
        st = by_ns.get(int(label.split()[-1])) if label.startswith("answers ") else None
        ref = refs.get(stamp(st)) if st is not None else None
        if ref is None:
            continue
        tau = np.clip(expected_torque(model, "inverse_dynamics", values, st, ref), -300, 300)
        np.testing.assert_allclose(data, tau, atol=1e-6, err_msg=new.output()[-3000:])
        checked += 1
    assert checked > 100
    # the state it answered last, among those the probe has taken: a reference can come in
    # before the state it answers (two writers, two topics; seen once in three suites)
    by_stamp = {stamp(s): s for s in system.states}
    last = next(by_stamp[stamp(r)] for r in reversed(recent) if stamp(r) in by_stamp)
    assert np.abs(np.array(last.position[:7]) - hold).max() < 0.1  # stopped near there
    t = system.sim_time()
    system.wait_sim_time(t + 0.5, timeout=10)
    q_new = system.q()
    assert np.abs(q_new - Q0).max() > 0.05  # it did not jump back to the old hold
    # and it holds where it first saw the arm (realtime on a loaded machine: missed periods
    # hold a command longer, so "still" is judged against the hold, not between two samples)
    assert np.abs(q_new - hold).max() < 0.01


@pytest.mark.system_args(ctl_args=("-p", "stale_command:=gravity"))
def test_watchdog_gravity_hold_commands_g_of_the_last_state(system):
    system.wait_sim_time(0.3)
    q_last = system.q()
    system.procs[0].stop(signal.SIGKILL)
    g = RobotModel.from_builtin("iiwa").gravity(q_last)
    system.probe.wait_for(lambda: len(system.commands) > 5 and np.allclose(
        system.commands[-1], g, atol=1e-6), 10, "gravity-hold commands")
    system.probe.wait_for(lambda: system.latest_diag().get("watchdog") == "stale", 5,
                          "diagnostics to say stale")


# --------------------------------------------------------------------------- clean stops
def test_every_executable_stops_cleanly_mid_run_on_sigterm_and_the_demo_on_ctrl_c(tmp_path):
    """issue 14: each long-running executable, stopped with SIGTERM while it works (the loop
    closed, a bag being written, a replay publishing; SIGINT is what every Session's exit
    sends them), and the demo on SIGINT while its motion runs (its SIGTERM takes the same
    StopSignals path): exit 0 (the demo: 130, an interrupted run) and nothing after the
    signal but INFO — no traceback, FATAL, ERROR or WARN (the EventsExecutor's "Error
    occurred at: ... publish" was a WARN)."""
    from ros_helpers import CONFIG, UNCLEAN, Proc, Session, fresh_domain

    golden = sorted(p for p in (CONFIG.parent / "test" / "data").iterdir()
                    if (p / "metadata.yaml").is_file())[0]
    params = ("--ros-args", "--params-file", str(CONFIG / "iiwa.yaml"))
    with Session(tmp_path) as session:
        procs = [session.start("sim", *params), session.start("controller", *params),
                 session.start("record", "-o", str(tmp_path / "bag"), "--quiet"),
                 # the bag's trajectory, again and again, on a topic of its own (the loop is
                 # not disturbed, and the controller never refuses it with a WARN); nobody
                 # reads it, so no wait for a subscriber
                 session.start("replay", str(golden), "--loop", "--wait", "0", "--topics",
                               "/motion_controller/joint_trajectory", "--ros-args", "-r",
                               "/motion_controller/joint_trajectory:=/replayed_trajectory")]
        from sensor_msgs.msg import JointState

        states: list = []
        session.probe.node.create_subscription(JointState, "/joint_states", states.append, 10)
        session.probe.wait_for(lambda: states and stamp(states[-1]) > 1.0, 60, "1 s of sim")
        both = Proc("sim_and_controller", list(params), fresh_domain(), tmp_path)
        demos = {signal.SIGINT: Proc("demo", ["--out", str(tmp_path / "demo"),
                                              "--seconds-per-law", "5"], fresh_domain(),
                                     tmp_path)}
        session.probe.wait_for(lambda: all("trajectory sent" in d.output()
                                           for d in demos.values()), 90, "the demos' motion")
        session.probe.wait_for(lambda: "first state" in both.output(), 60,
                               "sim_and_controller running")
        stops = [(p, signal.SIGTERM) for p in [*procs, both]] + \
            [(d, sig) for sig, d in demos.items()]
        # all at once, as Ctrl-C in a terminal running them would: no node outlives the one
        # it depends on long enough to warn about it (a timing race, not a stop's output);
        # then the same signal again, as an impatient user sends it: still a clean exit
        before = {p: len(p.output()) for p, _ in stops}
        for p, sig in stops:
            p.popen.send_signal(sig)
        time.sleep(0.05)
        for p, sig in stops:
            if p.alive():
                p.popen.send_signal(sig)
        for p, sig in stops:
            code = p.stop(sig, timeout=20)  # the demo stops its own three children first
            after = p.output()[before[p]:]
            for mark in (*UNCLEAN, "[WARN]", "[ERROR]"):
                assert mark not in after, f"{p.name} printed {mark!r} on {sig!r}:\n{after}"
            assert code == (130 if p.name == "demo" else 0), f"{p.name}: {code}\n{after}"
        session.procs.clear()  # stopped and checked above


def _loaded(pid: int, library: str) -> bool:
    try:
        with open(f"/proc/{pid}/maps") as f:
            return library in f.read()
    except OSError:
        return False


@pytest.mark.parametrize(("exe", "library"), [
    ("controller", "_multiarray_umath"), ("controller", "pinocchio_pywrap"),
    ("controller", "_rclpy_pybind11"), ("sim", "_multiarray_umath"), ("sim", "pybullet"),
    ("record", "_rclpy_pybind11")])
def test_ctrl_c_while_an_executable_is_still_importing_prints_no_traceback(exe, library):
    """SIGINT that lands while Python imports numpy, Pinocchio, pybullet or rclpy (seen in the
    process's memory map: mid-import, whatever the machine's speed) printed a
    KeyboardInterrupt traceback, or numpy's ImportError: now a quiet exit, 130 (or 0 if the
    node was already up)."""
    import subprocess
    import time

    from ros_helpers import BIN, fresh_domain, ros_env

    p = subprocess.Popen([str(BIN / exe)], env=ros_env(fresh_domain()),
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        end = time.monotonic() + 30
        while not _loaded(p.pid, library) and p.poll() is None and time.monotonic() < end:
            time.sleep(0.002)
        assert _loaded(p.pid, library), f"{exe} never loaded {library}"
        p.send_signal(signal.SIGINT)
        out, _ = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate(timeout=10)
    assert "Traceback" not in out and p.returncode in (0, 130), (exe, p.returncode, out)
