"""The 1 kHz loop's plumbing: the realtime sim stepping on the executor's thread, /clock and the
monitor topics below the step rate by default, and the opt-in realtime scheduling (real rclpy
over DDS, real pybullet; no wall-time assertions beyond 'it steps at all, once per period')."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.ros.run import make_executor, spin_once_paced

from ros_helpers import BIN, IIWA, Proc, fresh_domain, ros_env, threads

pytestmark = pytest.mark.timeout(120)
JOINTS = list(BUILTIN_ROBOTS["iiwa"].joints)


def _context(*args: str) -> Context:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=fresh_domain(), args=["x", "--ros-args", *args])
    return ctx


@contextmanager
def _controller_and_probe():
    """(node, probe, wait): a ControllerNode (iiwa's params file) and
    a probe node on one fresh context and one EventsExecutor; ``wait(until, timeout=10)`` spins
    until ``until()`` or the timeout. Torn down on leaving."""
    from motion_control.ros.controller_node import ControllerNode

    ctx = _context("--params-file", str(IIWA))
    node = ControllerNode(context=ctx)
    probe = rclpy.create_node("probe", context=ctx)
    ex = make_executor("events", ctx)
    ex.add_node(node)
    ex.add_node(probe)

    def wait(until, timeout: float = 10.0) -> None:
        end = time.monotonic() + timeout
        while not until() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)

    try:
        yield node, probe, wait
    finally:
        ex.shutdown(timeout_sec=1.0)
        probe.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_the_realtime_sim_steps_on_the_spinning_thread_at_its_deadlines():
    """No thread of its own: spin_once_paced steps it, one step per elapsed period, and serves
    a subscription of the same executor in between (its /clock every clock_every = 10 steps)."""
    from sim_bridge.node import SimNode

    ctx = _context("-p", "mode:=realtime", "-p", "robot:=iiwa")
    threads = threading.active_count()
    sim = SimNode(context=ctx)
    probe = rclpy.create_node("probe", context=ctx)
    clocks: list[int] = []
    states: list[int] = []
    probe.create_subscription(ClockMsg, "/clock",
                              lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
    probe.create_subscription(JointState, "/joint_states",
                              lambda m: states.append(m.header.stamp.nanosec), 1000)
    ex = make_executor("events", ctx)
    ex.add_node(sim)
    ex.add_node(probe)
    try:
        assert threading.active_count() == threads  # no stepping thread was started
        t0, steps0 = time.perf_counter(), sim.world.steps
        while time.perf_counter() - t0 < 1.0:
            spin_once_paced(ex, sim)
        # the periods that ended in the last turns are caught up before counting: a stall just
        # before the window's end left that many steps still due (CI: 996 steps in 1.001 s)
        end = time.perf_counter() + 0.5
        while sim.next_deadline() <= time.perf_counter() < end:
            spin_once_paced(ex, sim)
        elapsed, steps = time.perf_counter() - t0, sim.world.steps - steps0
        # one step per period that ended: a late period is caught up; only a stall of over 50
        # periods (a loaded machine) is dropped, and counted
        periods = elapsed / sim.world.config.time_step
        assert abs(steps + sim.skipped_periods - periods) <= 3, (steps, elapsed)
        assert steps >= 0.5 * periods
        end = time.monotonic() + 2.0
        while len(states) < 0.8 * steps and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert len(states) >= 0.8 * steps  # the probe was served between the steps
        gaps = np.diff(clocks)
        assert len(gaps) > 10 and set(gaps.tolist()) == {10_000_000}  # /clock at 100 Hz
    finally:
        ex.shutdown(timeout_sec=1.0)
        probe.destroy_node()
        sim.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_with_use_sim_time_the_sim_keeps_the_worlds_time_without_reading_its_own_clock():
    """The sim publishes /clock; with use_sim_time (the params files set it for every node) its
    own clock is the world's, set where /clock is published, not through a reader of its own
    /clock (each such message cost ~45 µs of callback in one process). A probe still reads
    /clock, and use_sim_time stays what the user set."""
    from sim_bridge.node import SimNode

    ctx = _context("-p", "mode:=realtime", "-p", "robot:=iiwa", "-p", "use_sim_time:=true")
    sim = SimNode(context=ctx)
    probe = rclpy.create_node("probe", context=ctx)
    clocks: list[int] = []
    probe.create_subscription(ClockMsg, "/clock",
                              lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
    ex = make_executor("events", ctx)
    ex.add_node(sim)
    ex.add_node(probe)
    try:
        assert sim.get_parameter("use_sim_time").value is True
        assert not [s for s in sim.subscriptions if s.topic_name == "/clock"]
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < 0.5:
            spin_once_paced(ex, sim)
        ns = sim.get_clock().now().nanoseconds
        # the last /clock published: a multiple of clock_every = 10 steps, at most 10 steps old
        assert ns % 10_000_000 == 0 and 0 < sim.world.time_ns - ns < 10_000_000 + 1, (
            ns, sim.world.time_ns)
        end = time.monotonic() + 2.0
        while (not clocks or clocks[-1] < ns) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert clocks and clocks[-1] == ns  # what the probe read is the sim's own time
    finally:
        ex.shutdown(timeout_sec=1.0)
        probe.destroy_node()
        sim.destroy_node()
        rclpy.try_shutdown(context=ctx)


class _AlwaysLate:
    """A paced node that is always behind: its deadline is always past (by a second), and
    no state it offered awaits an answer."""

    period = 0.001

    def __init__(self) -> None:
        self.steps = 0

    def awaiting_answer(self) -> bool:
        return False

    def next_deadline(self) -> float:
        return time.perf_counter() - 1.0

    def on_deadline(self) -> None:
        self.steps += 1


def test_a_loop_that_stays_late_still_serves_its_callbacks():
    """A realtime loop that cannot catch up (a loaded machine) keeps taking the commands that
    arrive: each late step first serves a ready callback. Stepping alone starved them: the
    sim held no command for 0.1 s and zeroed the torque while its controller was alive."""
    from std_msgs.msg import Float64MultiArray

    ctx = _context()
    node = rclpy.create_node("late", context=ctx)
    got: list[float] = []
    node.create_subscription(Float64MultiArray, "cmd", lambda m: got.append(m.data[0]), 10)
    pub = node.create_publisher(Float64MultiArray, "cmd", 10)
    ex = make_executor("events", ctx)
    ex.add_node(node)
    paced = _AlwaysLate()
    try:
        end = time.monotonic() + 10
        while not pub.get_subscription_count() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for k in range(1, 21):
            pub.publish(Float64MultiArray(data=[float(k)]))
            end = time.monotonic() + 2.0
            while len(got) < k and time.monotonic() < end:
                spin_once_paced(ex, paced)
        assert got == [float(k) for k in range(1, 21)], got
        assert paced.steps >= 20  # and it stepped at every turn
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


class _JustDue:
    """A paced node whose step fell due just now (on time), its last state answered or not;
    ``order`` records what ran: its steps and a subscription's callbacks."""

    period = 0.001

    def __init__(self, answered: bool, order: list[str]) -> None:
        self.awaiting, self.order = not answered, order
        self.deadline = time.perf_counter()

    def next_deadline(self) -> float:
        return self.deadline

    def awaiting_answer(self) -> bool:
        return self.awaiting

    def on_deadline(self) -> None:
        self.order.append("step")


@pytest.mark.parametrize("answered", [True, False])
def test_a_due_step_serves_a_ready_callback_first_only_while_its_answer_is_out(answered):
    """Due and on time: with the state's answer in, the step goes at once (the ready callback
    waits for the next turn: it cannot be the answer); without it, the callback that is ready,
    which may be the answer, is served first."""
    from std_msgs.msg import Float64MultiArray

    ctx = _context()
    node = rclpy.create_node("due", context=ctx)
    order: list[str] = []
    node.create_subscription(Float64MultiArray, "cmd", lambda m: order.append("callback"), 10)
    pub = node.create_publisher(Float64MultiArray, "cmd", 10)
    ex = make_executor("events", ctx)
    ex.add_node(node)
    try:
        end = time.monotonic() + 10
        while not pub.get_subscription_count() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        pub.publish(Float64MultiArray(data=[1.0]))
        time.sleep(0.2)  # the sample is in the executor's queue: the callback is ready
        paced = _JustDue(answered, order)
        spin_once_paced(ex, paced)
        assert order == (["step"] if answered else ["callback", "step"]), order
        if answered:  # and the next turn serves it
            end = time.monotonic() + 2.0
            while order == ["step"] and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            assert order == ["step", "callback"]
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_due_step_takes_an_answer_two_callbacks_away_in_one_process():
    """In one process the answer is two ready callbacks away from a due step: the controller's
    state callback publishes it, then the sim's command callback takes it. Both are served
    before the step (one only: the step found the answer published and not taken, a miss)."""
    from std_msgs.msg import Float64MultiArray

    ctx = _context()
    node = rclpy.create_node("chain", context=ctx)
    order: list[str] = []
    paced = _JustDue(False, order)
    answer_pub = node.create_publisher(Float64MultiArray, "answer", 10)

    def on_state(m):
        order.append("state")
        answer_pub.publish(m)

    def on_answer(m):
        order.append("answer")
        paced.awaiting = False

    node.create_subscription(Float64MultiArray, "state", on_state, 10)
    node.create_subscription(Float64MultiArray, "answer", on_answer, 10)
    state_pub = node.create_publisher(Float64MultiArray, "state", 10)
    ex = make_executor("events", ctx)
    ex.add_node(node)
    try:
        end = time.monotonic() + 10
        while not (state_pub.get_subscription_count() and answer_pub.get_subscription_count()) \
                and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        state_pub.publish(Float64MultiArray(data=[1.0]))
        time.sleep(0.2)  # the state's callback is ready
        paced.deadline = time.perf_counter()
        spin_once_paced(ex, paced)
        assert order == ["state", "answer", "step"], order
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_by_default_the_monitor_topics_carry_every_tenth_command():
    """~/reference and ~/error at a tenth of the state rate (monitor_every = 10), each stamped
    with the state it answers; the command answers every state."""
    from std_msgs.msg import Float64MultiArray

    with _controller_and_probe() as (node, probe, wait):
        refs, errs, cmds = [], [], []
        probe.create_subscription(JointState, "/motion_controller/reference",
                                  lambda m: refs.append(m.header.stamp.nanosec), 100)
        probe.create_subscription(JointState, "/motion_controller/error",
                                  lambda m: errs.append(m.header.stamp.nanosec), 100)
        probe.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                  lambda m: cmds.append(1), 1000)
        pub = probe.create_publisher(JointState, "/joint_states", 1000)
        wait(lambda: pub.get_subscription_count() and node._ref_pub.get_subscription_count()
             and node._cmd_pub.get_subscription_count())
        q0 = list(BUILTIN_ROBOTS["iiwa"].home)
        for k in range(1, 101):
            msg = JointState(name=JOINTS, position=q0, velocity=[0.0] * 7)
            msg.header.stamp.nanosec = k * 1_000_000
            pub.publish(msg)
            wait(lambda k=k: len(cmds) >= k, 2.0)
        wait(lambda: min(len(refs), len(errs)) >= 10, 2.0)
        assert len(cmds) == 100
        assert refs == errs, (refs, errs)
        assert refs == [k * 10_000_000 for k in range(1, 11)], refs


def _scheduling(pid: int, skip: str = "") -> tuple[set[int], set[frozenset[int]]]:
    """The scheduling policies and CPU sets of every thread of a process (but those named
    ``skip``)."""
    policies, cpus = set(), set()
    for tid, name in threads(pid).items():
        if skip and name == skip:
            continue
        policies.add(os.sched_getscheduler(tid))
        cpus.add(frozenset(os.sched_getaffinity(tid)))
    return policies, cpus


def _thread_policies(pid: int, name: str) -> list[int]:
    """The scheduling policy of each thread of a process named ``name``."""
    return [os.sched_getscheduler(tid) for tid, n in threads(pid).items() if n == name]


def _may_use_fifo() -> bool:
    try:
        out = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, "
                              "os.SCHED_FIFO, os.sched_param(1))"], capture_output=True,
                             timeout=10)
    except OSError:
        return False
    return out.returncode == 0


def _timer_slack_ns(pid: int) -> int | None:
    """The main thread's timer slack (ns) from /proc, or None where it cannot be read."""
    try:
        return int(Path(f"/proc/{pid}/timerslack_ns").read_text())
    except (OSError, ValueError):
        return None


@pytest.mark.skipif(_timer_slack_ns(os.getpid()) is None, reason="no /proc/PID/timerslack_ns")
@pytest.mark.parametrize("mode, slack", [("realtime", 1), ("lockstep", None)])
def test_the_realtime_sims_waiting_thread_has_a_1_ns_timer_slack(mode, slack, tmp_path):
    """The thread waiting for a realtime sim's deadlines wakes on time: its timer slack is 1 ns
    (50 µs, the kernel's default, made each wake-up ~60 µs late). A lockstep sim, which waits
    only for commands, keeps the default it started with."""
    default = _timer_slack_ns(os.getpid())
    p = Proc("sim", ["--ros-args", "--params-file", str(IIWA), "-p", f"mode:={mode}"],
             fresh_domain(), tmp_path)
    try:
        end = time.monotonic() + 30
        while "dt = " not in p.output() and p.alive() and time.monotonic() < end:
            time.sleep(0.1)
        assert "dt = " in p.output(), p.output()
        expected = default if slack is None else slack
        end = time.monotonic() + 10  # set when the spin loop starts, right after the log line
        while _timer_slack_ns(p.popen.pid) != expected and time.monotonic() < end:
            time.sleep(0.05)
        assert _timer_slack_ns(p.popen.pid) == expected
    finally:
        assert p.stop() == 0


@pytest.mark.skipif(not _may_use_fifo(), reason="this machine refuses SCHED_FIFO to tests")
@pytest.mark.parametrize("executable", ["sim", "controller"])
def test_realtime_priority_and_cpu_affinity_apply_to_every_thread(executable, tmp_path):
    domain = fresh_domain()
    p = Proc(executable, ["--ros-args", "--params-file", str(IIWA), "-p", "mode:=realtime",
                          "-p", "realtime_priority:=10", "-p", "cpu_affinity:=0"],
             domain, tmp_path)
    try:
        end = time.monotonic() + 30
        while "scheduling:" not in p.output() and p.alive() and time.monotonic() < end:
            time.sleep(0.1)
        assert "SCHED_FIFO priority 10" in p.output() and "pinned to CPU 0" in p.output()
        policies, cpus = _scheduling(p.popen.pid, skip="parameters")
        assert policies == {os.SCHED_FIFO} and cpus == {frozenset({0})}
        # the controller's parameter thread (motion_control.ros.parameter_thread) is not
        # realtime: a law switch's build there never preempts the loop's CPU
        expected = [os.SCHED_OTHER] if executable == "controller" else []
        end = time.monotonic() + 10  # it starts after the scheduling is applied
        while _thread_policies(p.popen.pid, "parameters") != expected and \
                time.monotonic() < end:
            time.sleep(0.05)
        assert _thread_policies(p.popen.pid, "parameters") == expected
    finally:
        assert p.stop() == 0


@pytest.mark.parametrize("executable", ["sim", "controller"])
def test_refused_scheduling_is_a_warning_naming_what_to_change_and_the_node_runs(executable,
                                                                                tmp_path):
    """Without CAP_SYS_NICE (dropped with setpriv where we are root) and with a CPU the
    machine lacks: two warnings, the node keeps running at normal priority on every CPU."""
    domain = fresh_domain()
    prefix = []
    if os.geteuid() == 0:
        prefix = ["setpriv", "--bounding-set=-sys_nice", "--inh-caps=-sys_nice", "--"]
    cpu = os.cpu_count() + 5
    log = tmp_path / f"{executable}.log"
    with open(log, "w") as fh:
        popen = subprocess.Popen([*prefix, str(BIN / executable), "--ros-args",
                                  "--params-file", str(IIWA), "-p", "realtime_priority:=10",
                                  "-p", f"cpu_affinity:={cpu}"], env=ros_env(domain),
                                 stdout=fh, stderr=subprocess.STDOUT)
        try:
            end = time.monotonic() + 30
            while "realtime_priority 10 refused" not in log.read_text() and \
                    popen.poll() is None and time.monotonic() < end:
                time.sleep(0.1)
            time.sleep(0.5)
            text = log.read_text()
            assert popen.poll() is None, text  # still running
            assert "[WARN]" in text and f"cpu_affinity {cpu} refused" in text, text
            assert "realtime_priority 10 refused (Operation not permitted)" in text, text
            assert "CAP_SYS_NICE" in text and "ulimit -r" in text
            policies, cpus = _scheduling(popen.pid)
            assert policies == {os.SCHED_OTHER}
            assert cpus == {frozenset(os.sched_getaffinity(0))}
        finally:
            popen.send_signal(2)
            try:
                code = popen.wait(15)
            except subprocess.TimeoutExpired:  # never left running, even when it hangs
                popen.kill()
                code = popen.wait(5)
            assert code == 0


class _Clock:
    """A settable clock (s) for DeferredWork's starvation rule."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_deferred_work_waits_for_slack_does_each_job_once_and_never_starves():
    """Off the step path: a job waits until the slack covers its usual duration (the median of
    its last runs, INITIAL_COST before the first) plus IDLE_MARGIN; it is done once however
    often it was marked meanwhile (the latest data, a dropped sample counted), oldest first,
    and after STARVED s whatever the slack. Not attached to run()'s loop, a job is done at once."""
    from motion_control.ros.run import IDLE_MARGIN, INITIAL_COST, STARVED, DeferredWork

    clock, done = _Clock(), []

    def job(name, takes):
        def run():
            done.append(name)
            clock.t += takes[0]
        return run

    monitor_takes, diagnostics_takes = [1e-4], [1e-3]
    monitor, diagnostics = job("monitor", monitor_takes), job("diagnostics", diagnostics_takes)
    w = DeferredWork(lambda: 0.0, clock)
    w.due(monitor)
    assert done == ["monitor"]  # not attached: at once
    done.clear()
    w.attached = True
    w.due(monitor)
    w.due(diagnostics)
    w.due(monitor)  # marked again before it ran: one sample dropped
    assert done == [] and w.dropped == 1
    first = INITIAL_COST + IDLE_MARGIN
    assert not w.run_one(0.99 * first) and done == []  # too little slack for an unknown job
    assert w.run_one(first) and done == ["monitor"]  # the oldest first, one per turn
    assert w.cost(monitor) == pytest.approx(1e-4)  # what its run took
    assert w.run_one(1.0) and done == ["monitor", "diagnostics"]
    assert not w.run_one(1.0)  # nothing pending
    w.due(monitor)  # now known to be short: it fits where an unknown job did not
    assert w.run_one(1.01 * (1e-4 + IDLE_MARGIN)) and done[-1] == "monitor"
    monitor_takes[0] = 5e-3  # one run preempted for 5 ms: the shortest of its runs holds
    w.due(monitor)
    assert w.run_one(1.0) and w.cost(monitor) == pytest.approx(1e-4)
    w.due(monitor)
    assert w.run_one(1.01 * (1e-4 + IDLE_MARGIN))
    w.due(diagnostics)  # 1 ms long: 0.5 ms of slack is not enough
    assert not w.run_one(5e-4)
    clock.t += 0.9 * STARVED
    assert not w.run_one(0.0)
    clock.t += 0.2 * STARVED  # no period had room for it: done anyway
    assert w.run_one(0.0) and done[-1] == "diagnostics" and w.starved == 1


def test_a_burst_of_preempted_runs_does_not_keep_a_job_out_of_the_slack():
    """Most of a job's last runs preempted (a loaded moment): once the burst is over it fits
    in the slack its unpreempted runs fit in, as soon as one such run is among its last."""
    from motion_control.ros.run import COST_RUNS, IDLE_MARGIN, DeferredWork

    clock, takes = _Clock(), [1e-4]

    def monitor():
        clock.t += takes[0]

    w = DeferredWork(lambda: 0.0, clock)
    w.attached = True
    for t in [1e-4] + [2e-3] * (COST_RUNS - 2):  # one fast run, then a burst of slow ones
        takes[0] = t
        w.due(monitor)
        assert w.run_one(1.0)
    takes[0] = 1e-4
    w.due(monitor)
    assert w.run_one(1.01 * (1e-4 + IDLE_MARGIN))  # 0.2 ms of slack: it fits again


def test_against_a_lockstep_plant_monitoring_never_waits_for_slack():
    """The controller does its deferred work (here ~/error) within 0.2 ms of a command, when
    no state can be on its way yet; once the plant has shown it is lockstep (a re-offered
    state: it waits for our answers) at any time after it. A controller preempted after each
    publish otherwise dropped 1,066 of a lockstep run's ~8,000 monitor samples."""
    with _controller_and_probe() as (node, probe, wait):
        node.deferred.attached = True
        errs = []
        probe.create_subscription(JointState, "/motion_controller/error",
                                  lambda m: errs.append(m.header.stamp.nanosec), 100)
        pub = probe.create_publisher(JointState, "/joint_states", 100)
        wait(lambda: pub.get_subscription_count() > 0)
        msg = JointState(name=JOINTS, position=list(BUILTIN_ROBOTS["iiwa"].home),
                         velocity=[0.0] * 7)

        def state(k: int) -> bool:
            """State k answered, then 1 ms late: did the monitor job run?"""
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
            before = node.core.stats["states"] + node.core.stats["reoffers"]
            pub.publish(msg)
            wait(lambda: node.core.stats["states"] + node.core.stats["reoffers"] > before)
            time.sleep(0.001)  # the loop thread was away (preempted) for 1 ms
            return node.deferred.run_one(node.slack())

        ran = [state(k) for k in range(1, 31)]  # every 10th command is monitored
        assert not node.core.lockstep and not any(ran)  # no slack: pending (dropped if newer)
        state(30)  # the same stamp again: a lockstep sim re-offering its state
        assert node.core.lockstep
        ran = [state(k) for k in range(31, 61)]
        assert sum(ran) >= 3  # the pending one, then every monitored command's
        wait(lambda: len(errs) >= 3)
        assert len(errs) >= 3


def test_a_monitor_topic_no_one_reads_is_not_written():
    """With a reader on ~/error only, ~/error carries every tenth command while ~/reference
    and ~/controller_state are never written (their publish is never called); once a reader
    joins ~/reference, it gets the samples from then on."""
    with _controller_and_probe() as (node, probe, wait):
        writes = {"reference": 0, "controller_state": 0}
        for name, pub in (("reference", node._ref_pub), ("controller_state",
                                                         node.follow._state_pub)):
            def counted(msg, pub=pub, name=name, publish=pub.publish):
                writes[name] += 1
                publish(msg)
            pub.publish = counted
        errs, refs = [], []
        probe.create_subscription(JointState, "/motion_controller/error",
                                  lambda m: errs.append(m.header.stamp.nanosec), 100)
        pub = probe.create_publisher(JointState, "/joint_states", 1000)

        def states(ks):
            for k in ks:
                msg = JointState(name=JOINTS, position=list(BUILTIN_ROBOTS["iiwa"].home),
                                 velocity=[0.0] * 7)
                msg.header.stamp.nanosec = k * 1_000_000
                n = node.core.stats["commands"]
                pub.publish(msg)
                wait(lambda n=n: node.core.stats["commands"] > n, 2.0)

        wait(lambda: pub.get_subscription_count() and node._err_pub.get_subscription_count())
        states(range(1, 51))
        wait(lambda: len(errs) >= 5, 2.0)
        assert errs == [k * 10_000_000 for k in range(1, 6)], errs
        assert writes == {"reference": 0, "controller_state": 0}
        probe.create_subscription(JointState, "/motion_controller/reference",
                                  lambda m: refs.append(m.header.stamp.nanosec), 100)
        wait(lambda: node._ref_pub.get_subscription_count())
        states(range(51, 101))
        wait(lambda: len(refs) >= 5, 2.0)
        assert refs == [k * 10_000_000 for k in range(6, 11)], refs
        assert writes == {"reference": 5, "controller_state": 0}


def test_diagnostics_go_to_readers_only_and_the_message_is_refilled_in_place():
    """/diagnostics is not written while no one reads it; once a reader has matched it gets
    the control loop's status. The message is refilled, not rebuilt: a key keeps its KeyValue
    and takes its new value, a new key is appended, a key gone is dropped."""
    from diagnostic_msgs.msg import DiagnosticArray

    from motion_control.ros.messages import DiagnosticsMessage

    d = DiagnosticsMessage("n: loop", "arm")
    first = d.fill(b"\x00", "running", {"a": "1", "b": "2"})
    a_kv = first.values[0]
    second = d.fill(b"\x01", "stale", {"a": "3", "c": "4"})
    assert second is first and second.values[0] is a_kv
    assert [(kv.key, kv.value) for kv in second.values] == [("a", "3"), ("c", "4")]
    assert (second.level, second.message, second.name, second.hardware_id) == (
        b"\x01", "stale", "n: loop", "arm")

    with _controller_and_probe() as (node, probe, wait):
        writes = []
        publish = node._diag_pub.publish
        node._diag_pub.publish = lambda msg: (writes.append(1), publish(msg))
        got = []
        node._publish_diagnostics()
        assert writes == []
        probe.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
        wait(lambda: node._diag_pub.get_subscription_count())
        node._publish_diagnostics()
        wait(lambda: got, 5.0)
        assert writes == [1]
        status = got[0].status[0]
        assert status.name == "/motion_controller: control loop"
        assert {kv.key: kv.value for kv in status.values}["law"] == node.core.law.name


def test_in_one_process_monitoring_and_clock_wait_until_the_sim_has_taken_the_command():
    """The sim (realtime) and the controller on one executor, spun as run() spins them: the
    monitor topics and /clock go out only once the sim holds the answer to its state (or
    after STARVED s without a period that had room), and still at a tenth of the step rate."""
    from motion_control.ros.controller_node import ControllerNode
    from motion_control.ros.run import attach_deferred, run_deferred
    from sim_bridge.node import SimNode

    ctx = _context("--params-file", str(IIWA), "-p", "mode:=realtime")
    sim = SimNode(context=ctx)
    node = ControllerNode(context=ctx)
    runs = {"monitor": [], "clock": []}
    monitor, clock = node._publish_monitor, sim._publish_clock

    def watched(name, job):
        def run():
            runs[name].append(not sim.core.awaiting_answer)  # the sim holds the answer
            job()
        return run

    node._publish_monitor = watched("monitor", monitor)
    sim._publish_clock = watched("clock", clock)
    ex = make_executor("events", ctx)
    ex.add_node(sim)
    ex.add_node(node)
    works = attach_deferred([sim, node])
    try:
        sim.next_deadline()
        t0, steps0, states0 = time.perf_counter(), sim.world.steps, node.core.stats["states"]
        while time.perf_counter() - t0 < 1.5:
            spin_once_paced(ex, sim)
            run_deferred(works, sim)
        states = node.core.stats["states"] - states0
        assert states >= 0.5 * (sim.world.steps - steps0) > 500  # the loop ran, answered
        starved = sum(w.starved for w in works)
        for name, seen in runs.items():
            # 100 Hz kept, less what the loop had no slack for: a sample still waiting when the
            # next is due is dropped by design (seen: 24 % of them while a suite loaded both
            # cores), never a backlog; half is the floor no run came near
            assert len(seen) >= 0.5 * states / 10, (name, len(seen), states)
            assert sum(seen) + starved >= len(seen), (name, seen.count(False), starved)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        sim.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("kind", ["events", "single"])
def test_the_spin_loop_ends_quietly_when_the_context_is_shut_down_elsewhere(kind, capfd,
                                                                              monkeypatch):
    """run() checks no rclpy.ok() per turn (a cost in every period): a context shut down by
    someone else ends the loop through the executor's own exception (EventsExecutor:
    ExternalShutdownException; SingleThreadedExecutor: RCLError), exit code 0, no error logged."""
    import signal

    from motion_control.ros.run import run

    # run() may point Fast DDS at the package's profile (os.environ): undone after the test, so
    # that this process's later children do not inherit it
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "")
    calls: list[str] = []

    def factory():
        node = rclpy.create_node("shutdown_elsewhere")

        def shut():
            if not calls:
                calls.append("shutdown")
                rclpy.shutdown()

        node.create_timer(0.05, shut)
        return node

    fallback = threading.Timer(20.0, lambda: (calls.append("fallback"),
                                              os.kill(os.getpid(), signal.SIGINT)))
    fallback.start()
    try:
        code = run([factory], ["x"], executor=kind)
    finally:
        fallback.cancel()
    assert calls == ["shutdown"] and code == 0
    err = capfd.readouterr().err
    assert "callback failed" not in err and "fatal" not in err, err


def test_a_digest_survives_the_wire_and_names_one_message_only():
    """~/trajectory_status names the input it answers by digest(): the sender's message and
    the copy a subscriber gets (serialized and back, as DDS carries it) give the same digest,
    for each input type; any changed value, name or time gives another."""
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import PoseStamped, Transform
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import (
        JointTrajectory,
        JointTrajectoryPoint,
        MultiDOFJointTrajectory,
        MultiDOFJointTrajectoryPoint,
    )

    from motion_control.ros.messages import digest

    joint = JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(
        positions=np.linspace(0, 1, 7) * k, velocities=[0.0] * 7,
        time_from_start=Duration(sec=k, nanosec=5)) for k in range(1, 300)])
    joint.header.frame_id = "base"
    task = MultiDOFJointTrajectory(joint_names=["ee"], points=[MultiDOFJointTrajectoryPoint(
        transforms=[Transform()], time_from_start=Duration(sec=1))])
    task.points[0].transforms[0].rotation.w = 1.0
    pose = PoseStamped()
    pose.pose.position.x, pose.pose.orientation.w = 0.4, 1.0
    for msg in (joint, task, pose):
        copy = deserialize_message(serialize_message(msg), type(msg))
        assert digest(copy) == digest(msg)
    base = digest(joint)
    changes = [lambda m: m.points[150].positions.__setitem__(3, 0.5 + 1e-15),
               lambda m: setattr(m.points[298].time_from_start, "nanosec", 6),
               lambda m: m.joint_names.__setitem__(0, "other"),
               lambda m: setattr(m.header, "frame_id", "basf"),
               lambda m: m.points.pop()]
    for change in changes:
        other = deserialize_message(serialize_message(joint), JointTrajectory)
        change(other)
        assert digest(other) != base
