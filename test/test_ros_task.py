"""Task-space topics over real DDS: ~/target_pose, ~/task_trajectory, ~/task_error, and the
refusals (NaN poses, non-unit quaternions, wrong frame_id, unknown frames, wrong space)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped, Transform, Twist
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from motion_control.core.model import RobotModel

from ros_helpers import JOINTS, System, stamp

pytestmark = pytest.mark.timeout(180)

FRAME = "lbr_iiwa_link_7"
BASE = "lbr_iiwa_link_0"


class TaskSystem(System):
    """System plus the task topics."""

    def __init__(self, tmp_path, law="task_inverse_dynamics", monitor_every=1):
        super().__init__(tmp_path, ctl_args=("-p", f"controller:={law}",
                                             "-p", f"monitor_every:={monitor_every}"))
        n = self.probe.node
        self.task_errors: list[JointState] = []
        self.task_refs: list[PoseStamped] = []
        # depth 1,000: the probe's own pauses (a pytest process late in a full suite) must not
        # cost samples; alone it already got only 60-85 % of the states, in 12-18 ms gaps
        n.create_subscription(JointState, "/motion_controller/task_error",
                              lambda m: self._keep(self.task_errors, m), 1000)
        n.create_subscription(PoseStamped, "/motion_controller/task_reference",
                              lambda m: self._keep(self.task_refs, m), 1000)
        self.target_pub = n.create_publisher(PoseStamped, "/motion_controller/target_pose", 10)
        self.task_traj_pub = n.create_publisher(MultiDOFJointTrajectory,
                                                "/motion_controller/task_trajectory", 10)
        self.model = RobotModel.from_builtin("iiwa")

    def pose(self) -> np.ndarray:
        return self.model.frame_placement(self.q(), FRAME).homogeneous.copy()

    def publish_until(self, pub, msg, moved, what: str) -> None:
        """DDS may drop the first message of a new writer: publish until ``moved`` (3 tries)."""
        self.probe.wait_for(lambda: pub.get_subscription_count() > 0, 20, what)
        for _ in range(3):
            pub.publish(msg)
            try:
                self.probe.wait_for(moved, 2.0, what)
                return
            except AssertionError:
                continue
        raise AssertionError(f"the controller never took the {what}")


def pose_msg(T: np.ndarray, frame_id: str = BASE) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    q = pin.Quaternion(T[:3, :3])
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in T[:3, 3])
    msg.pose.orientation.x, msg.pose.orientation.y = float(q.x), float(q.y)
    msg.pose.orientation.z, msg.pose.orientation.w = float(q.z), float(q.w)
    return msg


def task_trajectory(poses, times, frame=FRAME, frame_id=BASE) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory(joint_names=[frame])
    msg.header.frame_id = frame_id
    for T, t in zip(poses, times, strict=True):
        q = pin.Quaternion(T[:3, :3])
        tr = Transform()
        tr.translation.x, tr.translation.y, tr.translation.z = (float(x) for x in T[:3, 3])
        tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = (
            float(q.x), float(q.y), float(q.z), float(q.w))
        msg.points.append(MultiDOFJointTrajectoryPoint(
            transforms=[tr], time_from_start=Duration(sec=int(t), nanosec=int((t % 1) * 1e9))))
    return msg


@pytest.fixture
def task_system(tmp_path, request):
    """A TaskSystem; ``parametrize("task_system", [N], indirect=True)``: monitor_every N."""
    s = TaskSystem(tmp_path, monitor_every=getattr(request, "param", 1))
    with s:
        yield s


# monitor_every 10: the probe (a Python executor) cannot take five topics at the lockstep
# loop's rate; with every sample its task_error queue (1,000) held 0.3 s of the loop once the
# nodes' Fast DDS profile made it ~3x faster here, and a full suite lost 730 samples in one gap
@pytest.mark.parametrize("task_system", [10], indirect=True)
def test_target_pose_and_task_trajectory_are_followed(task_system):
    s = task_system
    s.wait_sim_time(0.2)
    s.probe.wait_for(lambda: bool(s.task_errors), 20, "~/task_error")
    T0 = s.pose()
    target = (pin.SE3(T0) * pin.SE3(pin.exp3(np.array([0.0, 0.3, 0.2])),
                                    np.array([0.05, -0.08, 0.05]))).homogeneous
    s.publish_until(s.target_pub, pose_msg(target),
                    lambda: s.task_refs and abs(s.task_refs[-1].pose.position.x - target[0, 3])
                    < 1e-9, "target pose")
    t = s.sim_time()
    s.wait_sim_time(t + 2.0)  # ω = 10 rad/s: e(2 s) ≈ 4e-8 e₀
    T = s.pose()
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-4
    assert np.linalg.norm(pin.log3(T[:3, :3].T @ target[:3, :3])) < 1e-3
    assert np.abs(s.task_errors[-1].position).max() < 1e-4
    assert list(s.task_errors[-1].name) == ["x", "y", "z", "rx", "ry", "rz"]
    # a task trajectory back to T0 through a midpoint 10 cm up
    mid = T0.copy()
    mid[2, 3] += 0.1
    msg = task_trajectory([mid, T0], [1.0, 2.0])
    s.publish_until(s.task_traj_pub, msg,
                    lambda: s.task_refs and abs(s.task_refs[-1].pose.position.x - target[0, 3])
                    > 1e-6, "task trajectory")
    t = s.sim_time()
    s.wait_sim_time(t + 2.5)
    # the probe's task samples come on their own reader: on a loaded machine they arrived up
    # to a second of sim time behind its states (the last tenths of the move missing when only
    # the states were waited for, 2 of 6 runs beside two CPU burners)
    s.probe.wait_for(lambda: any(stamp(e) >= t + 2.0 for e in s.task_errors[-50:]), 20,
                     "the task samples of the whole move")
    moving = [e for e in s.task_errors if t < stamp(e) < t + 2.0]
    # monitor_every 10: 200 samples over the move, but a sample the loop had no slack for is
    # dropped by design, and a probe short of CPU may lose some: what the check below needs is
    # samples all along the move, in 8 of its 10 tenths at least
    bins = {int((stamp(e) - t) / 0.2) for e in moving}
    gap = float(np.max(np.diff(sorted(stamp(e) for e in moving)))) if len(moving) > 1 else 2.0
    d = s.latest_diag()
    assert len(moving) > 50 and len(bins) >= 8, (
        f"{len(moving)} moving samples in tenths {sorted(bins)}, longest gap {gap:.3f} s; the "
        f"probe got {len([e for e in s.states if t < stamp(e) < t + 2.0])} states of the move; "
        f"the controller: deferred_dropped {d.get('deferred_dropped')}, deferred_starved "
        f"{d.get('deferred_starved')}")
    # measured 0.06 mm; a dropped feedforward gives 6.7 mm
    assert max(np.abs(e.position[:3]).max() for e in moving) < 1e-3
    assert np.linalg.norm(s.pose()[:3, 3] - T0[:3, 3]) < 1e-4
    diag = s.latest_diag()
    assert diag["law"] == "task_inverse_dynamics" and float(diag["manipulability"]) > 0.01
    assert float(diag["sigma_min"]) > 0 and s.non_finite_commands == 0


def test_bad_task_input_is_refused_with_reasons_and_the_arm_holds(task_system):
    s = task_system
    s.wait_sim_time(0.2)
    s.probe.wait_for(lambda: bool(s.task_errors), 20, "~/task_error")
    T0 = s.pose()
    s.probe.wait_for(lambda: s.target_pub.get_subscription_count() > 0
                     and s.task_traj_pub.get_subscription_count() > 0, 20, "subscriptions")
    nan_pose = pose_msg(T0)
    nan_pose.pose.position.y = math.nan
    long_quat = pose_msg(T0)
    o = long_quat.pose.orientation
    o.x, o.y, o.z, o.w = 3 * o.x, 3 * o.y, 3 * o.z, 3 * o.w
    zero_quat = pose_msg(T0)
    zero_quat.pose.orientation.x = zero_quat.pose.orientation.y = 0.0
    zero_quat.pose.orientation.z = zero_quat.pose.orientation.w = 0.0
    far = T0.copy()
    far[0, 3] += 0.1
    bad_traj = [
        task_trajectory([far], [1.0], frame="no_such_link"),
        task_trajectory([far], [1.0], frame_id="map"),
        task_trajectory([far, far], [1.0, 0.5]),
        MultiDOFJointTrajectory(joint_names=[FRAME]),
    ]
    nan_traj = task_trajectory([far], [1.0])
    nan_traj.points[0].transforms[0].translation.z = math.inf
    bad_traj.append(nan_traj)
    twist_traj = task_trajectory([far], [1.0])
    twist_traj.points[0].velocities = [Twist(), Twist()]
    bad_traj.append(twist_traj)
    for _ in range(2):
        for msg in (nan_pose, long_quat, zero_quat, pose_msg(far, "map")):
            s.target_pub.publish(msg)
            s.probe.spin_for(0.02)
        for msg in bad_traj:
            s.task_traj_pub.publish(msg)
            s.probe.spin_for(0.02)
    t = s.sim_time()
    s.wait_sim_time(t + 0.5)
    assert np.linalg.norm(s.pose()[:3, 3] - T0[:3, 3]) < 1e-4  # nothing was half-applied
    assert all(p.alive() for p in s.procs) and s.non_finite_commands == 0
    # a joint trajectory while a task law runs is refused (under a joint law task input is
    # followed by Method 1: test_method1_under_joint_laws_through_ros)
    s.traj_pub.publish(s_joint_trajectory())
    s.probe.spin_for(0.3)
    results = s.set_params(task_frame="no_such_link")
    assert not results[0].successful and "no_such_link" in results[0].reason
    t = s.sim_time()
    s.wait_sim_time(t + 0.3)
    assert np.linalg.norm(s.pose()[:3, 3] - T0[:3, 3]) < 1e-3
    ctl = s.procs[1].output()
    for why in ("is not finite", "has norm 3", "'map' is not the model's base "
                "frame", "must be exactly ['lbr_iiwa_link_7']", "strictly increasing",
                "has no points", "non-finite value", "0 or 1 of the others",
                "a joint trajectory while the task-space law"):
        assert why in ctl, why


def s_joint_trajectory():
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    return JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(
        positions=[0.1] * 7, time_from_start=Duration(sec=1))])


def test_an_unreachable_target_is_refused_with_the_reason_and_a_reachable_one_is_followed(
        task_system):
    s = task_system
    s.wait_sim_time(0.2)
    s.probe.wait_for(lambda: bool(s.task_errors), 20, "~/task_error")
    T0 = s.pose()
    far = T0.copy()
    far[:3, 3] = [1.5, 0.0, 0.5]  # beyond the iiwa's 1.10 m from its first joint
    ctl = s.procs[1]
    for _ in range(10):  # the first publish may precede matching: until the refusal is logged
        s.target_pub.publish(pose_msg(far))
        s.probe.spin_for(0.3)
        if "outside the workspace" in ctl.output():
            break
    out = ctl.output()
    assert "target pose rejected, current motion continues: target is outside the workspace" \
        in out, out
    assert "the arm reaches at most 1.10" in out
    t = s.sim_time()
    s.wait_sim_time(t + 0.5)
    np.testing.assert_allclose(s.pose()[:3, 3], T0[:3, 3], atol=1e-6)  # nothing moved
    target = T0.copy()
    target[:3, 3] += [0.05, 0.0, -0.05]
    s.publish_until(s.target_pub, pose_msg(target),
                    lambda: s.task_refs and abs(s.task_refs[-1].pose.position.x - target[0, 3])
                    < 1e-9, "target pose")
    s.wait_sim_time(s.sim_time() + 2.0)
    assert np.linalg.norm(s.pose()[:3, 3] - target[:3, 3]) < 1e-4


def pybullet_pose(q: np.ndarray) -> np.ndarray:
    """The task frame's pose as pybullet's own forward kinematics sees it at q (4, 4)."""
    import pybullet as p

    from motion_control.core.robots import builtin_urdf_path
    from sim_bridge.world import World, WorldConfig

    with World(WorldConfig(str(builtin_urdf_path("iiwa")), joints=JOINTS,
                           initial_positions=list(q))) as w:
        link = w.link_index[FRAME]
        pos, quat = p.getLinkState(w.body, link, computeForwardKinematics=True,
                                   physicsClientId=w.client)[4:6]
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    T[:3, 3] = pos
    return T


def test_method1_under_joint_laws_through_ros(task_system):
    """Task input under a joint law goes through inverse kinematics (Method 1): a target under
    pd_plus is reached as pybullet's own FK sees it; a task trajectory under inverse_dynamics
    is followed; one that needs a joint beyond its limit is refused with the reason."""
    s = task_system
    s.wait_sim_time(0.2)
    assert s.set_params(controller="pd_plus")[0].successful
    s.probe.wait_for(lambda: s.latest_diag().get("law") == "pd_plus", 10, "pd_plus in force")
    T0 = s.pose()
    target = (pin.SE3(T0) * pin.SE3(pin.exp3(np.array([0.0, 0.2, 0.0])),
                                    np.array([0.05, 0.0, -0.05]))).homogeneous
    ctl = s.procs[1]
    for _ in range(10):  # until the controller has it (the first publish may precede matching)
        s.target_pub.publish(pose_msg(target))
        s.probe.spin_for(0.3)
        if "target pose accepted" in ctl.output():
            break
    assert "(Method 1: to q_d = " in ctl.output()
    s.wait_sim_time(s.sim_time() + 3.0)
    T = pybullet_pose(s.q())
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-3
    assert np.linalg.norm(pin.log3(T[:3, :3].T @ target[:3, :3])) < 1e-2
    # a task trajectory back, under inverse_dynamics
    assert s.set_params(controller="inverse_dynamics")[0].successful
    msg = task_trajectory([T0], [1.5])
    n = ctl.output().count("task trajectory accepted")
    for _ in range(10):
        s.task_traj_pub.publish(msg)
        s.probe.spin_for(0.3)
        if ctl.output().count("task trajectory accepted") > n:
            break
    assert "(Method 1 under inverse_dynamics" in ctl.output()
    s.wait_sim_time(s.sim_time() + 2.0)
    assert np.linalg.norm(pybullet_pose(s.q())[:3, 3] - T0[:3, 3]) < 1e-4
    # out of reach (1.14 m from the first joint; the arm reaches 1.10 m): refused whole
    beyond = T0.copy()
    beyond[:3, 3] = [0.0, 0.0, 1.30]
    s.task_traj_pub.publish(task_trajectory([beyond], [1.0]))
    s.probe.wait_for(lambda: "outside the workspace" in ctl.output()
                     or "cannot be reached" in ctl.output(), 10, "the refusal")
