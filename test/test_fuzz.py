"""Bad input at rate: hypothesis-built messages on every input topic, published at up to 1 kHz
into a running sim + controller (real processes over DDS).

Each example is a batch of messages of random lengths, names, NaN/Inf/1e308/−0.0 values, empty
fields and unsorted times, with valid ones among them. After every batch: both nodes are alive,
no command the nodes published is non-finite or beyond the URDF effort limits. After the
batches a valid trajectory (or target pose) is still followed. Seeded (derandomize), bounded
(max_examples), no shrinking (a failing batch is printed as it was).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped, Transform, Twist
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from rclpy.duration import Duration as RclDuration
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import (
    JointTrajectory,
    JointTrajectoryPoint,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
)

from motion_control.core.model import RobotModel

from ros_helpers import JOINTS, PROBE_LABEL, Q0, System, probe_command

pytestmark = pytest.mark.timeout(300)

FRAME, BASE = "lbr_iiwa_link_7", "lbr_iiwa_link_0"
LIMIT = RobotModel.from_builtin("iiwa").effort_limit
SETTINGS = settings(max_examples=12, derandomize=True, deadline=None, database=None,
                    phases=[Phase.explicit, Phase.generate],
                    suppress_health_check=list(HealthCheck))

special = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, -0.0, 0.0])
numbers = st.one_of(special, st.floats(-10, 10), st.floats(allow_nan=True, allow_infinity=True))
vectors = st.lists(numbers, max_size=9)
names = st.lists(st.sampled_from([*JOINTS, "nobody", ""]), max_size=9)
durations = st.builds(Duration, sec=st.integers(0, 5), nanosec=st.integers(0, 999_999_999))
stamps = st.one_of(st.just(Time()), st.builds(Time, sec=st.integers(0, 2**31 - 1),
                                              nanosec=st.integers(0, 999_999_999)))


@st.composite
def joint_states(draw):
    msg = JointState(name=draw(names), position=draw(vectors), velocity=draw(vectors),
                     effort=draw(vectors))
    msg.header.stamp = draw(stamps)
    return msg


@st.composite
def joint_trajectories(draw):
    points = [JointTrajectoryPoint(positions=draw(vectors), velocities=draw(vectors),
                                   accelerations=draw(st.lists(numbers, max_size=2)),
                                   time_from_start=draw(durations))
              for _ in range(draw(st.integers(0, 4)))]
    return JointTrajectory(joint_names=draw(names), points=points)


@st.composite
def transforms(draw):
    tr = Transform()
    tr.translation.x, tr.translation.y, tr.translation.z = (draw(numbers) for _ in range(3))
    r = tr.rotation
    r.x, r.y, r.z, r.w = (draw(numbers) for _ in range(4))
    return tr


@st.composite
def twists(draw):
    t = Twist()
    t.linear.x, t.linear.y, t.linear.z = (draw(numbers) for _ in range(3))
    t.angular.x, t.angular.y, t.angular.z = (draw(numbers) for _ in range(3))
    return t


@st.composite
def task_trajectories(draw):
    msg = MultiDOFJointTrajectory(
        joint_names=draw(st.lists(st.sampled_from([FRAME, "nobody"]), max_size=2)))
    msg.header.frame_id = draw(st.sampled_from(["", BASE, "map"]))
    for _ in range(draw(st.integers(0, 3))):
        msg.points.append(MultiDOFJointTrajectoryPoint(
            transforms=draw(st.lists(transforms(), max_size=2)),
            velocities=draw(st.lists(twists(), max_size=2)),
            accelerations=draw(st.lists(twists(), max_size=2)),
            time_from_start=draw(durations)))
    return msg


@st.composite
def poses(draw):
    msg = PoseStamped()
    msg.header.frame_id = draw(st.sampled_from(["", BASE, "map"]))
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (draw(numbers) for _ in range(3))
    o.x, o.y, o.z, o.w = (draw(numbers) for _ in range(4))
    return msg


def commands():
    return st.builds(probe_command, vectors)


def valid_trajectory(goal: np.ndarray) -> JointTrajectory:
    return JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(
        positions=goal.tolist(), time_from_start=Duration(sec=1))])


class FuzzSystem(System):
    """System that also counts published commands beyond the effort limits (its own fuzz
    commands excepted: those are the input under test, not the nodes' output)."""

    def __init__(self, tmp_path):
        self.over_limit = 0
        super().__init__(tmp_path)
        n = self.probe.node
        self.pubs = {
            "state": n.create_publisher(JointState, "/joint_states", 10),
            "command": n.create_publisher(Float64MultiArray, "/effort_controller/commands", 10),
            "trajectory": self.traj_pub,
            "task_trajectory": n.create_publisher(MultiDOFJointTrajectory,
                                                  "/motion_controller/task_trajectory", 10),
            "target": n.create_publisher(PoseStamped, "/motion_controller/target_pose", 10),
        }

    def _on_cmd(self, msg):
        mine = msg.layout.dim and msg.layout.dim[0].label == PROBE_LABEL
        data = list(msg.data)
        if not mine and len(data) == 7 and any(abs(x) > lim + 1e-9 for x, lim in zip(
                data, LIMIT, strict=True)):
            self.over_limit += 1
        super()._on_cmd(msg)

    def publish_batch(self, batch) -> None:
        """Publish (kind, message) pairs about 1 ms apart (spinning the probe in between)."""
        for kind, msg in batch:
            self.pubs[kind].publish(msg)
            self.probe.executor.spin_once(timeout_sec=0.001)

    def settle(self, timeout: float = 10.0) -> None:
        """Until every reader has acknowledged every fuzzed message. Right after a fuzz the
        writers still had unacknowledged samples for 1.8-2.9 s (4 runs): a sample lost on the
        way is sent again only after the writer's next heartbeat, so a forged command could
        step the lockstep sim, a 300 N·m kick, while the valid motion after the fuzz runs."""
        for kind, pub in self.pubs.items():
            assert pub.wait_for_all_acked(RclDuration(seconds=timeout)), (
                f"the fuzzed {kind} messages were not all delivered within {timeout} s")

    def check(self) -> None:
        assert all(p.alive() for p in self.procs), [p.output()[-2000:] for p in self.procs]
        assert self.non_finite_commands == 0
        assert self.over_limit == 0


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    with FuzzSystem(tmp_path_factory.mktemp("fuzz")) as s:
        s.wait_sim_time(0.2)
        s.probe.wait_for(lambda: all(p.get_subscription_count() > 0 for p in s.pubs.values()),
                         20, "the nodes to subscribe to every fuzzed topic")
        s.probe.spin_for(0.5)  # readers can match writers after writers see readers: settle
        yield s


def joint_batches():
    valid = st.builds(lambda d: ("trajectory", valid_trajectory(Q0 + np.array(d))),
                      st.lists(st.floats(-0.2, 0.2), min_size=7, max_size=7))
    return st.lists(st.one_of(
        st.tuples(st.just("state"), joint_states()),
        st.tuples(st.just("trajectory"), joint_trajectories()),
        st.tuples(st.just("command"), commands()),
        st.tuples(st.just("task_trajectory"), task_trajectories()),
        st.tuples(st.just("target"), poses()),
        valid), min_size=20, max_size=80)


def pose_msg(p: np.ndarray, R: np.ndarray) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = BASE
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
    q = pin.Quaternion(R)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = float(q.x), float(q.y), float(q.z), float(q.w)
    return msg


T_Q0 = RobotModel.from_builtin("iiwa").frame_placement(Q0, FRAME)


def task_batches():
    valid = st.builds(lambda d: ("target", pose_msg(T_Q0.translation + np.array(d),
                                                     T_Q0.rotation)),
                      st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3))
    return st.lists(st.one_of(valid,
        st.tuples(st.just("state"), joint_states()),
        st.tuples(st.just("trajectory"), joint_trajectories()),
        st.tuples(st.just("command"), commands()),
        st.tuples(st.just("task_trajectory"), task_trajectories()),
        st.tuples(st.just("target"), poses())), min_size=20, max_size=80)


@SETTINGS
@given(batch=joint_batches())
def test_fuzzed_input_under_a_joint_law_never_brings_a_node_down(fuzz, batch):
    fuzz.publish_batch(batch)
    fuzz.probe.spin_for(0.05)
    fuzz.check()


def test_after_the_joint_fuzz_a_valid_trajectory_is_followed(fuzz):
    fuzz.settle()  # no fuzzed message still on its way
    fuzz.probe.spin_for(0.5)  # stale after a forged future stamp? the watchdog re-takes states
    fuzz.probe.wait_for(lambda: fuzz.latest_diag().get("watchdog") == "ok", 10, "watchdog ok")
    goal = Q0 + np.array([0.2, 0.1, -0.2, 0.2, 0.1, -0.1, 0.2])
    t = fuzz.send([goal], [1.0])
    fuzz.wait_sim_time(t + 1.8)
    np.testing.assert_allclose(fuzz.q(), goal, atol=2e-3, err_msg=(
        f"sent at sim time {t:.3f} s, now {fuzz.sim_time():.3f} s; diagnostics "
        f"{fuzz.latest_diag()}; controller log tail: {fuzz.procs[1].output()[-3000:]}"))
    fuzz.check()
    out = fuzz.procs[1].output()
    assert int(fuzz.latest_diag()["trajectories"]) > 1  # the interleaved valid ones were taken
    for why in ("state rejected", "trajectory rejected", "target pose rejected"):
        assert why in out, why
    assert "command rejected, not applied" in fuzz.procs[0].output()


@SETTINGS
@given(batch=task_batches())
def test_fuzzed_input_under_a_task_law_never_brings_a_node_down(fuzz, batch):
    if fuzz.latest_diag().get("law") != "task_inverse_dynamics":
        assert fuzz.set_params(controller="task_inverse_dynamics")[0].successful
    fuzz.publish_batch(batch)
    fuzz.probe.spin_for(0.05)
    fuzz.check()


def test_after_the_task_fuzz_a_valid_target_pose_is_followed(fuzz):
    fuzz.settle()  # no fuzzed message still on its way
    fuzz.probe.spin_for(0.5)
    fuzz.probe.wait_for(lambda: fuzz.latest_diag().get("watchdog") == "ok", 10, "watchdog ok")
    # forged states may have flung the arm anywhere (against a joint limit): back to Q0 under
    # a joint law first, so the target is reachable
    assert fuzz.set_params(controller="inverse_dynamics")[0].successful
    fuzz.send([Q0], [1.0])
    fuzz.wait_sim_time(fuzz.sim_time() + 1.5)
    np.testing.assert_allclose(fuzz.q(), Q0, atol=2e-3)
    assert fuzz.set_params(controller="task_inverse_dynamics")[0].successful
    model = RobotModel.from_builtin("iiwa")
    T = model.frame_placement(fuzz.q(), FRAME)
    target = pin.SE3(T.rotation, T.translation + np.array([0.05, -0.05, 0.05]))
    msg = pose_msg(target.translation, target.rotation)
    assert int(fuzz.latest_diag()["targets"]) > 0  # the interleaved valid ones were taken
    for _ in range(3):  # a new writer's first message may be dropped (bounded retries)
        fuzz.pubs["target"].publish(msg)
        fuzz.wait_sim_time(fuzz.sim_time() + 1.5)
        p = model.frame_placement(fuzz.q(), FRAME).translation
        if np.linalg.norm(p - target.translation) < 1e-3:
            break
    assert np.linalg.norm(p - target.translation) < 1e-3, (fuzz.latest_diag(),
                                                           fuzz.procs[1].output()[-3000:])
    fuzz.check()
