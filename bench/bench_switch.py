"""Law switches in the realtime loop (two processes, iiwa, 1 kHz): the sim's missed periods
in seconds with a switch every 0.5 s against seconds without any, interleaved in the same run,
and the longest period between two states the controller saw (its period_us_max) in each.

A switch is handed from the controller's parameter thread to its loop thread, which validates,
builds and checks the new law one step per state in the slack after the command
(parameter_change_ms_max: the longest one step held the loop thread).
Run: python bench/bench_switch.py [--rounds 4] [--seconds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_ros_loop import env, probe, start_nodes, terminate
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from motion_control.core.robots import config_dir

LAWS = ["pd_plus", "inverse_dynamics", "pd_gravity", "pid_inverse_dynamics", "pd_feedforward",
        "approximate_inverse_dynamics"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=4, help="pairs of (quiet, switching) phases")
    ap.add_argument("--seconds", type=float, default=5.0, help="length of each phase")
    args = ap.parse_args()
    e = env()
    procs = start_nodes(["sim_bridge.node", "motion_control.ros.controller_node"],
                        ["--params-file", str(config_dir() / "iiwa.yaml"), "-p", "mode:=realtime"],
                        e)
    try:
        with probe(e, "bench_switch") as (node, ex):
            measure(node, ex, args.rounds, args.seconds)
    finally:
        terminate(procs)


def measure(node, ex, rounds: int, seconds: float) -> None:
    """The interleaved phases, printed."""
    diag: dict[str, dict[str, str]] = {}

    def on_diag(m):
        for st in m.status:
            diag["sim" if "sim_bridge" in st.name else "ctl"] = {kv.key: kv.value
                                                                  for kv in st.values}

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    client = node.create_client(SetParameters, "/motion_controller/set_parameters")

    def spin(duration: float) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)

    def missed() -> int:
        d = diag["sim"]
        return int(d["missed_periods"]) + int(d["late_steps"])

    def switch(law: str) -> None:
        req = SetParameters.Request(parameters=[Parameter(name="controller", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=law))])
        fut = client.call_async(req)
        end = time.monotonic() + 10
        while not fut.done() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)

    end = time.monotonic() + 60
    while not ("sim" in diag and "ctl" in diag and client.service_is_ready()) and \
            time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    spin(3.0)
    quiet, busy, gaps_q, gaps_b, k = [], [], [], [], 0
    for _ in range(rounds):
        spin(1.1)  # a fresh diagnostics sample: the phase starts there
        m0 = missed()
        spin(seconds)
        spin(1.1)
        quiet.append((missed() - m0) / (seconds + 1.1))
        gaps_q.append(float(diag["ctl"]["period_us_max"]))
        m0 = missed()
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            switch(LAWS[k % len(LAWS)])
            k += 1
            spin(0.5)
        spin(1.1)
        busy.append((missed() - m0) / (seconds + 1.1))
        gaps_b.append(float(diag["ctl"]["period_us_max"]))
    per_switch = (np.mean(busy) - np.mean(quiet)) * (seconds + 1.1) / (seconds / 0.5)
    print(f"{k} switches; missed periods per second without switches "
          f"{np.round(quiet, 1).tolist()}, with a switch every 0.5 s "
          f"{np.round(busy, 1).tolist()}: {per_switch:.2f} extra missed periods per switch")
    print(f"longest period between states the controller saw, µs: quiet phases "
          f"{np.round(gaps_q).tolist()}, switching phases {np.round(gaps_b).tolist()}; "
          f"one step of a parameter change held the loop thread at most "
          f"{diag['ctl']['parameter_change_ms_max']} ms")


if __name__ == "__main__":
    main()
