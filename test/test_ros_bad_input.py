"""Bad messages on every topic: the nodes stay up, refuse with reasons, go on tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ros_helpers import JOINTS, Q0, probe_command, stamp

pytestmark = pytest.mark.timeout(180)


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


#: serialized bytes no JointState or Float64MultiArray has: truncated, a count past the end;
#: and big-endian garbage, which the nodes hand to rclpy's reader
UNREADABLE = (b"\x00\x01\x00\x00" + b"\xff" * 12,
              b"\x00\x01\x00\x00" + bytes(8) + b"\xff\xff\xff\x7f",
              b"\x00\x00\x00\x00" + b"\xff" * 12)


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
            cmd_pub.publish(probe_command(data))
            system.probe.spin_for(0.01)
        # bytes that are no message of the topic's type (read as CDR bytes by both nodes; a
        # typed reader such as the probe's drops them unseen)
        for raw in UNREADABLE:
            state_pub.publish(raw)
            cmd_pub.publish(raw)
            system.probe.spin_for(0.01)
    # a 10,000-point trajectory is valid: it is accepted and followed (back to Q0 at the end)
    huge = JointTrajectory(joint_names=JOINTS)
    for k in range(1, 10001):
        t = k * 0.0005
        huge.points.append(JointTrajectoryPoint(
            positions=(Q0 + 0.05 * np.sin(np.pi * t / 5.0)).tolist(),
            time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))))
    sent = system.sim_time()
    system.traj_pub.publish(huge)
    # followed to its end (5 s): it ends on Q0, and the next trajectory starts from a
    # reference at rest (System.send dates a trajectory by when the reference starts to move;
    # a reference still moving on this one dated the next one too early: seen once in CI,
    # the arm 98 % of the way at the deadline)
    system.probe.wait_for(lambda: system.references and stamp(system.references[-1]) > sent + 5.0
                          and np.allclose(system.references[-1].position, Q0, atol=1e-9), 60,
                          "the 10,000-point trajectory to end on Q0")
    system.wait_sim_time(system.sim_time() + 0.5)
    np.testing.assert_allclose(system.q(), Q0, atol=2e-3)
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
                "no joint names", "no points", "not a readable sensor_msgs/JointState",
                "rclpy cannot read it either"):
        assert why in ctl, why
    sim = system.procs[0].output()
    assert "command rejected, not applied" in sim
    assert "not a readable std_msgs/Float64MultiArray" in sim
    assert "rclpy cannot read it either" in sim
