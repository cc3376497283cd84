"""Real processes and a real probe node over DDS, with bounded waits and guaranteed cleanup."""

from __future__ import annotations

import contextlib
import math
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.ros.messages import stamp_to_sec

BIN = Path(sys.executable).parent
CONFIG = Path(__file__).resolve().parent.parent / "config"


#: this session's domain ids, each used once before any repeats. Drawn at random per test they
#: collided (16 draws from 100 ids: ~70 % for some pair), and a process a test had killed with
#: SIGKILL stays a matched reader in its domain until its DDS lease expires: a later test's
#: reliable writer there waited on it (seen: `replay --fast` stalled 5 s, 1 run in 4).
_DOMAINS = [d for d in random.Random(time.time_ns() ^ os.getpid()).sample(range(100, 200), 100)
            if str(d) != os.environ.get("ROS_DOMAIN_ID")]  # the run's own stays the run's


def fresh_domain() -> int:
    """A DDS domain id for one test (100–199), never one an earlier test of this session had
    (until all 100 are used), so runs and tests never hear each other."""
    d = _DOMAINS.pop(0)
    _DOMAINS.append(d)
    return d


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    return env


def threads(pid: int) -> dict[int, str]:
    """The threads of a process, thread id -> name (/proc/<pid>/task/<tid>/comm); one that
    ends while they are listed is left out."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
        except OSError:
            continue
    return out


ALL: list[Proc] = []  # every process started, so a failed teardown still leaves none behind


def kill_all() -> None:
    """SIGKILL every process group this test session started and that is still alive."""
    for proc in ALL:
        if proc.alive():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.popen.pid, signal.SIGKILL)
            proc.popen.wait(5)
    ALL.clear()


class Proc:
    """A console script started with --ros-args; stop() ends it (SIGINT, then SIGKILL)."""

    def __init__(self, name: str, args: list[str], domain: int, log_dir: Path,
                 env: dict[str, str] | None = None) -> None:
        self.name = name
        self.log = log_dir / f"{name}-{time.monotonic_ns()}.log"
        self._fh = open(self.log, "w")  # noqa: SIM115 - closed in stop()
        self.killed = False  # stopped by the test with SIGKILL (a -9 exit is then expected)
        self.popen = subprocess.Popen([str(BIN / name), *args],
                                      env={**ros_env(domain), **(env or {})},
                                      stdout=self._fh, stderr=subprocess.STDOUT,
                                      start_new_session=True)
        ALL.append(self)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` (SIGINT: a clean stop; SIGKILL: the test kills it, which
        assert_clean_exit then accepts), SIGKILL after ``timeout`` s; the exit code."""
        if sig == signal.SIGKILL and self.alive():
            self.killed = True
        if self.alive():
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        if not self._fh.closed:
            self._fh.close()
        return self.popen.returncode


class Probe:
    """An rclpy node in its own context and domain, spun only inside bounded waits."""

    def __init__(self, domain: int, name: str = "probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until predicate() holds; AssertionError naming ``what`` after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.05)
        if predicate():
            return
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def call(self, client, request, timeout: float = 10.0):
        """A service call with bounded waits for the server and the answer."""
        self.wait_for(client.service_is_ready, timeout, f"service {client.srv_name}")
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"answer of {client.srv_name}")
        return future.result()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

IIWA = CONFIG.parent / "test" / "data" / "iiwa_explicit_gains.yaml"  # the gains tests expect
JOINTS = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)


def stamp(msg) -> float:
    return stamp_to_sec(msg.header.stamp)


class System:
    """sim + controller processes and a probe that records what they publish."""

    def __init__(self, tmp_path, sim_args=(), ctl_args=(), start=True, params=None, env=None):
        self.params = IIWA if params is None else params  # a params file for both nodes
        self.env = env  # extra environment of the processes
        self.domain = fresh_domain()
        self.tmp = tmp_path
        self.probe = Probe(self.domain)
        self.procs: list[Proc] = []
        n = self.probe.node
        self.states: list[JointState] = []
        self.commands: list[list[float]] = []
        self.command_labels: list[str] = []  # layout.dim[0].label of each command
        self.non_finite_commands = 0  # published by the nodes (the probe's own are labelled)
        self.references: list[JointState] = []
        self.diagnostics: list[dict[str, str]] = []
        self.sim_diagnostics: list[dict[str, str]] = []  # the sim's status values
        self.diagnostic_stamps: list[float] = []  # the controller's clock (sim time) at each
        self.state_sent_ns: list[int] = []  # the sim's publish (source) time of each state
        n.create_subscription(JointState, "/joint_states", self._on_state, 100)
        n.create_subscription(Float64MultiArray, "/effort_controller/commands", self._on_cmd, 100)
        n.create_subscription(JointState, "/motion_controller/reference",
                              lambda m: self._keep(self.references, m), 100)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.traj_pub = n.create_publisher(JointTrajectory, "/motion_controller/joint_trajectory",
                                           10)
        self.param_client = n.create_client(SetParameters, "/motion_controller/set_parameters")
        if start:
            self.start_sim(*sim_args)
            self.start_controller(*ctl_args)

    def _keep(self, store, msg, limit=20000):
        store.append(msg)
        if len(store) > limit:
            del store[: limit // 2]

    def _on_state(self, msg, info):
        self._keep(self.states, msg)
        self._keep(self.state_sent_ns, info["source_timestamp"])

    def _on_cmd(self, msg):
        label = msg.layout.dim[0].label if msg.layout.dim else ""
        if label == PROBE_LABEL:
            return  # the probe's own (bad) input, not a node's command
        data = list(msg.data)
        if not all(math.isfinite(x) for x in data):
            self.non_finite_commands += 1
        self._keep(self.commands, data)
        self._keep(self.command_labels, label)

    def _on_diag(self, msg):
        for st in msg.status:
            if "motion_controller:" in st.name:
                self.diagnostics.append({kv.key: kv.value for kv in st.values})
                self.diagnostic_stamps.append(stamp_to_sec(msg.header.stamp))
            elif "sim_bridge" in st.name:
                self.sim_diagnostics.append({kv.key: kv.value for kv in st.values})

    def start_sim(self, *args):
        p = Proc("sim", ["--ros-args", "--params-file", str(self.params), *args], self.domain,
                 self.tmp, self.env)
        self.procs.append(p)
        return p

    def start_controller(self, *args):
        # the tests compare each command with its own reference and error: all of them (the
        # default, monitor_every 10, publishes every 10th; test_monitor_default checks that)
        p = Proc("controller", ["--ros-args", "--params-file", str(self.params),
                                "-p", "monitor_every:=1", *args], self.domain, self.tmp,
                 self.env)
        self.procs.append(p)
        return p

    def sim_time(self) -> float:
        return stamp(self.states[-1]) if self.states else -1.0

    def wait_sim_time(self, t: float, timeout: float = 60.0):
        self.probe.wait_for(lambda: self.sim_time() >= t, timeout, f"sim time {t} s")

    def q(self) -> np.ndarray:
        s = self.states[-1]
        return np.array([s.position[list(s.name).index(j)] for j in JOINTS])

    def send(self, positions, times, velocities=None, joints=JOINTS) -> float:
        """Publish a trajectory until the controller takes it; the sim time at which it
        started (deadlines count from there, not from the first try): its end as the controller
        answers it ("until t = ..."), less its duration."""
        msg = JointTrajectory(joint_names=list(joints))
        for i, (p, t) in enumerate(zip(positions, times, strict=True)):
            pt = JointTrajectoryPoint(positions=[float(x) for x in p],
                                      time_from_start=Duration(sec=int(t),
                                                               nanosec=int((t % 1) * 1e9)))
            if velocities is not None:
                pt.velocities = [float(x) for x in velocities[i]]
            msg.points.append(pt)
        # the package's confirmed send: published once both ends have matched, answered on
        # ~/trajectory_status. Resending on a guess (the reference not seen moving within
        # 0.5 s) restarted a trajectory the controller had taken, from wherever the arm was
        # (seen once in a full suite: the arm 0.31 s behind the test's clock)
        from motion_control.cli.send_trajectory import send

        self.probe.wait_for(lambda: bool(self.references), 20, "the controller's reference")
        answer = send(self.probe.node, lambda t: self.probe.executor.spin_once(timeout_sec=t),
                      msg, "joint_trajectory", wait=20)
        assert answer.level == answer.OK, f"the trajectory was refused: {answer.message}"
        # Dated by the first reference seen to move, a trajectory sent right after a safe hold
        # ended was dated up to 1.2 s early (the hold's end moved the reference first), and a
        # test judged the arm at rest 0.3 s after the trajectory's end instead of 1.5 s
        end = float(answer.message.rsplit("until t = ", 1)[1].split()[0])
        start = end - float(times[-1])
        self.probe.wait_for(lambda: stamp(self.references[-1]) >= start, 5.0,
                            "a reference of the trajectory")
        return start

    def set_params(self, **values):
        req = SetParameters.Request()
        for k, v in values.items():
            req.parameters.append(ParameterMsg(name=k, value=parameter_value(v)))
        return self.probe.call(self.param_client, req).results

    def latest_diag(self) -> dict[str, str]:
        return self.diagnostics[-1] if self.diagnostics else {}

    def close(self) -> None:
        """Stop every process (SIGINT) and the probe; AssertionError unless each exited
        cleanly: code 0 and no traceback, or -9 for a process the test itself killed."""
        outs = []
        try:
            for p in reversed(self.procs):
                try:
                    outs.append((p, p.stop(), p.output()))
                except Exception as exc:  # noqa: BLE001 - stop the others all the same
                    outs.append((p, None, f"stop failed: {exc!r}"))
        finally:
            self.probe.close()
        for p, code, out in outs:
            assert_clean_exit(p, code, out)

    def __enter__(self) -> System:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def parameter_value(v) -> ParameterValue:
    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    if isinstance(v, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                          double_array_value=[float(x) for x in v])

#: the label of every command the probe itself publishes (bad input on purpose): the nodes'
#: own commands are told apart by it, never by their values
PROBE_LABEL = "probe"


def probe_command(data) -> Float64MultiArray:
    """A command from the probe, labelled so System does not count it as a node's."""
    return Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(
        label=PROBE_LABEL)]), data=[float(x) for x in data])


#: what a clean stop never prints: a Python traceback, or the EventsExecutor's report of a
#: callback that failed because rclpy was shut down under it (FATAL, then a WARN with a stack)
UNCLEAN = ("Traceback", "[FATAL]", "Error occurred at:", "context is invalid")


def assert_clean_exit(proc: Proc, code, out: str) -> None:
    """None of UNCLEAN in the output, and exit 0 — or -9 only for a process the test killed
    itself (a node hanging on SIGINT is killed by stop() and fails here)."""
    for mark in UNCLEAN:
        assert mark not in out, f"{proc.name} printed {mark!r}:\n{out}"
    assert code == 0 or (code == -signal.SIGKILL and proc.killed), \
        f"{proc.name} exited {code}:\n{out}"


class Session:
    """A probe and the processes a test starts after subscribing; on exit every process is
    stopped with SIGINT and must exit cleanly (assert_clean_exit)."""

    def __init__(self, tmp_path: Path, domain: int | None = None) -> None:
        self.domain = fresh_domain() if domain is None else domain
        self.tmp = tmp_path
        self.probe = Probe(self.domain)
        self.procs: list[Proc] = []

    def start(self, name: str, *args: str) -> Proc:
        self.procs.append(Proc(name, list(args), self.domain, self.tmp))
        return self.procs[-1]

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        outs = []
        try:
            for p in self.procs:
                outs.append((p, p.stop(), p.output()))
        finally:
            self.probe.close()
        if exc[0] is None:
            for p, code, out in outs:
                assert_clean_exit(p, code, out)


def expected_torque(model, law_name, values, state: JointState, ref: JointState):
    """The joint law's τ at a measured state and a held reference (q̈_d = 0), built from the
    law's class with the params file's gains."""
    g = make_gains(7, kp=values["kp"], kv=values["kv"], ki=values["ki"],
                   natural_frequency=values["natural_frequency"]
                   if "inverse_dynamics" in law_name else None, integral_limit=0.5)
    law = make_law(law_name, model, g)
    names = list(state.name)
    q = np.array([state.position[names.index(j)] for j in JOINTS])
    v = np.array([state.velocity[names.index(j)] for j in JOINTS])
    return law.torque(q, v, np.array(ref.position), np.array(ref.velocity), np.zeros(7), 0.0)

