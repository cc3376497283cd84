"""Realtime at 1 kHz, sim and controller, 3 runs of 10 s: missed periods and the p99
state→command latency as the sim measures them (its /diagnostics), for two processes and
for one process (sim_and_controller), each with its bare ping-pong round trip as the baseline.

Run: python bench/bench_realtime.py [--seconds 10] [--runs 3]
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from bench_ros_loop import env, pingpong
from diagnostic_msgs.msg import DiagnosticArray

from motion_control.core.robots import config_dir


def one_run(seconds: float, single: bool) -> dict[str, float]:
    import subprocess

    e = env()
    args = ["--ros-args", "--params-file", str(config_dir() / "iiwa.yaml"),
            "-p", "mode:=realtime"]
    mods = ["motion_control.cli.sim_and_controller"] if single else ["sim_bridge.node",
                                                                      "motion_control.ros.controller_node"]
    procs = [subprocess.Popen([sys.executable, "-m", m, *args], env=e,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for m in mods]
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=int(e["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("bench_rt", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    sim: list[dict[str, str]] = []

    def on_diag(m):
        for st in m.status:
            if "sim_bridge:" in st.name:
                sim.append({kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    try:
        end = time.monotonic() + 60
        while (not sim or float(sim[-1]["sim_time"]) < 2.0) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        first = sim[-1]
        end = time.monotonic() + seconds + 5
        while float(sim[-1]["sim_time"]) < float(first["sim_time"]) + seconds and \
                time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        last = sim[-1]
        steps = int(last["steps"]) - int(first["steps"])
        missed = int(last["missed_periods"]) - int(first["missed_periods"])
        late = int(last["late_steps"]) - int(first["late_steps"])
        return {"missed_pct": 100 * (missed + late) / max(steps, 1),
                "p99_us": float(last["latency_us_p99"]),
                "median_us": float(last["latency_us_median"])}
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    _, rtt = pingpong(3.0, "events")
    print(f"bare two-process ping-pong (events executor): median round trip {rtt:.0f} µs")
    for single in (False, True):
        label = "one process (sim_and_controller)" if single else "two processes"
        for k in range(args.runs):
            r = one_run(args.seconds, single)
            print(f"  {label:34s} run {k + 1}: missed {r['missed_pct']:.2f} % of periods, "
                  f"state->command latency median {r['median_us']:.0f} µs "
                  f"({r['median_us'] / rtt:.2f} of ping-pong), p99 {r['p99_us']:.0f} µs")


if __name__ == "__main__":
    main()
