"""FollowJointTrajectory over DDS: real sim and controller processes, an rclpy ActionClient,
and ~/controller_state; the upstream type hashes as discovery reports them. The semantics in
detail are test_follow.py (in-process)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance, JointTrajectoryControllerState
from rclpy.action import ActionClient
from trajectory_msgs.msg import JointTrajectoryPoint

from ros_helpers import BIN, JOINTS, Q0, System, fresh_domain, ros_env

pytestmark = pytest.mark.timeout(180)
ACTION = "/motion_controller/follow_joint_trajectory"
ROOT = Path(__file__).resolve().parent.parent
#: control_msgs 5.x (Jazzy), as `ros2 topic info --verbose` shows them on a ROS machine
UPSTREAM = {
    "control_msgs/action/FollowJointTrajectory":
        "RIHS01_738ebcb7a2d7cfa42f9f1001cc99ce3a4383d1cfe508015d9be8485e4b1c66f6",
    "control_msgs/msg/JointTolerance":
        "RIHS01_c254f9cece0f3b733017b6990fd46d1326e25242d6b8844398c97d9a88e7d648",
    "control_msgs/msg/JointTrajectoryControllerState":
        "RIHS01_51d8dd89cc624cbe9daaeeb4d80d6de9b86168ffdc3be41fefc0953e3c26e480",
}


def duration(t: float) -> Duration:
    return Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))


def goal_msg(points, joints=JOINTS, **kw) -> FollowJointTrajectory.Goal:
    """points: (positions, time_from_start) pairs, or JointTrajectoryPoints."""
    g = FollowJointTrajectory.Goal(**kw)
    g.trajectory.joint_names = list(joints)
    g.trajectory.points = [p if isinstance(p, JointTrajectoryPoint) else JointTrajectoryPoint(
        positions=[float(x) for x in p[0]], time_from_start=duration(p[1])) for p in points]
    return g


def at(s: System, q, tol: float, timeout: float = 5.0) -> None:
    """The probe sees the arm within tol of q (it reads states behind the loop: wait, bounded,
    for it to catch up)."""
    s.probe.wait_for(lambda: np.abs(s.q() - q).max() < tol, timeout,
                     f"the arm within {tol} of {np.round(q, 3).tolist()} (at {s.q().tolist()})")


class Follow:
    """An ActionClient on the probe, with bounded waits."""

    def __init__(self, system: System) -> None:
        self.probe = system.probe
        self.client = ActionClient(self.probe.node, FollowJointTrajectory, ACTION)
        self.feedback: list = []
        self.probe.wait_for(self.client.server_is_ready, 30, "the action server")

    def send(self, goal):
        fut = self.client.send_goal_async(goal, feedback_callback=self.feedback.append)
        self.probe.wait_for(fut.done, 20, "the goal response")
        handle = fut.result()
        assert handle.accepted  # refusals come back as results, with the reason
        return handle

    def result(self, handle, timeout: float = 30.0):
        fut = handle.get_result_async()
        self.probe.wait_for(fut.done, timeout, "the goal's result")
        r = fut.result()
        return r.status, r.result.error_code, r.result.error_string

    def run(self, goal, timeout: float = 30.0):
        return self.result(self.send(goal), timeout)


def test_goals_succeed_within_tolerance_and_bad_ones_end_with_jtc_codes(tmp_path):
    tol = 2e-3
    args = [a for j in JOINTS for a in ("-p", f"constraints.{j}.goal:={tol}")]
    with System(tmp_path, ctl_args=args) as s:
        states: list[JointTrajectoryControllerState] = []
        s.probe.node.create_subscription(JointTrajectoryControllerState,
                                         "/motion_controller/controller_state",
                                         states.append, 100)
        follow = Follow(s)
        s.wait_sim_time(0.1)
        goal = Q0 + 0.15
        status, code, text = follow.run(goal_msg([(goal, 1.0)]))
        assert (status, code, text) == (GoalStatus.STATUS_SUCCEEDED, 0,
                                        "Goal successfully reached!")
        at(s, goal, tol)
        fb = follow.feedback[-1].feedback
        assert list(fb.joint_names) == JOINTS
        assert np.abs(np.array(fb.desired.positions) - np.array(fb.actual.positions)
                      - np.array(fb.error.positions)).max() < 1e-12
        # a goal as MoveIt sends them: stamp 0, p + v + a, the first point at 0 (the current
        # state, dropped as JTC drops it), zero velocity at the end
        back = []
        for k, t in enumerate(np.linspace(0.0, 1.0, 6)):
            qk = goal + (Q0 - goal) * (3 * (k / 5) ** 2 - 2 * (k / 5) ** 3)
            vk = (Q0 - goal) * (6 * (k / 5) - 6 * (k / 5) ** 2)  # ds/dt with T = 1 s
            ak = (Q0 - goal) * (6 - 12 * (k / 5))
            back.append(JointTrajectoryPoint(positions=qk.tolist(), velocities=vk.tolist(),
                                             accelerations=ak.tolist(),
                                             time_from_start=duration(t)))
        assert follow.run(goal_msg(back))[:2] == (GoalStatus.STATUS_SUCCEEDED, 0)
        at(s, Q0, tol)
        # ~/controller_state: reference - feedback = error, output = the command sent
        s.probe.wait_for(lambda: len(states) > 20, 10, "~/controller_state")
        st = states[-1]
        assert list(st.joint_names) == JOINTS
        assert np.abs(np.array(st.reference.positions) - np.array(st.feedback.positions)
                      - np.array(st.error.positions)).max() < 1e-12
        assert len(st.output.effort) == 7 and np.isfinite(st.output.effort).all()
        # refused, with JTC's codes and the topic's reasons
        bad = list(JOINTS)
        bad[2] = "elbow"
        status, code, text = follow.run(goal_msg([(Q0, 1.0)], joints=bad))
        assert (status, code) == (GoalStatus.STATUS_ABORTED, FollowJointTrajectory.Result
                                  .INVALID_JOINTS) and "['elbow']" in text
        old = goal_msg([(Q0, 0.01)])
        old.trajectory.header.stamp.sec = 0
        old.trajectory.header.stamp.nanosec = 1_000_000  # t = 1 ms, long gone
        status, code, text = follow.run(old)
        assert code == FollowJointTrajectory.Result.OLD_HEADER_TIMESTAMP and "past" in text
        status, code, text = follow.run(goal_msg(
            [(Q0, 1.0)], goal_tolerance=[JointTolerance(name=JOINTS[0], position=-5.0)]))
        assert code == FollowJointTrajectory.Result.INVALID_GOAL and "not a tolerance" in text
        # under a task law, goals are refused with the reason
        assert s.set_params(controller="task_inverse_dynamics")[0].successful
        status, code, text = follow.run(goal_msg([(Q0, 1.0)]))
        assert code == FollowJointTrajectory.Result.INVALID_GOAL and "task-space law" in text


def test_goal_tolerance_times_out_after_goal_time_and_the_arm_holds(tmp_path):
    with System(tmp_path) as s:
        follow = Follow(s)
        s.wait_sim_time(0.1)
        goal = Q0 - 0.1
        # a goal tolerance the arm cannot meet (1e-12 rad), 0.3 s of grace
        status, code, text = follow.run(goal_msg(
            [(goal, 0.5)], goal_tolerance=[JointTolerance(name=j, position=1e-12)
                                           for j in JOINTS], goal_time_tolerance=duration(0.3)))
        assert (status, code) == (GoalStatus.STATUS_ABORTED,
                                  FollowJointTrajectory.Result.GOAL_TOLERANCE_VIOLATED)
        assert "goal_time_tolerance" in text and "position error" in text
        at(s, goal, 5e-3)  # it got there: only the tolerance failed


def test_preemption_cancel_and_a_topic_trajectory_during_a_goal(tmp_path):
    with System(tmp_path) as s:
        follow = Follow(s)
        s.wait_sim_time(0.1)
        first = follow.send(goal_msg([(Q0 + 0.3, 3.0)]))
        s.probe.wait_for(lambda: first.status == GoalStatus.STATUS_EXECUTING, 10,
                         "the goal EXECUTING, as JTC's")
        s.wait_sim_time(s.sim_time() + 0.5)
        second = follow.send(goal_msg([(Q0 - 0.3, 3.0)]))
        assert follow.result(first) == (GoalStatus.STATUS_ABORTED, -1, "Current goal "
                                        "cancelled due to new incoming action.")
        s.wait_sim_time(s.sim_time() + 1.0)  # mid-motion
        fut = second.cancel_goal_async()
        s.probe.wait_for(fut.done, 10, "the cancel response")
        status, code, _ = follow.result(second)
        assert (status, code) == (GoalStatus.STATUS_CANCELED, 0)
        at_cancel = s.q()
        s.wait_sim_time(s.sim_time() + 1.0)
        # it holds close to where the arm was, far from where the goal went
        assert np.abs(s.q() - at_cancel).max() < 0.05
        assert np.abs(s.q() - (Q0 - 0.3)).max() > 0.1
        # a topic trajectory replaces an active goal's motion; the goal ends by it
        third = follow.send(goal_msg([(Q0 + 0.2, 5.0)]))
        s.wait_sim_time(s.sim_time() + 0.3)
        s.send([Q0], [0.5])
        assert follow.result(third, 10)[:2] == (GoalStatus.STATUS_SUCCEEDED, 0)
        at(s, Q0, 1e-2)


def test_a_goal_the_arm_cannot_follow_violates_its_path_tolerance_and_holds(tmp_path):
    """A 60 N·m disturbance on joint 2 in the sim: the arm sags beyond a 0.02 rad path
    tolerance, the goal aborts and the reference holds where the arm was."""
    dist = "disturbance:=[0.0, 60.0, 0.0, 0.0, 0.0, 0.0, 0.0]"
    args = [a for j in JOINTS for a in ("-p", f"constraints.{j}.trajectory:=0.02")]
    with System(tmp_path, sim_args=["-p", dist], ctl_args=args) as s:
        follow = Follow(s)
        s.wait_sim_time(0.3)
        status, code, text = follow.run(goal_msg([(Q0 + 0.3, 2.0)]))
        assert (status, code) == (GoalStatus.STATUS_ABORTED,
                                  FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED)
        assert "lbr_iiwa_joint_2 position error" in text
        s.wait_sim_time(s.sim_time() + 0.2)
        held = np.array(s.references[-1].position)
        s.wait_sim_time(s.sim_time() + 1.0)
        assert np.array_equal(np.array(s.references[-1].position), held)
        assert np.abs(held - (Q0 + 0.3)).max() > 0.2


def test_the_types_on_the_wire_are_upstream_control_msgs(tmp_path):
    """The type hashes discovery reports for ~/controller_state and the action's feedback,
    and the installed type descriptions' hashes, are control_msgs 5.x's."""
    import control_msgs

    with System(tmp_path) as s:
        node = s.probe.node
        topic = "/motion_controller/controller_state"
        feedback = ACTION + "/_action/feedback"
        s.probe.wait_for(lambda: node.get_publishers_info_by_topic(topic) and
                         node.get_publishers_info_by_topic(feedback), 30, "the publishers")
        state = node.get_publishers_info_by_topic(topic)[0]
        assert state.topic_type == "control_msgs/msg/JointTrajectoryControllerState"
        assert str(state.topic_type_hash) == UPSTREAM[state.topic_type]
        fb = node.get_publishers_info_by_topic(feedback)[0]
    # the action's own hash and JointTolerance's are in its type description, beside the
    # feedback message's that discovery reported
    share = Path(control_msgs.__file__).resolve().parents[3] / "share" / "control_msgs"
    if not share.is_dir():  # a ROS install: <prefix>/lib/python3.x/site-packages/control_msgs
        share = Path(control_msgs.__file__).resolve().parents[4] / "share" / "control_msgs"
    desc = json.loads((share / "action" / "FollowJointTrajectory.json").read_text())
    hashes = {h["type_name"]: h["hash_string"] for h in desc["type_hashes"]}
    assert hashes[fb.topic_type] == str(fb.topic_type_hash)
    for name in ("control_msgs/action/FollowJointTrajectory", "control_msgs/msg/JointTolerance"):
        assert hashes[name] == UPSTREAM[name], name


@pytest.mark.parametrize(("var", "words"), [
    ("CMAKE", "CMake not found (/nonexistent/cmake): install cmake"),
    ("CC", "no C compiler found (/nonexistent/cc): install gcc, or set CC"),
    ("CXX", "no C++ compiler found (/nonexistent/cxx): install g++, or set CXX")])
def test_the_interface_build_names_a_missing_tool(tmp_path, var, words):
    env = dict(os.environ, **{var: f"/nonexistent/{var.lower()}"})
    out = subprocess.run(["bash", str(ROOT / "scripts" / "build_interfaces.sh"),
                          str(tmp_path / "prefix")], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 1 and words in out.stderr, out.stderr
    assert not (tmp_path / "prefix" / "share").exists()  # nothing half-built


@pytest.mark.timeout(300)
def test_control_msgs_from_another_prefix_is_used_and_not_rebuilt(tmp_path):
    """A machine whose control_msgs comes from elsewhere (simulated: built once into a
    separate prefix, put first on the paths): build_interfaces.sh --if-needed uses it, and
    the controller serves goals with it."""
    prefix = tmp_path / "prefix"
    build = subprocess.run(["bash", str(ROOT / "scripts" / "build_interfaces.sh"), str(prefix)],
                           capture_output=True, text=True, timeout=240)
    assert build.returncode == 0, build.stderr[-3000:]
    site = prefix / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"
    env = ros_env(fresh_domain())
    env.update(PYTHONPATH=f"{site}{os.pathsep}{env.get('PYTHONPATH', '')}",
               AMENT_PREFIX_PATH=f"{prefix}{os.pathsep}{env['AMENT_PREFIX_PATH']}",
               LD_LIBRARY_PATH=f"{prefix / 'lib'}{os.pathsep}{env.get('LD_LIBRARY_PATH', '')}")
    where = subprocess.run([str(BIN / "python"), "-c", "import control_msgs.action, "
                            "control_msgs; print(control_msgs.__file__)"],
                           env=env, capture_output=True, text=True, timeout=60)
    assert where.returncode == 0, where.stderr
    assert where.stdout.strip().startswith(str(site)), where.stdout
    # a venv without a build of its own (its python, outside it): the other one is used
    fake = tmp_path / "venv"
    (fake / "bin").mkdir(parents=True)
    (fake / "bin" / "python").symlink_to(BIN / "python")
    real_site = Path(np.__file__).resolve().parents[1]
    env2 = dict(env, MC_VENV=str(fake), PYTHONPATH=f"{site}{os.pathsep}{real_site}")
    decide = subprocess.run(["bash", str(ROOT / "scripts" / "build_interfaces.sh"),
                             "--if-needed"], env=env2, capture_output=True, text=True,
                            timeout=60)
    assert decide.returncode == 0, decide.stderr
    assert f"using control_msgs from {site}" in decide.stderr, decide.stderr
    assert not (fake / "share").exists()  # nothing built
    # and the controller serves goals with it
    paths = {k: env[k] for k in ("PYTHONPATH", "AMENT_PREFIX_PATH", "LD_LIBRARY_PATH")}
    with System(tmp_path, env=paths) as s:
        follow = Follow(s)
        s.wait_sim_time(0.1)
        assert follow.run(goal_msg([(Q0 + 0.1, 0.5)]))[:2] == (GoalStatus.STATUS_SUCCEEDED, 0)
        # the controller's control_msgs libraries are the other prefix's
        maps = Path(f"/proc/{s.procs[-1].popen.pid}/maps").read_text()
        loaded = {line.split()[-1] for line in maps.splitlines() if "control_msgs" in line}
        assert loaded and all(str(prefix) in f for f in loaded), loaded
