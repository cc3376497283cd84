"""The per-step cost of FollowJointTrajectory: the lockstep loop rate (sim + controller, two
processes, iiwa, inverse_dynamics) while a goal is active, as a ratio to the rate while the
same trajectory runs from ~/joint_trajectory, in one run, phases interleaved (topic, goal,
goal, topic, ...: a drift of the machine's speed cancels). The goal has a path tolerance on
every joint (the check runs at every state) and sends feedback at the default
action_monitor_rate. It also reports each phase's CPU use of the controller process.

Run: python bench/bench_follow.py [--seconds 5] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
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
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--no-path-tolerance", action="store_true",
                    help="goals without path tolerances (no per-state check)")
    ap.add_argument("--node-args", nargs=argparse.REMAINDER, default=[],
                    help="extra --ros-args for both nodes, e.g. -p action_monitor_rate:=1.0")
    args = ap.parse_args()
    e = env()
    procs = start_nodes(["sim_bridge.node", "motion_control.ros.controller_node"],
                        ["--params-file", str(config_dir() / "iiwa.yaml"), *args.node_args], e)
    seen: list[tuple[float, int]] = []
    timing: list[tuple[float, float]] = []  # the controller's compute and publish medians

    def on_diag(m):
        for st in m.status:
            if "motion_controller:" in st.name:
                values = {kv.key: kv.value for kv in st.values}
                seen.append((time.monotonic(), int(values.get("states", "0"))))
                timing.append((float(values.get("compute_us_median", "nan")),
                               float(values.get("publish_us_median", "nan"))))

    def spin(ex, pred, timeout, what):
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise SystemExit(f"timed out waiting for {what}")
            ex.spin_once(timeout_sec=0.05)

    def cpu_seconds() -> float:  # the controller process's user + system time
        fields = Path(f"/proc/{procs[1].pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def rate(ex) -> float:
        k = len(seen)
        c0, w0, p0 = cpu_seconds(), time.monotonic(), time.process_time()
        spin(ex, lambda: len(seen) >= k + int(args.seconds) + 1, args.seconds + 10,
             "diagnostics")
        (t0, s0), (t1, s1) = seen[k], seen[-1]
        cpu.append((cpu_seconds() - c0) / (time.monotonic() - w0))
        per_state.append(timing[-1])
        probe_cpu.append((time.process_time() - p0) / (time.monotonic() - w0))
        return (s1 - s0) / (t1 - t0)

    rates: dict[str, list[float]] = {"topic": [], "goal": []}
    cpus: dict[str, list[float]] = {"topic": [], "goal": []}
    cpu: list[float] = []
    probe_cpu: list[float] = []
    per_state: list[tuple[float, float]] = []  # per phase, in phase order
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
            def topic_phase(sign: float) -> None:
                pub.publish(trajectory(sign, long))
                rates["topic"].append(rate(ex))
                cpus["topic"].append(cpu[-1])

            def goal_phase(sign: float) -> None:
                goal = FollowJointTrajectory.Goal(
                    trajectory=trajectory(sign, long),
                    path_tolerance=[] if args.no_path_tolerance else
                    [JointTolerance(name=j, position=1.0) for j in JOINTS])
                fut = client.send_goal_async(goal, feedback_callback=lambda f: None)
                spin(ex, fut.done, 10, "the goal response")
                handle = fut.result()
                rates["goal"].append(rate(ex))
                cpus["goal"].append(cpu[-1])
                cancel = handle.cancel_goal_async()
                spin(ex, cancel.done, 10, "the cancel")

            for r in range(args.rounds):  # ABBA: topic, goal, goal, topic, ... (drift cancels)
                first, second = (topic_phase, goal_phase) if r % 2 == 0 else \
                    (goal_phase, topic_phase)
                first(1.0)
                second(-1.0)
    finally:
        terminate(list(reversed(procs)), signal.SIGINT, 20)
    topic, goal = np.array(rates["topic"]), np.array(rates["goal"])
    print(f"lockstep loop, {args.rounds} × {args.seconds:.0f} s per phase, interleaved")
    print(f"  topic trajectory running: {np.round(topic).astype(int).tolist()} it/s "
          f"(median {np.median(topic):.0f})")
    what = "no path tolerance" if args.no_path_tolerance else "path tolerance on 7 joints"
    print(f"  FollowJointTrajectory goal active ({what}): "
          f"{np.round(goal).astype(int).tolist()} it/s (median {np.median(goal):.0f})")
    print(f"  ratio goal / topic: {np.median(goal) / np.median(topic):.3f} (medians)")
    print(f"  controller CPU (cores): topic {np.round(cpus['topic'], 2).tolist()}, goal "
          f"{np.round(cpus['goal'], 2).tolist()}; this probe's, in phase order: "
          f"{np.round(probe_cpu, 2).tolist()}")
    print(f"  controller per state, (compute, publish) medians µs, in phase order: {per_state}")


if __name__ == "__main__":
    main()
