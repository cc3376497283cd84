"""How long a law switch holds the controller's answers, seen from the plant: this script plays
a realtime plant without physics (a JointState at absolute 1 ms deadlines, iiwa at home, on
the executor's own thread as the realtime sim does) against a controller process, and times
every answer (state published -> its command received, matched by the answer's label).

Phases alternate in one run: quiet, then one switch every 0.5 s (six joint laws in turn), ...
For each switch, the 50 ms from its request: the longest answer and the periods missed (an
answer not back by the next deadline); for the quiet phases, the same over 50 ms windows every
0.5 s. A switch that holds the loop thread for k periods shows as k missed periods in every
switch window; the noise of the machine shows in the quiet windows as well.

Run: python bench/bench_switch_latency.py [--rounds 3] [--seconds 4]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_ros_loop import env, probe, start_nodes, terminate
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.core.robots import BUILTIN_ROBOTS, config_dir

PERIOD = 1e-3
WINDOW = 0.05  # s after a switch request (or a quiet mark) whose answers are judged
LAWS = ["pd_plus", "inverse_dynamics", "pd_gravity", "pid_inverse_dynamics", "pd_feedforward",
        "approximate_inverse_dynamics"]
NAMES = list(BUILTIN_ROBOTS["iiwa"].joints)
Q0 = list(BUILTIN_ROBOTS["iiwa"].home)


def request(law: str) -> SetParameters.Request:
    return SetParameters.Request(parameters=[Parameter(name="controller", value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value=law))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=3, help="pairs of (quiet, switching) phases")
    ap.add_argument("--seconds", type=float, default=4.0, help="length of each phase")
    ap.add_argument("--controller", default="motion_control.ros.controller_node",
                    help="the module run as the controller (python -m)")
    args = ap.parse_args()
    e = env()
    procs = start_nodes([args.controller],
                        ["--params-file", str(config_dir() / "iiwa.yaml")], e)
    try:
        with probe(e, "bench_plant") as (node, ex):
            quiet, busy, verdicts = measure(node, ex, args.rounds, args.seconds)
    finally:
        terminate(procs)
    for name, wins in (("quiet windows", quiet), ("switch windows", busy)):
        longest = np.array([w[0] for w in wins]) * 1e3
        missed = np.array([w[1] for w in wins])
        print(f"{name} ({len(wins)}): longest answer median {np.median(longest):.2f} ms, "
              f"p90 {np.percentile(longest, 90):.2f} ms, max {longest.max():.2f} ms; missed "
              f"periods per window mean {missed.mean():.2f}, max {missed.max()}")
    print(f"switch verdicts (request -> answer): median {np.median(verdicts) * 1e3:.1f} ms, "
          f"max {max(verdicts) * 1e3:.1f} ms")
    extra = np.mean([w[1] for w in busy]) - np.mean([w[1] for w in quiet])
    print(f"extra missed periods per switch: {extra:.2f}")


def measure(node, ex, rounds: int, seconds: float):
    """(quiet windows, switch windows, verdict times): each window (longest answer s, missed
    periods)."""
    pub = node.create_publisher(JointState, "/joint_states", 10)
    sent: dict[int, float] = {}  # stamp ns -> time sent
    answered: dict[int, float] = {}  # stamp ns -> latency

    def on_command(m: Float64MultiArray) -> None:
        label = m.layout.dim[0].label if m.layout.dim else ""
        if label.startswith("answers "):
            ns = int(label.split()[1])
            if ns in sent and ns not in answered:
                answered[ns] = time.perf_counter() - sent[ns]

    node.create_subscription(Float64MultiArray, "/effort_controller/commands", on_command, 10)
    client = node.create_client(SetParameters, "/motion_controller/set_parameters")
    end = time.monotonic() + 60
    while not (pub.get_subscription_count() and client.service_is_ready()) and \
            time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    msg = JointState(name=NAMES, position=Q0, velocity=[0.0] * 7)
    k = 0
    deadline = time.perf_counter()

    def run_for(duration: float, marks: list[float], switch: bool, verdicts: list[float]):
        """Step the plant for ``duration`` s; a mark (and with ``switch``, a request) every
        0.5 s, appended to ``marks`` as the stamp ns it fell on."""
        nonlocal k, deadline
        t_end = time.perf_counter() + duration
        next_mark = time.perf_counter() + 0.25
        pending = None
        law = len(marks)
        while time.perf_counter() < t_end:
            now = time.perf_counter()
            if now >= deadline:
                k += 1
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000,
                                                                        1_000_000_000)
                sent[k * 1_000_000] = time.perf_counter()
                pub.publish(msg)
                deadline += PERIOD
                if deadline < now:  # far behind: start again from now
                    deadline = now + PERIOD
                if now >= next_mark:
                    marks.append(k * 1_000_000)
                    next_mark += 0.5
                    if switch:
                        pending = (client.call_async(request(LAWS[law % len(LAWS)])),
                                   time.perf_counter())
                        law += 1
            if pending is not None and pending[0].done():
                verdicts.append(time.perf_counter() - pending[1])
                pending = None
            ex.spin_once(timeout_sec=max(0.0, deadline - time.perf_counter()))

    def windows(marks: list[int]) -> list[tuple[float, int]]:
        out = []
        for m in marks:
            stamps = range(m, m + int(WINDOW / PERIOD) * 1_000_000, 1_000_000)
            lat = [answered.get(s, np.inf) for s in stamps]
            out.append((max(lat), sum(x > PERIOD for x in lat)))
        return out

    run_for(2.0, [], False, [])  # warm-up
    quiet_marks, busy_marks, verdicts = [], [], []
    for _ in range(rounds):
        run_for(seconds, quiet_marks, False, verdicts)
        run_for(seconds, busy_marks, True, verdicts)
    run_for(0.2, [], False, [])  # the last answers in
    return windows(quiet_marks), windows(busy_marks), verdicts


if __name__ == "__main__":
    main()
