"""Record the golden bags of test/data/ from real sim + controller runs (lockstep, iiwa).

  source scripts/env.sh && python test/data/make_golden_bags.py

Each scenario starts the recorder first (so the bag holds the controller's first state), then
the sim and the controller processes, sends a trajectory stamped in the future (so when it
arrives does not matter), optionally switches the law mid-run through SetParameters, and stops
after a little under a second of sim time. The recorder runs on a SingleThreadedExecutor so it
keeps each message's publish time: that orders a law switch against the controller's own
~/reference messages exactly, which the replay test relies on.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.ros.messages import stamp_to_sec

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
PARAMS = ROOT / "test" / "data" / "iiwa_explicit_gains.yaml"
TOPICS = ["/joint_states", "/effort_controller/commands", "/motion_controller/reference",
          "/motion_controller/joint_trajectory", "/parameter_events"]
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)
JOINTS = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]

SCENARIOS = {
    # name: (controller args, sim args, switch (sim time, law) or None)
    "inverse_dynamics": (["-p", "controller:=inverse_dynamics"], [], None),
    "pid_then_pd_plus": (["-p", "controller:=pid"], [], (0.35, "pd_plus")),
    "pid_inverse_dynamics_disturbed": (["-p", "controller:=pid_inverse_dynamics"],
                                       ["-p", "disturbance:=[2.0, 2.0, 1.0, 1.0, 0.1, 0.1, 0.01]"],
                                       None),
}
DURATION = 0.6  # s of sim time


def record(name: str, ctl_args: list[str], sim_args: list[str], switch) -> Path:
    import rclpy
    from builtin_interfaces.msg import Duration, Time
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from motion_control.bag.writer import BagWriter
    from motion_control.cli.record import Recorder
    from motion_control.core.model import RobotModel

    out = HERE / name
    if out.exists():
        shutil.rmtree(out)
    domain = random.randrange(100, 200)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    limit = RobotModel.from_builtin("iiwa").effort_limit
    writer = BagWriter(out, custom_data={
        "robot": "iiwa", "params_file": "test/data/iiwa_explicit_gains.yaml",
        "controller_args": " ".join(ctl_args), "controller": ctl_args[-1].split(":=")[1],
        "effort_limit": ",".join(f"{x:g}" for x in limit)})
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("golden_recorder", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    # the recorder's own node, never spun: Recorder.take() takes from its subscriptions
    rec = Recorder(rclpy.create_node("golden_bag", context=ctx), writer, TOPICS)
    rec.discover()
    last = {"t": -1.0}

    def on_state(msg):
        last["t"] = stamp_to_sec(msg.header.stamp)

    node.create_subscription(JointState, "/joint_states", on_state, 100)
    traj_pub = node.create_publisher(JointTrajectory, "/motion_controller/joint_trajectory", 10)
    client = node.create_client(SetParameters, "/motion_controller/set_parameters")
    def start(mod, args):
        return subprocess.Popen([sys.executable, "-m", mod, "--ros-args", "--params-file",
                                 str(PARAMS), *args], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)

    def spin_until(pred, timeout, what):
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise TimeoutError(what)
            ex.spin_once(timeout_sec=0.01)
            rec.discover()
            rec.take()

    procs = [start("motion_control.ros.controller_node", ctl_args)]
    try:
        # The controller first; once the recorder hears its publishers, the sim, which does
        # not step until the controller and both of our readers listen to /joint_states: so
        # the bag holds every state and every command from the first one.
        spin_until(lambda: all(rec.subs[t].get_publisher_count() > 0 for t in (
            "/motion_controller/reference", "/effort_controller/commands")), 60,
            "the controller's publishers")
        procs.append(start("sim_bridge.node", [*sim_args, "-p", "wait_for_subscribers:=3"]))
        spin_until(lambda: rec.counts.get("/motion_controller/reference", 0) > 5, 60,
                   "the loop to run")
        spin_until(lambda: traj_pub.get_subscription_count() > 0, 10, "trajectory subscriber")
        t_start = last["t"] + 0.1
        sec = int(t_start)
        msg = JointTrajectory(joint_names=JOINTS)
        msg.header.stamp = Time(sec=sec, nanosec=int(round((t_start - sec) * 1e9)))
        for k, dq in enumerate(([0.2, -0.1, 0.2, 0.2, -0.2, 0.2, 0.3],
                                [0.3, 0.1, -0.1, 0.3, 0.1, -0.2, 0.5]), start=1):
            msg.points.append(JointTrajectoryPoint(
                positions=(Q0 + dq).tolist(), time_from_start=Duration(sec=0,
                                                                      nanosec=k * 300_000_000)))
        traj_pub.publish(msg)
        if switch:
            spin_until(lambda: last["t"] >= switch[0], 60, "the switch time")
            req = SetParameters.Request(parameters=[Parameter(
                name="controller", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                        string_value=switch[1]))])
            future = client.call_async(req)
            spin_until(future.done, 10, "the switch")
            assert future.result().results[0].successful, future.result()
        spin_until(lambda: last["t"] >= DURATION, 120, "the end")
    finally:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            p.wait(10)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # drain what is still queued
            ex.spin_once(timeout_sec=0.02)
        rec.take()
        writer.close()
        rec.node.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    print(f"{name}: {writer.message_count} messages, "
          f"{(out / writer.file_name).stat().st_size / 1024:.0f} KiB, {rec.progress()}")
    return out


def main() -> None:
    for name, (ctl, sim, switch) in SCENARIOS.items():
        record(name, ctl, sim, switch)


if __name__ == "__main__":
    main()
