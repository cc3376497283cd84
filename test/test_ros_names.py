"""Namespaces and remapping: the loop runs on the names it is given, and only there."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ros_helpers import BIN, IIWA, JOINTS, Q0, Session, fresh_domain, ros_env, stamp

pytestmark = pytest.mark.timeout(180)


# --------------------------------------------------------------------------- namespaces
def test_two_robots_in_two_namespaces_do_not_cross_talk(tmp_path):
    """__ns:=/left and __ns:=/right on one domain: each controller drives its own sim.

    Lockstep, so the plant waits out what the middleware does when five participants start
    together. In realtime this test failed about 1 run in 50: core dumps taken while a
    controller's command publish had blocked for more than 80 ms showed Fast DDS's shared-memory
    transport opening a peer's port (a port health check, waiting on the port's interprocess
    mutex) in a receive thread holding the participant's send lock, which the command's write
    waits for. Every process on the host stalled at once for 60-350 ms, a few seconds after the
    start; the sims zeroed the torque after command_timeout (as specified), an arm fell, and the
    divergence guard tripped when the trajectory began. Namespacing does not depend on the mode.
    """
    session = Session(tmp_path)
    probe = session.probe
    states: dict[str, list[JointState]] = {"left": [], "right": []}
    pubs = {}
    for ns in states:
        # depth 1: the probe wants the latest state; two lockstep loops outrun a Python reader
        probe.node.create_subscription(JointState, f"/{ns}/joint_states", states[ns].append, 1)
        pubs[ns] = probe.node.create_publisher(JointTrajectory,
                                               f"/{ns}/motion_controller/joint_trajectory", 10)
    procs = [session.start(name, "--ros-args", "--params-file", str(IIWA), "-r", f"__ns:=/{ns}",
                           "-p", "publish_clock:=false")
             for ns in states for name in ("sim", "controller")]
    goals = {"left": Q0 + 0.2, "right": Q0 - 0.2}
    with session:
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


def test_remapped_topics_carry_the_loop(tmp_path):
    """-r joint_states:=/arm/states and -r effort_controller/commands:=/arm/torque on both
    nodes: the lockstep loop runs on the new names only (sim time advances only when the
    controller answers)."""
    with Session(tmp_path) as session:
        probe = session.probe
        seen: dict[str, list] = {"/arm/states": [], "/joint_states": [], "/arm/torque": []}
        for topic in ("/arm/states", "/joint_states"):
            probe.node.create_subscription(JointState, topic, seen[topic].append, 100)
        probe.node.create_subscription(Float64MultiArray, "/arm/torque",
                                       seen["/arm/torque"].append, 100)
        remap = ["-r", "joint_states:=/arm/states",
                 "-r", "effort_controller/commands:=/arm/torque"]
        for name in ("sim", "controller"):
            session.start(name, "--ros-args", "--params-file", str(IIWA), *remap)
        probe.wait_for(lambda: seen["/arm/states"] and stamp(seen["/arm/states"][-1]) > 0.5,
                       60, "the loop on the remapped topics")
        probe.wait_for(lambda: len(seen["/arm/torque"]) > 10, 10, "commands on /arm/torque")
        assert not seen["/joint_states"]


@pytest.mark.parametrize("exe", [["sim"], ["controller"], ["record", "-o", "unused"],
                                 ["param", "get", "/motion_controller", "controller"],
                                 ["-m", "sim_bridge.node"],
                                 ["-m", "motion_control.ros.controller_node"],
                                 ["-m", "motion_control.cli.sim_and_controller"]])
def test_a_command_line_rcl_refuses_is_one_clear_line_and_exit_2(exe, tmp_path):
    """A -p value that is not YAML (a URDF's text pasted on the command line): rcl refuses it;
    each program says so in one line naming the parameter and what to do, exits 2, no
    traceback, and leaves nothing behind (no bag folder). Started as ``python -m`` (the
    module's own entry) too."""
    cmd = [str(BIN / "python"), *exe] if exe[0] == "-m" else [str(BIN / exe[0]), *exe[1:]]
    r = subprocess.run([*cmd, "--ros-args", "-p",
                        "robot_description:=a: b: c"], cwd=tmp_path,
                       env=ros_env(fresh_domain()), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "the --ros-args were refused" in r.stderr and "robot_description" in r.stderr
    assert "--params-file" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not any(tmp_path.iterdir())
