"""sim and controller as real processes over DDS, checked by a probe node in this process."""

from __future__ import annotations

import math
import signal
from pathlib import Path

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from motion_control.core import settings
from motion_control.core.gains import make_gains
from motion_control.core.laws import JOINT_LAWS, make_law
from motion_control.core.model import RobotModel

from ros_helpers import CONFIG, Probe, Proc, fresh_domain

pytestmark = pytest.mark.timeout(180)

IIWA = CONFIG.parent / "test" / "data" / "iiwa_explicit_gains.yaml"  # the gains tests expect
JOINTS = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
Q0 = np.array([0.0, 0.5, 0.0, -1.0, 0.0, 0.8, 0.0])


def stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class System:
    """sim + controller processes and a probe that records what they publish."""

    def __init__(self, tmp_path, sim_args=(), ctl_args=(), start=True, params=None):
        self.params = IIWA if params is None else params  # a params file for both nodes
        self.domain = fresh_domain()
        self.tmp = tmp_path
        self.probe = Probe(self.domain)
        self.procs: list[Proc] = []
        n = self.probe.node
        self.states: list[JointState] = []
        self.commands: list[list[float]] = []
        self.non_finite_commands = 0  # published by the nodes (not the probe's own bad input)
        self.own_bad: set[str] = set()
        self.references: list[JointState] = []
        self.diagnostics: list[dict[str, str]] = []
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
        data = list(msg.data)
        if not all(math.isfinite(x) for x in data) and repr(data) not in self.own_bad:
            self.non_finite_commands += 1
        self._keep(self.commands, data)

    def _on_diag(self, msg):
        for st in msg.status:
            if "motion_controller:" in st.name:
                self.diagnostics.append({kv.key: kv.value for kv in st.values})

    def start_sim(self, *args):
        p = Proc("sim", ["--ros-args", "--params-file", str(self.params), *args], self.domain,
                 self.tmp)
        self.procs.append(p)
        return p

    def start_controller(self, *args):
        p = Proc("controller", ["--ros-args", "--params-file", str(self.params), *args],
                 self.domain, self.tmp)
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
        """Publish a trajectory until the controller takes it; the sim time at which its
        reference started to move (deadlines count from there, not from the first try)."""
        msg = JointTrajectory(joint_names=list(joints))
        for i, (p, t) in enumerate(zip(positions, times, strict=True)):
            pt = JointTrajectoryPoint(positions=[float(x) for x in p],
                                      time_from_start=Duration(sec=int(t),
                                                               nanosec=int((t % 1) * 1e9)))
            if velocities is not None:
                pt.velocities = [float(x) for x in velocities[i]]
            msg.points.append(pt)
        self.probe.wait_for(lambda: self.traj_pub.get_subscription_count() > 0, 20,
                            "the controller's trajectory subscription")
        # A writer can see the reader before the reader has matched the writer, and DDS then
        # drops the message: publish until the reference starts moving (3 tries, bounded).
        self.probe.wait_for(lambda: bool(self.references), 20, "the controller's reference")
        for _ in range(6):
            before = list(self.references[-1].position) if self.references else None
            sent_at = self.sim_time()
            self.traj_pub.publish(msg)
            end = sent_at + 0.05
            try:
                self.probe.wait_for(lambda b=before, e=end: self.references and self.sim_time() > e
                                    and list(self.references[-1].position) != b, 0.5,
                                    "the reference to move")
            except AssertionError:
                continue
            moved = next((stamp(r) for r in self.references
                          if stamp(r) >= sent_at and list(r.position) != before), sent_at)
            return moved
        raise AssertionError("the controller never took the trajectory")

    def set_params(self, **values):
        req = SetParameters.Request()
        for k, v in values.items():
            req.parameters.append(ParameterMsg(name=k, value=parameter_value(v)))
        return self.probe.call(self.param_client, req).results

    def latest_diag(self) -> dict[str, str]:
        return self.diagnostics[-1] if self.diagnostics else {}

    def close(self):
        codes = {}
        try:
            for p in reversed(self.procs):
                try:
                    codes[p.log.name] = (p.stop(), p.output())
                except Exception as exc:  # noqa: BLE001 - stop the others all the same
                    codes[p.log.name] = (None, f"stop failed: {exc!r}")
        finally:
            self.probe.close()
        return codes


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


@pytest.fixture
def system(tmp_path, request):
    marker = request.node.get_closest_marker("system_args")
    kwargs = marker.kwargs if marker else {}
    s = System(tmp_path, **kwargs)
    yield s
    for name, (code, out) in s.close().items():
        assert "Traceback" not in out, f"{name}:\n{out}"
        assert code in (0, -signal.SIGKILL), f"{name} exited {code}:\n{out}"  # -9: killed here


# --------------------------------------------------------------------------- tracking
def test_arm_reaches_and_tracks_a_trajectory(system):
    system.wait_sim_time(0.2)
    np.testing.assert_allclose(system.q(), Q0, atol=1e-3)  # holds the start before a trajectory
    goal = Q0 + np.array([0.3, -0.2, 0.3, 0.3, -0.3, 0.3, 0.5])
    t0 = system.send([(Q0 + goal) / 2, goal], [1.0, 2.0])
    system.wait_sim_time(t0 + 2.8)
    np.testing.assert_allclose(system.q(), goal, atol=1e-3)
    moving = [r for r in system.references if t0 < stamp(r) < t0 + 2.0]
    assert len(moving) > 500
    q_by_stamp = {stamp(s): s for s in system.states[-5000:]}
    errs = [np.abs(np.array(r.position) - np.array(q_by_stamp[stamp(r)].position[:7])).max()
            for r in moving if stamp(r) in q_by_stamp]
    assert len(errs) > 300 and max(errs) < 0.01  # computed torque tracks within 10 mrad
    assert system.non_finite_commands == 0


# --------------------------------------------------------------------------- parameters
def expected_torque(model, law_name, values, state: JointState, ref: JointState):
    g = make_gains(7, kp=values["kp"], kv=values["kv"], ki=values["ki"],
                   natural_frequency=values["natural_frequency"]
                   if "inverse_dynamics" in law_name else None, integral_limit=0.5)
    law = make_law(law_name, model, g)
    names = list(state.name)
    q = np.array([state.position[names.index(j)] for j in JOINTS])
    v = np.array([state.velocity[names.index(j)] for j in JOINTS])
    return law.torque(q, v, np.array(ref.position), np.array(ref.velocity), np.zeros(7), 0.0)


def test_every_law_switches_through_set_parameters_and_takes_effect(system):
    import yaml

    values = yaml.safe_load(IIWA.read_text())["/**"]["ros__parameters"]
    model = RobotModel.from_builtin("iiwa")
    system.wait_sim_time(0.2)
    for name in JOINT_LAWS:
        (res,) = system.set_params(controller=name)
        assert res.successful, res.reason
        t_switch = system.sim_time()
        system.wait_sim_time(t_switch + 0.1)
        system.probe.wait_for(lambda n=name: system.latest_diag().get("law") == n, 5,
                              f"diagnostics to report {name}")
        if name in ("pid", "pid_inverse_dynamics"):
            continue  # their integral is internal; the refusals below cover their gains
        states = {stamp(s): s for s in system.states[-300:]}
        checked = 0
        for ref in system.references[-50:]:
            st = states.get(stamp(ref))
            if st is None or stamp(ref) <= t_switch + 0.01:
                continue
            tau = expected_torque(model, name, values, st, ref)
            np.testing.assert_allclose(ref.effort, tau, atol=1e-9, err_msg=name)
            checked += 1
        assert checked > 10, name


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"controller": "pdd"}, "unknown controller 'pdd'"),
        ({"kp": [1.0, 2.0, 3.0]}, "kp has 3 values; give 1 or 7"),
        ({"kv": [20.0, 20.0, -1.0, 20.0, 20.0, 20.0, 20.0]}, "kv[2] must be ≥ 0"),
        # scalars out of the declared range: rclpy refuses them by the descriptor's range
        ({"kp": float("nan")}, "Parameter kp out of range Min: 0.0"),
        ({"kp": "stiff"}, "kp must be a number or a list"),
        ({"ki": 20000.0, "controller": "pid_inverse_dynamics"}, "Routh-Hurwitz"),
        ({"natural_frequency": -3.0}, "Parameter natural_frequency out of range Min: 0.0"),
        ({"effort_limit": [-1.0] * 7}, "effort_limit[0] must be ≥ 0"),
        ({"effort_limit": [0.0] + [10.0] * 6}, "effort_limit must be positive (0 alone"),
        ({"state_timeout": -1.0}, "Parameter state_timeout out of range Min: 0.0"),
        ({"monitor_every": 0}, "Parameter monitor_every out of range"),
    ],
)
def test_bad_parameters_are_refused_with_the_reason_and_tracking_goes_on(system, change,
                                                                         reason):
    system.wait_sim_time(0.2)
    system.probe.wait_for(lambda: "law" in system.latest_diag(), 5, "diagnostics")
    before = system.latest_diag()["law"]
    results = system.set_params(**change)  # SetParameters applies each parameter on its own
    refused = [r for r in results if not r.successful]
    assert refused and reason in refused[-1].reason, results
    t = system.sim_time()
    n_diag = len(system.diagnostics)
    system.probe.wait_for(lambda: len(system.diagnostics) > n_diag, 5, "new diagnostics")
    assert system.latest_diag()["law"] == before
    system.wait_sim_time(t + 0.2)  # the loop goes on
    np.testing.assert_allclose(system.q(), Q0, atol=1e-3)


# --------------------------------------------------------------------------- bad input
def bad_states():
    good = {"name": JOINTS, "position": Q0.tolist(), "velocity": [0.0] * 7}
    yield JointState()
    yield JointState(**{**good, "position": [math.nan] + Q0.tolist()[1:]})
    yield JointState(**{**good, "velocity": [0.0] * 6 + [math.inf]})
    yield JointState(**{**good, "position": Q0.tolist()[:5]})
    yield JointState(**{**good, "name": ["nobody"] * 7})
    yield JointState(name=JOINTS + JOINTS[:1], position=Q0.tolist() + [0.0],
                     velocity=[0.0] * 8)
    yield JointState(**{**good, "velocity": []})
    yield JointState(**{**good, "position": [1e308] * 7})


def bad_trajectories():
    def pt(pos, t, **kw):
        return JointTrajectoryPoint(positions=pos, time_from_start=Duration(sec=t), **kw)

    yield JointTrajectory()
    yield JointTrajectory(joint_names=JOINTS)
    yield JointTrajectory(joint_names=["nobody"], points=[pt([0.0], 1)])
    yield JointTrajectory(joint_names=JOINTS[:1] * 2, points=[pt([0.0, 0.0], 1)])
    yield JointTrajectory(joint_names=JOINTS, points=[pt([0.0] * 6, 1)])
    yield JointTrajectory(joint_names=JOINTS, points=[pt([0.0] * 7, 2), pt([0.1] * 7, 1)])
    yield JointTrajectory(joint_names=JOINTS, points=[pt([0.0] * 7, 1), pt([0.1] * 7, 1)])
    yield JointTrajectory(joint_names=JOINTS, points=[pt([math.nan] * 7, 1)])
    yield JointTrajectory(joint_names=JOINTS, points=[pt([0.0] * 7, 1, velocities=[0.0])])


def test_bad_messages_on_every_topic_leave_the_nodes_up_and_tracking(system):
    n = system.probe.node
    state_pub = n.create_publisher(JointState, "/joint_states", 10)
    cmd_pub = n.create_publisher(Float64MultiArray, "/effort_controller/commands", 10)
    system.wait_sim_time(0.2)
    # matched both ways before the first bad message (the probe listens too: 2 readers each)
    system.probe.wait_for(lambda: state_pub.get_subscription_count() >= 2
                          and cmd_pub.get_subscription_count() >= 2, 20, "the nodes' readers")
    system.probe.spin_for(0.3)
    for _ in range(3):
        for msg in bad_states():
            state_pub.publish(msg)
            system.probe.spin_for(0.01)
        for msg in bad_trajectories():
            system.traj_pub.publish(msg)
            system.probe.spin_for(0.01)
        for data in ([], [1.0] * 3, [math.nan] * 7, [0.0] * 6 + [math.inf], [1.0] * 70):
            system.own_bad.add(repr([float(x) for x in data]))
            cmd_pub.publish(Float64MultiArray(data=data))
            system.probe.spin_for(0.01)
    # a 10,000-point trajectory is valid: it is accepted and followed (back to Q0 at the end)
    huge = JointTrajectory(joint_names=JOINTS)
    for k in range(1, 10001):
        t = k * 0.0005
        huge.points.append(JointTrajectoryPoint(
            positions=(Q0 + 0.05 * np.sin(np.pi * t / 5.0)).tolist(),
            time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))))
    system.traj_pub.publish(huge)
    system.probe.spin_for(0.5)
    assert all(p.alive() for p in system.procs)
    goal = Q0 + np.array([0.2, 0.1, -0.2, 0.2, 0.1, -0.1, 0.2])
    t = system.send([goal], [1.0])
    system.wait_sim_time(t + 1.5)
    np.testing.assert_allclose(system.q(), goal, atol=2e-3)
    assert system.non_finite_commands == 0
    assert all(p.alive() for p in system.procs)
    ctl = system.procs[1].output()
    assert "non-finite reference" not in ctl  # a bad state never reached the reference
    assert "older than the last one" in ctl  # stamp-0 garbage did not restart the reference
    for why in ("lacks joints", "non-finite position", "positions, ", "names a joint twice",
                "unknown joint names", "duplicate joint names", "strictly increasing",
                "no joint names", "no points"):
        assert why in ctl, why
    sim = system.procs[0].output()
    assert "command rejected, not applied" in sim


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
    import time

    import yaml

    values = yaml.safe_load(IIWA.read_text())["/**"]["ros__parameters"]
    model = RobotModel.from_builtin("iiwa")
    system.wait_sim_time(0.2)
    goal = Q0 + np.array([0.4, -0.3, 0.4, 0.4, 0.0, 0.3, 0.0])
    system.send([goal], [2.0])
    system.wait_sim_time(system.sim_time() + 1.0)
    q_mid = system.q()
    assert np.abs(q_mid - Q0).max() > 0.1  # moving
    n_cmd = len(system.commands)
    killed = time.monotonic()
    system.procs[0].stop(signal.SIGKILL)
    zero = [0.0] * 7
    zero_at = []

    def first_zero():
        if not zero_at and any(c == zero for c in system.commands[n_cmd:]):
            zero_at.append(time.monotonic())
        return bool(zero_at)

    system.probe.wait_for(first_zero, 5, "a zero-torque command")
    assert zero_at[0] - killed < 0.1 + 0.02 + 0.15  # timeout + watchdog tick + delivery
    n_ref = len(system.references)
    system.start_sim()
    system.probe.wait_for(lambda: len(system.references) > n_ref + 300, 20,
                          "the loop to run again")
    first = system.references[n_ref]
    states = {stamp(s): s for s in system.states[-3000:]}
    st = states[stamp(first)]
    np.testing.assert_array_equal(first.position, st.position[:7])  # holds where it is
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
    # sim seconds per wall second, from the sim's own publish times (the probe may lag)
    rate = ((system.sim_time() - stamp(system.states[k]))
            / ((system.state_sent_ns[-1] - system.state_sent_ns[k]) * 1e-9))
    assert 0.98 < rate < 1.02, rate
    np.testing.assert_allclose(system.q(), Q0, atol=5e-3)
    goal = Q0 + 0.2
    t = system.send([goal], [1.0])
    system.wait_sim_time(t + 1.5, timeout=10)
    np.testing.assert_allclose(system.q(), goal, atol=5e-3)
    assert system.non_finite_commands == 0


# --------------------------------------------------------------------------- send_trajectory
def test_send_trajectory_from_a_yaml_file_moves_only_its_joints(system):
    import subprocess

    from ros_helpers import BIN, ros_env

    system.wait_sim_time(0.2)
    t = system.sim_time()
    done = subprocess.run([str(BIN / "send_trajectory"), "--file",
                           str(CONFIG / "trajectory_example.yaml")],
                          env=ros_env(system.domain), capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    system.probe.spin_for(0.3)  # catch up with what was published while we waited
    assert system.sim_time() > t
    system.wait_sim_time(system.sim_time() + 4.5)  # 4 s of trajectory, sent by now
    q = system.q()
    np.testing.assert_allclose(q[[1, 3, 5]], [0.5, -1.0, 0.8], atol=2e-3)  # the file's last point
    np.testing.assert_allclose(q[[0, 2, 4, 6]], Q0[[0, 2, 4, 6]], atol=2e-3)  # others held


def test_send_trajectory_refuses_bad_arguments_and_times_out_without_subscriber(tmp_path):
    import subprocess

    from ros_helpers import BIN, ros_env

    env = ros_env(fresh_domain())
    bad = tmp_path / "bad.yaml"
    bad.write_text("joint_names: [a]\npoints:\n  - positions: [1.0]\n    time_from_start: 0.0\n"
                   "  - positions: [2.0]\n    time_from_start: 0.0\n")
    r = subprocess.run([str(BIN / "send_trajectory"), "--file", str(bad)], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "strictly increasing" in r.stderr
    r = subprocess.run([str(BIN / "send_trajectory"), "--joints", "a", "--point", "1.0",
                        "--time", "1.0", "--wait", "1.0"], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1 and "no subscriber" in r.stderr
    assert "Traceback" not in r.stderr


def test_panda_params_file_runs_the_reduced_model_with_held_fingers(tmp_path):
    domain = fresh_domain()
    panda = str(CONFIG / "panda.yaml")
    probe = Probe(domain)
    states: list[JointState] = []
    probe.node.create_subscription(JointState, "/joint_states", states.append, 100)
    procs = [Proc(name, ["--ros-args", "--params-file", panda], domain, tmp_path)
             for name in ("sim", "controller")]
    try:
        probe.wait_for(lambda: states and stamp(states[-1]) > 1.0, 60, "1 s of panda sim time")
        s = states[-1]
        assert list(s.name)[-2:] == ["panda_finger_joint1", "panda_finger_joint2"]
        q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8]
        np.testing.assert_allclose(s.position[:7], q0, atol=2e-3)  # held by inverse dynamics
    finally:
        outs = [(p.stop(), p.output()) for p in procs]
        probe.close()
    for code, out in outs:
        assert code == 0 and "Traceback" not in out, out


# --------------------------------------------------------------------------- namespaces
def test_two_robots_in_two_namespaces_do_not_cross_talk(tmp_path):
    """__ns:=/left and __ns:=/right on one domain: each controller drives its own sim."""
    domain = fresh_domain()
    probe = Probe(domain)
    states: dict[str, list[JointState]] = {"left": [], "right": []}
    pubs = {}
    for ns in states:
        probe.node.create_subscription(JointState, f"/{ns}/joint_states", states[ns].append, 100)
        pubs[ns] = probe.node.create_publisher(JointTrajectory,
                                               f"/{ns}/motion_controller/joint_trajectory", 10)
    # realtime: two robots at 1 kHz each (two lockstep loops racing on 2 cores starve the probe)
    procs = [Proc(name, ["--ros-args", "--params-file", str(IIWA), "-r", f"__ns:=/{ns}",
                         "-p", "publish_clock:=false", "-p", "mode:=realtime"], domain, tmp_path)
             for ns in states for name in ("sim", "controller")]
    goals = {"left": Q0 + 0.2, "right": Q0 - 0.2}
    try:
        for ns in states:
            probe.wait_for(lambda n=ns: states[n] and stamp(states[n][-1]) > 0.2, 60,
                           f"{ns} running")
            probe.wait_for(lambda n=ns: pubs[n].get_subscription_count() > 0, 20, f"{ns} sub")
        probe.spin_for(0.3)
        t = {}
        for ns, goal in goals.items():
            msg = JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(
                positions=goal.tolist(), time_from_start=Duration(sec=1))])
            for _ in range(3):  # a message sent before discovery settled can be dropped
                q_before = list(states[ns][-1].position[:7])
                pubs[ns].publish(msg)
                try:
                    probe.wait_for(lambda n=ns, b=q_before: np.abs(
                        np.array(states[n][-1].position[:7]) - b).max() > 1e-4, 2.0,
                        f"{ns} to start moving")
                    break
                except AssertionError:
                    continue
            t[ns] = stamp(states[ns][-1])
        # each arm reaches its own goal (a crossed command would send it to the other's); a
        # retried trajectory may be delivered late and restart the 1 s motion, so wait for it
        for ns, goal in goals.items():
            try:
                probe.wait_for(lambda n=ns, g=goal: stamp(states[n][-1]) > t[n] + 1.0 and np.abs(
                    np.array(states[n][-1].position[:7]) - g).max() < 5e-3, 30,
                    f"{ns} at its goal")
            except AssertionError as exc:
                logs = "\n".join(p.output()[-1500:] for p in procs)
                raise AssertionError(f"{exc}; at {states[ns][-1].position[:7]}\n{logs}") from None
        for ns in goals:
            other = goals["right" if ns == "left" else "left"]
            assert np.abs(np.array(states[ns][-1].position[:7]) - other).max() > 0.3
    finally:
        outs = [(p.stop(), p.output()) for p in procs]
        probe.close()
    for code, out in outs:
        assert code == 0 and "Traceback" not in out, out


def test_remapped_topics_carry_the_loop(tmp_path):
    """-r joint_states:=/arm/states and -r effort_controller/commands:=/arm/torque on both
    nodes: the lockstep loop runs on the new names only (sim time advances only when the
    controller answers)."""
    domain = fresh_domain()
    probe = Probe(domain)
    seen: dict[str, list] = {"/arm/states": [], "/joint_states": [], "/arm/torque": []}
    for topic in ("/arm/states", "/joint_states"):
        probe.node.create_subscription(JointState, topic, seen[topic].append, 100)
    probe.node.create_subscription(Float64MultiArray, "/arm/torque", seen["/arm/torque"].append,
                                   100)
    remap = ["-r", "joint_states:=/arm/states", "-r", "effort_controller/commands:=/arm/torque"]
    procs = [Proc(name, ["--ros-args", "--params-file", str(IIWA), *remap], domain, tmp_path)
             for name in ("sim", "controller")]
    try:
        probe.wait_for(lambda: seen["/arm/states"] and stamp(seen["/arm/states"][-1]) > 0.5,
                       60, "the loop on the remapped topics")
        probe.wait_for(lambda: len(seen["/arm/torque"]) > 10, 10, "commands on /arm/torque")
        assert not seen["/joint_states"]
    finally:
        outs = [(p.stop(), p.output()) for p in procs]
        probe.close()
    for code, out in outs:
        assert code == 0 and "Traceback" not in out, out


# --------------------------------------------------------------------------- process faults
@pytest.mark.system_args(sim_args=("-p", "mode:=realtime"))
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
    n_cmd = len(system.commands)
    new = system.start_controller()
    system.probe.wait_for(lambda: len(system.commands) > n_cmd + 200, 30, "the new controller")
    assert max(np.abs(c).max() for c in system.commands[n_cmd:]) <= 300.0  # bounded
    # it holds the position it first saw (its log says which), not the old controller's hold
    import re

    logged = re.search(r"first state: holding q = \[([^\]]*)\]", new.output())
    assert logged, new.output()
    hold = np.array([float(x) for x in logged.group(1).split(",")])
    recent = system.references[-50:]
    for r in recent:
        np.testing.assert_allclose(r.position, hold, atol=6e-5)  # the log rounds to 1e-4
    assert np.abs(hold - Q0).max() > 0.05
    state = {stamp(s): s for s in system.states}.get(stamp(recent[-1]))
    if state is not None:
        assert np.abs(np.array(state.position[:7]) - hold).max() < 0.1  # stopped near there
    t = system.sim_time()
    system.wait_sim_time(t + 0.5, timeout=10)
    q_new = system.q()
    assert np.abs(q_new - Q0).max() > 0.05  # it did not jump back to the old hold
    assert np.abs(q_new - system.q()).max() < 1e-3


# --------------------------------------------------------------------------- parameter abuse
def test_random_parameter_sets_are_applied_whole_or_refused(system):
    import random

    from rcl_interfaces.srv import GetParameters

    rng = random.Random(7)
    names = ["controller", "kp", "kv", "ki", "natural_frequency", "damping_ratio",
             "effort_limit", "integral_limit", "state_timeout", "monitor_every", "no_such_param",
             "task_frame", "orientation_error", "task.kp", "task.natural_frequency",
             "task.posture", "task.damping", "task.euler_method", "task.error_frame"]
    values = [1, -1, 0, 2.5, -3.0, float("nan"), float("inf"), "pd", "pid_inverse_dynamics",
              "nonsense", True, [1.0] * 7, [1.0] * 3, [-1.0] * 7, [5e5] * 7, [1e-9] * 7,
              "task_inverse_dynamics", "se3_inverse_dynamics", "lbr_iiwa_link_7", "quaternion",
              "euler_zyx", "ee", [50.0] * 6, [0.0] * 6, 2]
    getter = system.probe.node.create_client(GetParameters, "/motion_controller/get_parameters")
    system.wait_sim_time(0.2)
    for _ in range(60):
        change = {rng.choice(names): rng.choice(values)}
        results = system.set_params(**change)
        name, value = next(iter(change.items()))
        found = system.probe.call(getter, GetParameters.Request(names=[name])).values
        got = found[0] if found else None
        fields = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value"}
        stored = (None if got is None or got.type not in (1, 2, 3, 4, 8) else
                  list(got.double_array_value) if got.type == 8 else getattr(got,
                                                                             fields[got.type]))
        if results[0].successful:
            assert stored == value or (isinstance(value, list) and stored == value), change
        else:
            assert results[0].reason, change  # refused with a reason
            assert stored != value or (isinstance(value, float) and math.isnan(value)), change
    # the law in force is always one that passed validation: the loop still holds
    t = system.sim_time()
    system.wait_sim_time(t + 0.3)
    assert system.non_finite_commands == 0
    assert all(p.alive() for p in system.procs)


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


def test_a_refused_request_changes_nothing_not_even_monitor_every():
    """set_parameters_atomically with one bad value refuses the whole request."""
    import rclpy
    from rclpy.parameter import Parameter

    from motion_control.ros.controller_node import ControllerNode

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain(),
               args=["x", "--ros-args", "--params-file", str(IIWA)])
    node = ControllerNode(context=ctx)
    try:
        res = node.set_parameters_atomically([Parameter("monitor_every", value=5),
                                              Parameter("kp", value=[1.0, 2.0])])
        assert not res.successful and "kp has 2 values" in res.reason
        assert node.core.monitor_every == 1 and node.get_parameter("monitor_every").value == 1
        assert node.set_parameters_atomically([Parameter("monitor_every", value=5)]).successful
        assert node.core.monitor_every == 5
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_robot_description_alone_brings_up_sim_and_controller_on_that_arm(tmp_path):
    """A params file with only the xarm6 URDF text as robot_description (no robot, no joints):
    both nodes run the xarm6, and every joint law holds it with the derived defaults."""
    urdf = (Path(__import__("pybullet_data").getDataPath()) / "xarm/xarm6_robot.urdf").read_text()
    model = RobotModel(urdf)
    params = tmp_path / "xarm6_description.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "robot_description": urdf, "initial_positions": [0.0, 0.2, -1.6, 0.0, 1.2, 0.0]}}}))
    domain = fresh_domain()
    probe = Probe(domain)
    states: list[JointState] = []
    probe.node.create_subscription(JointState, "/joint_states", states.append, 100)
    client = probe.node.create_client(SetParameters, "/motion_controller/set_parameters")
    sim = Proc("sim", ["--ros-args", "--params-file", str(params)], domain, tmp_path)
    ctl = Proc("controller", ["--ros-args", "--params-file", str(params)], domain, tmp_path)
    try:
        probe.wait_for(lambda: len(states) > 100, 30, "states from the sim")
        assert list(states[-1].name) == [f"joint{i}" for i in range(1, 7)]
        q0 = np.array(states[-1].position)
        for law in JOINT_LAWS:
            req = SetParameters.Request(parameters=[ParameterMsg(
                name="controller", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                        string_value=law))])
            res = probe.call(client, req).results[0]
            assert res.successful, (law, res.reason)
            q_switch = np.array(states[-1].position)
            n0 = len(states)
            # 3 s: the derived PD gains leave some coupled modes lightly damped (test_safety)
            probe.wait_for(lambda n=n0: len(states) > n + 3000, 60, f"3 s under {law}")
            q = np.array(states[-1].position)
            rest = 0.1 if law == "pid" else 0.05  # pid's slow integral still settling
            assert np.abs(np.array(states[-1].velocity)).max() < rest, law
            if law == "pd":  # the seed: a steady error under gravity, e = K_p⁻¹ g(q)
                kp = settings.build(model, {"controller": "pd"}, q=q_switch).law.kp
                np.testing.assert_allclose(q0 - q, model.gravity(q) / kp, atol=0.01)
            elif law != "pid":  # pid removes that error slowly (K_i = ω³ M̄ / 27)
                assert np.abs(q - q0).max() < 0.01, (law, q - q0)
        assert "joint(s)" not in ctl.output()
    finally:
        codes = {p.name: (p.stop(), p.output()) for p in (ctl, sim)}
        probe.close()
    for name, (code, out) in codes.items():
        assert code == 0 and "Traceback" not in out, f"{name}:\n{out}"
    assert "xarm6" in codes["controller"][1]  # the model the controller built is the xarm6
