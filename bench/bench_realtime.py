"""Realtime at 1 kHz, sim and controller (iiwa, the params file's law): missed periods and the
state→command latency as the sim measures them (its /diagnostics), in two processes and in one
(sim_and_controller), each run beside the bare loop of the same shape (bench/bare_realtime.py:
pybullet stepping at deadlines on the executor thread, a pin.rnea reply from a subscription
callback), run right before it, and reported as ratios to it.

Run: python bench/bench_realtime.py [--seconds 30] [--runs 3] [--node-args -p NAME:=VALUE ...]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from bench_ros_loop import env, probe, start_nodes, terminate
from diagnostic_msgs.msg import DiagnosticArray

from motion_control.core.robots import config_dir

HERE = Path(__file__).resolve().parent


def bare_run(seconds: float, single: bool) -> dict[str, float]:
    """The bare loop: missed % and latency median / p99 (µs)."""
    e = env()
    ctrl = None if single else subprocess.Popen(
        [sys.executable, str(HERE / "bare_realtime.py"), "ctrl", "--seconds", str(seconds)],
        env=e, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ctrl_cpu = 0.0
    try:
        out = subprocess.run([sys.executable, str(HERE / "bare_realtime.py"),
                              "both" if single else "sim", "--seconds", str(seconds)], env=e,
                             capture_output=True, text=True, timeout=seconds + 90,
                             check=True).stdout.split()
    finally:
        if ctrl is not None:
            ctrl.terminate()
            ctrl_cpu = float(ctrl.communicate(timeout=10)[0].split()[-1])
    steps, missed, median, p99 = int(out[0]), int(out[1]), float(out[2]), float(out[3])
    return {"missed_pct": 100 * missed / max(steps, 1), "median_us": median, "p99_us": p99,
            "cpu_us": float(out[4]) + ctrl_cpu}


def cpu_seconds(pids: list[int]) -> float:
    """utime + stime of the processes (s), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for pid in pids:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])
    return total / tick


def one_run(seconds: float, single: bool, extra: list[str]) -> dict[str, float]:
    """Ours: missed % (missed + late periods) and latency median / p99 (µs) over the run."""
    e = env()
    mods = ["motion_control.cli.sim_and_controller"] if single else ["sim_bridge.node",
                                                                      "motion_control.ros.controller_node"]
    procs = start_nodes(mods, ["--params-file", str(config_dir() / "iiwa.yaml"),
                               "-p", "mode:=realtime", *extra], e)
    sim: list[dict[str, str]] = []

    def on_diag(m):
        for st in m.status:
            if "sim_bridge:" in st.name:
                sim.append({kv.key: kv.value for kv in st.values})

    try:
        with probe(e, "bench_rt") as (node, ex):
            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
            end = time.monotonic() + 60
            while (not sim or float(sim[-1]["sim_time"]) < 2.0) and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.1)
            first = sim[-1]
            cpu0 = cpu_seconds([p.pid for p in procs])
            end = time.monotonic() + seconds + 5
            while float(sim[-1]["sim_time"]) < float(first["sim_time"]) + seconds and \
                    time.monotonic() < end:
                ex.spin_once(timeout_sec=0.1)
            last = sim[-1]
            cpu1 = cpu_seconds([p.pid for p in procs])
    finally:
        terminate(procs)
    steps = int(last["steps"]) - int(first["steps"])
    missed = int(last["missed_periods"]) - int(first["missed_periods"])
    late = int(last["late_steps"]) - int(first["late_steps"])
    return {"missed_pct": 100 * (missed + late) / max(steps, 1),
            "p99_us": float(last["latency_us_p99"]),
            "median_us": float(last["latency_us_median"]),
            "cpu_us": (cpu1 - cpu0) / max(steps, 1) * 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--layout", choices=["both", "two", "one"], default="both")
    ap.add_argument("--node-args", nargs=argparse.REMAINDER, default=[],
                    help="extra --ros-args for our nodes, e.g. -p realtime_priority:=50")
    args = ap.parse_args()
    layouts = {"both": (False, True), "two": (False,), "one": (True,)}[args.layout]
    print(f"{args.runs} x {args.seconds:.0f} s per layout; bare loop first in each run")
    for single in layouts:
        label = "one process (sim_and_controller)" if single else "two processes"
        print(label)
        ratios = []
        for k in range(args.runs):
            b = bare_run(args.seconds, single)
            r = one_run(args.seconds, single, args.node_args)
            ratios.append((r["missed_pct"] / max(b["missed_pct"], 1e-9),
                           r["p99_us"] / b["p99_us"], r["cpu_us"] / b["cpu_us"]))
            print(f"  run {k + 1}: missed {r['missed_pct']:.2f} % (bare {b['missed_pct']:.2f} %"
                  f" = {ratios[-1][0]:.2f} x), latency median {r['median_us']:.0f} µs (bare "
                  f"{b['median_us']:.0f}), p99 {r['p99_us']:.0f} µs (bare {b['p99_us']:.0f} = "
                  f"{ratios[-1][1]:.2f} x), CPU per step {r['cpu_us']:.0f} µs (bare "
                  f"{b['cpu_us']:.0f} = {ratios[-1][2]:.2f} x)")
        m, p, c = (float(np.median([x[i] for x in ratios])) for i in (0, 1, 2))
        print(f"  median ratio to bare: missed {m:.2f} x, p99 {p:.2f} x, CPU per step {c:.2f} x")


if __name__ == "__main__":
    main()
