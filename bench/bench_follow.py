"""The per-step cost of FollowJointTrajectory: the lockstep loop rate (sim + controller, two
processes, iiwa, inverse_dynamics) while a goal is active, as a ratio to the rate while the
same trajectory runs from ~/joint_trajectory, in one run, phases interleaved (topic, goal,
topic, goal, ...). The goal has a path tolerance on every joint (the check runs at every
state) and sends feedback at the default action_monitor_rate.

Run: python bench/bench_follow.py [--seconds 5] [--rounds 3]
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.action import ActionClient
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_ros_loop import env, probe, start_nodes, terminate  # noqa: E402

from motion_control.core.robots import BUILTIN_ROBOTS, config_dir  # noqa: E402

JOINTS = list(BUILTIN_ROBOTS["iiwa"].joints)
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)


def trajectory(sign: float, seconds: float) -> JointTrajectory:
    """From where the arm is to Q0 ± 0.2 rad, slowly: it is still moving when measured."""
    return JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(
        positions=(Q0 + sign * 0.2).tolist(), time_from_start=Duration(sec=int(seconds)))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    e = env()
    procs = start_nodes(["sim_bridge.node", "motion_control.ros.controller_node"],
                        ["--params-file", str(config_dir() / "iiwa.yaml")], e)
    seen: list[tuple[float, int]] = []

    def on_diag(m):
        for st in m.status:
            if "motion_controller:" in st.name:
                values = {kv.key: kv.value for kv in st.values}
                seen.append((time.monotonic(), int(values.get("states", "0"))))

    def spin(ex, pred, timeout, what):
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise SystemExit(f"timed out waiting for {what}")
            ex.spin_once(timeout_sec=0.05)

    def rate(ex) -> float:
        k = len(seen)
        spin(ex, lambda: len(seen) >= k + int(args.seconds) + 1, args.seconds + 10,
             "diagnostics")
        (t0, s0), (t1, s1) = seen[k], seen[-1]
        return (s1 - s0) / (t1 - t0)

    rates: dict[str, list[float]] = {"topic": [], "goal": []}
    try:
        with probe(e, "bench_follow") as (node, ex):
            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
            pub = node.create_publisher(JointTrajectory, "/motion_controller/joint_trajectory",
                                        10)
            client = ActionClient(node, FollowJointTrajectory,
                                  "/motion_controller/follow_joint_trajectory")
            spin(ex, lambda: client.server_is_ready() and pub.get_subscription_count() > 0
                 and seen and seen[-1][1] > 1000, 60, "the loop")
            long = 3 * args.seconds + 5  # every phase measures a moving arm
            for r in range(args.rounds):
                sign = 1.0 if r % 2 == 0 else -1.0
                pub.publish(trajectory(sign, long))
                rates["topic"].append(rate(ex))
                goal = FollowJointTrajectory.Goal(
                    trajectory=trajectory(-sign, long),
                    path_tolerance=[JointTolerance(name=j, position=1.0) for j in JOINTS])
                fut = client.send_goal_async(goal, feedback_callback=lambda f: None)
                spin(ex, fut.done, 10, "the goal response")
                handle = fut.result()
                rates["goal"].append(rate(ex))
                cancel = handle.cancel_goal_async()
                spin(ex, cancel.done, 10, "the cancel")
    finally:
        terminate(list(reversed(procs)), signal.SIGINT, 20)
    topic, goal = np.array(rates["topic"]), np.array(rates["goal"])
    print(f"lockstep loop, {args.rounds} × {args.seconds:.0f} s per phase, interleaved")
    print(f"  topic trajectory running: {np.round(topic).astype(int).tolist()} it/s "
          f"(median {np.median(topic):.0f})")
    print(f"  FollowJointTrajectory goal active (path tolerance on 7 joints, feedback 20 Hz): "
          f"{np.round(goal).astype(int).tolist()} it/s (median {np.median(goal):.0f})")
    print(f"  ratio goal / topic: {np.median(goal) / np.median(topic):.3f} "
          f"(per round: {np.round(goal / topic, 3).tolist()})")


if __name__ == "__main__":
    main()
