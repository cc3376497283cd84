"""Running rclpy nodes as good citizens: --ros-args honoured, clean exit on SIGINT/SIGTERM."""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from motion_control.ros.middleware import use_package_profile

SPIN_TIMEOUT = 0.1  # s. EventsExecutor here needs a timeout to hear other processes.
#: a due step whose state awaits its answer first serves up to this many ready callbacks, until
#: the answer is in: in one process the state's callback and then the answer's are two turns
READY_TURNS = 3
#: s: a deferred job starts only when the slack before the next step covers its usual duration
#: (the shortest of its last COST_RUNS runs; INITIAL_COST before the first) plus this margin
IDLE_MARGIN = 0.1e-3
INITIAL_COST = 0.3e-3
COST_RUNS = 8
#: s: deferred work pending this long is done whatever the slack (no period has room for it)
STARVED = 0.2


def make_executor(kind: str = "events", context=None):
    """``events`` (rclpy.experimental.EventsExecutor: ~11 µs per callback) or ``single``, on
    ``context`` (None: rclpy's default context)."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        return rclpy.executors.SingleThreadedExecutor(context=context)
    raise ValueError(f"executor must be 'events' or 'single', got {kind!r}")


def executor_choice(args: Sequence[str] | None) -> str:
    """The executor named by ``-p executor:=events|single`` on the command line (default
    events). It is read before rclpy.init because the executor must exist before the node."""
    argv = list(sys.argv if args is None else args)
    for a, b in zip(argv, argv[1:], strict=False):
        if a in ("-p", "--param") and b.startswith("executor:="):
            return b.split(":=", 1)[1]
    return "events"


def print_help(args: Sequence[str] | None, prog: str, summary: str, params) -> bool:
    """``-h``/``--help`` before ``--ros-args``: print the usage and every parameter of the
    schema ``params`` (type, default, range, description), return True; else False."""
    argv = list(sys.argv if args is None else args)[1:]
    argv = argv[:argv.index("--ros-args")] if "--ros-args" in argv else argv
    if not {"-h", "--help"} & set(argv):
        return False
    lines = [f"usage: {prog} [--ros-args [--params-file FILE] [-p NAME:=VALUE] [-r FROM:=TO]]",
             "", summary, "", "parameters (ros2 param describe shows the same):"]
    for p in params:
        rng = p.range_text().replace("\\|", "|").replace("`", "")
        extra = ", ".join(x for x in (p.unit, rng, p.constraint,
                                      "read-only" if p.read_only else "") if x)
        lines.append(f"  {p.name} ({p.kind}, default {p.default!r}"
                     f"{', ' + extra if extra else ''})")
        lines.append(f"      {p.description}")
    try:
        print("\n".join(lines))
    except BrokenPipeError:  # `controller --help | head`
        sys.stderr.close()
    return True


def wait_for_subscribers(node: Node, publishers, timeout: float,
                         stopped: Callable[[], bool] = lambda: False) -> bool:
    """Spin ``node`` until every publisher has a subscriber, at most ``timeout`` s (or until
    ``stopped()``, a Ctrl-C)."""
    end = time.monotonic() + timeout
    while not all(p.get_subscription_count() for p in publishers):
        if time.monotonic() > end or stopped():
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


class DeferredWork:
    """Monitoring kept off the step path, as realtime_tools' RealtimePublisher keeps it off
    ros2_control's update: a node marks a job ``due``, and the spin loop of ``run`` does it in
    the slack of a period (``run_one``): once the state's command is in, when the time left
    before the next step covers the job's usual duration plus IDLE_MARGIN (so a slower machine
    waits for room, not for a fixed budget), one job per turn, oldest first. A job marked due again
    while it waits is done once, on the latest data: a sample is dropped, never queued
    (``dropped`` counts them). A job waiting STARVED s is done whatever the slack (``starved``
    counts them).

    A node spun by another executor (a container, a test) is not ``attached``: each job is done
    at once, where it is marked due, as without deferral.
    """

    def __init__(self, slack: Callable[[], float], clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.slack = slack  # s before the node's next step is due (inf: no deadline)
        self.clock = clock
        self.attached = False
        self.dropped = 0
        self.starved = 0  # jobs done without the slack, after STARVED s
        self._jobs: dict[Callable[[], None], float] = {}  # job -> when it was first marked
        # job -> the durations of its last COST_RUNS runs (s)
        self._runs: dict[Callable[[], None], deque[float]] = {}

    def __repr__(self) -> str:
        return (f"DeferredWork(attached={self.attached}, pending={len(self._jobs)}, "
                f"dropped={self.dropped}, starved={self.starved})")

    def due(self, job: Callable[[], None]) -> None:
        """Mark ``job`` to be done (at once when not attached)."""
        if not self.attached:
            job()
        elif job in self._jobs:
            self.dropped += 1
        else:
            self._jobs[job] = self.clock()

    def cost(self, job: Callable[[], None]) -> float:
        """What ``job`` takes when nothing preempts it (s): the shortest of its last COST_RUNS
        runs (INITIAL_COST before the first). A preempted run only takes longer, and a job
        whose estimate no period's slack covers runs only when STARVED, at any moment, where
        it is slow again: with the median, a burst of preempted runs kept the monitor job
        there (9 samples in 1.5 s instead of ~150, seen once in a full suite)."""
        runs = self._runs.get(job)
        return min(runs) if runs else INITIAL_COST

    def run_one(self, slack: float) -> bool:
        """Do the oldest pending job if ``slack`` s before the next step cover its cost plus
        IDLE_MARGIN, or it has waited STARVED s; True when one was done."""
        if not self._jobs:
            return False
        job, since = next(iter(self._jobs.items()))
        now = self.clock()
        if slack < self.cost(job) + IDLE_MARGIN:
            if now - since < STARVED:
                return False
            self.starved += 1
        del self._jobs[job]
        job()
        self._runs.setdefault(job, deque(maxlen=COST_RUNS)).append(self.clock() - now)
        return True


def attach_deferred(nodes: Sequence[Node]) -> list[DeferredWork]:
    """The nodes' DeferredWork, attached: from now on the spin loop does their jobs."""
    works = [n.deferred for n in nodes if isinstance(getattr(n, "deferred", None), DeferredWork)]
    for w in works:
        w.attached = True
    return works


def run_deferred(works: Sequence[DeferredWork], paced: Node | None) -> None:
    """One turn of deferred work after a turn of the spin loop: at most one job per node, each
    while the period has room (the paced node's slack when one steps at deadlines in this
    process, else each node's own). A node with nothing pending costs one test: the loop
    turns ~3 times a period, and the slack alone is a few µs of Python a turn."""
    for w in works:
        if w._jobs:
            w.run_one(paced.slack() if paced is not None else w.slack())


def spin_once_paced(executor, paced: Node | None = None) -> None:
    """One turn of the spin loop: serve one callback (at most SPIN_TIMEOUT s of waiting); with
    ``paced``, a node stepping at deadlines (the realtime sim: ``next_deadline()``, a
    time.perf_counter() value, ``period`` (s), ``awaiting_answer()`` and ``on_deadline()``),
    wait at most up to its deadline and step it once due. Callbacks and steps share this one
    thread and one clock: no thread contends for the GIL, no timer fires early.

    Due, the step goes first unless a callback may be needed before it:
    - the state offered awaits its answer from a controller that is answering: callbacks that
      are ready are served (without waiting), up to READY_TURNS, until it is in. In one process
      that is the controller's state callback, then the sim's command callback. Serving one
      only, a step due at once (a loop catching up after a late wake-up) found the answer
      published but not yet taken, and missed: most of the one-process misses were that;
    - the step is over a period late: one ready callback is served (a loop that stays behind
      must still take its commands: stepping alone starved them, and a sim on a loaded machine
      took no command for 0.1 s and zeroed the torque with its controller alive).
    On time with no answer awaited, nothing the step needs can be queued, and the empty turn
    cost ~20 µs of the ~130 µs of CPU a period in one process. Interleaved, 20 s each in one
    process: 107-116 against 130-145 µs of CPU per step; missed periods 0.04-0.06 against
    0.01-0.19 %, the rest late wake-ups (answers missing at a step: 0 in 2 × 20 s). Stepping
    at once whenever on time, answer or not, missed more (0.92-3.84 % against 0.23-1.01 %, 4
    interleaved runs of 8 s)."""
    if paced is None:
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        return
    delay = paced.next_deadline() - time.perf_counter()
    if delay > 0:
        executor.spin_once(timeout_sec=min(delay, SPIN_TIMEOUT))
        return
    if paced.awaiting_answer():
        for _ in range(READY_TURNS):
            executor.spin_once(timeout_sec=0.0)
            if not paced.awaiting_answer():
                break
    elif -delay > paced.period:
        executor.spin_once(timeout_sec=0.0)
    paced.on_deadline()


#: prctl(2) option: the calling thread's timer slack (ns)
PR_SET_TIMERSLACK = 29


def set_timer_slack(ns: int = 1) -> bool:
    """This thread's timer slack to ``ns`` (Linux: prctl PR_SET_TIMERSLACK, no privilege
    needed): how late the kernel may end the thread's timed waits to group wake-ups, 50 µs by
    default. With it a loop waiting for 1 kHz deadlines woke ~60 µs late (measured: an
    EventsExecutor's spin_once(1e-4) took 177 µs, time.sleep(1e-4) 163 µs; 129 and 107 µs at
    1 ns). A SCHED_FIFO thread has none anyway. False where the system refuses it."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, int(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def apply_scheduling(priority: int, cpu: int, log) -> list[str]:
    """SCHED_FIFO at ``priority`` (0: leave the scheduler alone) and affinity to ``cpu`` (-1:
    any) for every thread of this process (rclpy's and the middleware's too), as realtime_tools'
    configure_sched_fifo and set_thread_affinity do for one thread. What the system refuses is
    a warning through ``log`` naming what to change, never an error. Returns what was applied."""
    applied = []
    tids = [int(t) for t in os.listdir("/proc/self/task")] if os.path.isdir("/proc/self/task") \
        else [0]
    if cpu >= 0:
        try:
            for tid in tids:
                os.sched_setaffinity(tid, {cpu})
            applied.append(f"pinned to CPU {cpu}")
        except OSError as exc:
            log.warning(f"cpu_affinity {cpu} refused ({exc.strerror}; this machine has CPUs "
                        f"{sorted(os.sched_getaffinity(0))}): running on any CPU")
    if priority > 0:
        try:
            for tid in tids:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            applied.append(f"SCHED_FIFO priority {priority}")
        except OSError as exc:
            log.warning(f"realtime_priority {priority} refused ({exc.strerror}): running at "
                        f"normal priority; allow it with an rtprio limit (ulimit -r, "
                        f"/etc/security/limits.conf) or CAP_SYS_NICE")
    if applied:
        log.info(f"scheduling: {', '.join(applied)} for {len(tids)} threads")
    return applied


class StopSignals:
    """SIGINT and SIGTERM set ``requested`` instead of shutting rclpy down under a callback.

    rclpy's own handlers invalidate the context at once, while a callback may be publishing:
    Fast DDS then fails that publish and the EventsExecutor logs it as FATAL with a stack
    trace (seen on 3 of 4 stops). Here the spin loop sees the request, leaves, and close()
    stops the executor before rclpy shuts down.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous = {}

    def __enter__(self) -> StopSignals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.requested = True

    def __exit__(self, *exc) -> None:
        if self.requested:  # on the way out: a second Ctrl-C must not interrupt the shutdown
            # ignored, not our handler: Python's finalisation resets its own handlers to the
            # default, and a SIGTERM then killed the exiting process (-15)
            for sig in self._previous:
                signal.signal(sig, signal.SIG_IGN)
            return
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def freeze_startup_objects() -> None:
    """Collect once, then move every object alive (modules, the model, numba's registries) out
    of the garbage collector's sight (gc.freeze): a full collection in the loop then visits only
    what the run allocates. Measured in a controller process: a full collection took 25–30 ms
    with the task-law kernels loaded (11 ms without), ~0.001 ms after the freeze. Under load
    such pauses are the likeliest cause of commands missing a realtime sim's 0.1 s timeout."""
    gc.collect()
    gc.freeze()


def run(factories: Sequence[Callable[[], Node]], args: Sequence[str] | None = None,
        executor: str = "events") -> int:
    """Init rclpy with ``args`` (sys.argv: --ros-args), build nodes, spin until SIGINT or
    SIGTERM (then stop the executor, the nodes and rclpy, in that order: exit code 0).

    A node with ``next_deadline()`` returning a time.perf_counter() value (the realtime sim)
    has ``on_deadline()`` called when it is due, on the spinning thread (its timer slack set
    to 1 ns: set_timer_slack), callbacks being served until then. A node's ``deferred``
    (DeferredWork) is done between turns, in the slack of a period. Fast DDS gets the
    package's profile unless the user has one (middleware.use_package_profile)."""
    profile = use_package_profile()
    rclpy.init(args=list(sys.argv if args is None else args),
               signal_handler_options=SignalHandlerOptions.NO)
    nodes: list[Node] = []
    code = 0
    ex = None
    with StopSignals() as stop:
        try:
            ex = make_executor(executor)
            for f in factories:
                nodes.append(f())
                ex.add_node(nodes[-1])
                if stop.requested:
                    break
            if nodes:
                nodes[0].get_logger().debug(
                    f"Fast DDS profile: {profile}" if profile is not None else
                    "Fast DDS profile: the user's own or the middleware's default")
            errors: list[float] = []
            freeze_startup_objects()
            paced = next((n for n in nodes if getattr(n, "next_deadline", lambda: None)()
                          is not None), None)
            works = attach_deferred(nodes)
            if paced is not None:  # this thread waits for the deadlines: wake on time
                set_timer_slack(1)
            # no rclpy.ok() per turn (1.2-1.7 µs, ~3 turns a period): on a context shut down
            # the EventsExecutor's spin_once raises ExternalShutdownException, the
            # SingleThreadedExecutor's an RCLError; either ends the loop below
            while not stop.requested:
                try:
                    spin_once_paced(ex, paced)
                    if works:
                        run_deferred(works, paced)
                except (KeyboardInterrupt, ExternalShutdownException):
                    break
                except Exception as exc:  # noqa: BLE001 - a callback failed: keep the node up
                    if stop.requested or not rclpy.ok():
                        break
                    now = time.monotonic()
                    errors = [t for t in errors if now - t < 1.0] + [now]
                    nodes[-1].get_logger().error(
                        f"callback failed: {type(exc).__name__}: {exc}")
                    if len(errors) > 100:
                        raise RuntimeError(f"callbacks keep failing: {exc}") from exc
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as exc:  # noqa: BLE001 - one clear line, no traceback
            name = nodes[-1].get_name() if nodes else "node"
            print(f"[{name}] fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
            code = 1
        finally:
            close(ex, nodes)
    return code


def close(executor, nodes: Sequence[Node]) -> None:
    """Shut the executor down, then destroy the nodes, then rclpy.

    Order matters: an EventsExecutor left to the garbage collector at interpreter exit can
    deadlock Fast DDS's participant teardown (seen: a sim hung after SIGTERM).
    """
    if executor is not None:
        for n in nodes:
            executor.remove_node(n)
        executor.shutdown(timeout_sec=1.0)
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown()
