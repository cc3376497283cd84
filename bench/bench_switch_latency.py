"""How long a law switch holds the controller's answers, seen from the plant: this script plays
a realtime plant without physics (a JointState at absolute 1 ms deadlines, iiwa at home, on
the executor's own thread as the realtime sim does) against a controller process, and times
every answer (state published -> its command received, matched by the answer's label).

Phases alternate in one run: quiet, then one switch every 0.5 s (six joint laws in turn), then
the same requests every 0.5 s to another node (``bench_other``, a process of its own that
only stores the parameter), ... The switches come from a process of their own, as
``ros2 param set``'s do (a plant that also sent them would be late for its own deadlines while
it handles the answer). For each request, the 50 ms from it: the longest answer and the
periods missed (an answer not back by the next deadline); for the quiet phases, the same over
50 ms windows every 0.5 s. A switch that holds the loop thread for k periods shows as k missed
periods in every switch window; the noise of the machine shows in the quiet windows, and what
a request costs the plant and controller on a 2-core machine without the controller doing
anything (the requesting process's own CPU) shows in the other node's windows: the baseline
of a switch's cost, measured in the same run.

Run: python bench/bench_switch_latency.py [--rounds 3] [--seconds 4]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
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
    ap.add_argument("--switch-at", default="", help=argparse.SUPPRESS)  # the switcher process
    ap.add_argument("--other-at", default="", help=argparse.SUPPRESS)
    ap.add_argument("--other", action="store_true", help=argparse.SUPPRESS)  # bench_other
    args = ap.parse_args()
    if args.other:
        return other_node()
    if args.switch_at:
        return switcher([float(t) for t in args.switch_at.split(",")],
                        [float(t) for t in args.other_at.split(",")])
    e = env()
    procs = start_nodes([args.controller],
                        ["--params-file", str(config_dir() / "iiwa.yaml")], e)
    procs.append(subprocess.Popen([sys.executable, __file__, "--other"], env=e))
    # the schedule, in wall-clock time (time.time(), shared by the processes): phases start
    # after the plant's warm-up; a mark every 0.5 s, a request at each mark of a switching
    # phase (to the controller) and of an other phase (to bench_other)
    begin = time.time() + START
    quiet_marks, switch_marks, other_marks = [], [], []
    marks = 0.25 + 0.5 * np.arange(int(args.seconds / 0.5))
    for r in range(args.rounds):
        t0 = begin + 3 * r * args.seconds
        quiet_marks += list(t0 + marks)
        switch_marks += list(t0 + args.seconds + marks)
        other_marks += list(t0 + 2 * args.seconds + marks)
    sw = subprocess.Popen([sys.executable, __file__,
                           "--switch-at", ",".join(f"{t:.6f}" for t in switch_marks),
                           "--other-at", ",".join(f"{t:.6f}" for t in other_marks)], env=e,
                          stdout=subprocess.PIPE, text=True)
    try:
        with probe(e, "bench_plant") as (node, ex):
            answers = plant(node, ex, begin + 3 * args.rounds * args.seconds + 0.3)
        verdicts = json.loads(sw.communicate(timeout=60)[0])
    finally:
        if sw.poll() is None:
            sw.kill()
        terminate(procs)
    quiet = windows(answers, quiet_marks)
    busy = windows(answers, [t for t, _, to in verdicts if to == "controller"])
    other = windows(answers, [t for t, _, to in verdicts if to == "other"])
    for name, wins in (("quiet windows", quiet), ("switch windows", busy),
                       ("other node's windows", other)):
        longest = np.array([w[0] for w in wins]) * 1e3
        missed = np.array([w[1] for w in wins])
        print(f"{name} ({len(wins)}): longest answer median {np.median(longest):.2f} ms, "
              f"p90 {np.percentile(longest, 90):.2f} ms, max {longest.max():.2f} ms; missed "
              f"periods per window mean {missed.mean():.2f}, max {missed.max()}")
    for to in ("controller", "other"):
        took = [b - a for a, b, t in verdicts if t == to]
        print(f"verdicts of the {to} (request -> answer, another process): median "
              f"{np.median(took) * 1e3:.1f} ms, max {max(took) * 1e3:.1f} ms")
    q = np.mean([w[1] for w in quiet])
    extra, extra_other = (np.mean([w[1] for w in busy]) - q, np.mean([w[1] for w in other]) - q)
    print(f"extra missed periods per switch: {extra:.2f}; per request to the other node: "
          f"{extra_other:.2f}; the switch beyond that: {extra - extra_other:.2f}")


#: s from the start to the first phase: discovery and the plant's warm-up
START = 5.0


def switcher(times: list[float], other_times: list[float]) -> None:
    """The switches, from a process of their own (as ``ros2 param set`` is): a request at each
    wall-clock time, to the controller at ``times`` and to bench_other at ``other_times``,
    waiting for its answer; prints [[sent, answered, "controller" or "other"], ...] as JSON."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node("bench_switcher")
    clients = {to: node.create_client(SetParameters, f"/{name}/set_parameters")
               for to, name in (("controller", "motion_controller"), ("other", "bench_other"))}
    for c in clients.values():
        c.wait_for_service(timeout_sec=30)
    out = []
    plan = sorted([(t, "controller") for t in times] + [(t, "other") for t in other_times])
    for k, (t, to) in enumerate(plan):
        time.sleep(max(0.0, t - time.time()))
        sent = time.time()
        fut = clients[to].call_async(request(LAWS[k % len(LAWS)]))
        rclpy.spin_until_future_complete(node, fut, timeout_sec=10)
        out.append([sent, time.time(), to])
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()


def other_node() -> None:
    """bench_other: a node with a ``controller`` parameter and nothing else, until stopped."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init()
    node = rclpy.create_node("bench_other")
    node.declare_parameter("controller", "inverse_dynamics")
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def plant(node, ex, until: float) -> list[tuple[float, float]]:
    """Step the plant until the wall-clock time ``until``: [(state sent, wall clock; its
    answer's latency, s or inf)] of every state."""
    pub = node.create_publisher(JointState, "/joint_states", 10)
    sent: dict[int, tuple[float, float]] = {}  # stamp ns -> (perf_counter, wall) sent
    latency: dict[int, float] = {}

    def on_command(m: Float64MultiArray) -> None:
        label = m.layout.dim[0].label if m.layout.dim else ""
        if label.startswith("answers "):
            ns = int(label.split()[1])
            if ns in sent and ns not in latency:
                latency[ns] = time.perf_counter() - sent[ns][0]

    node.create_subscription(Float64MultiArray, "/effort_controller/commands", on_command, 10)
    end = time.monotonic() + 60
    while not pub.get_subscription_count() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    msg = JointState(name=NAMES, position=Q0, velocity=[0.0] * 7)
    k = 0
    deadline = time.perf_counter()
    while time.time() < until:
        now = time.perf_counter()
        if now >= deadline:
            k += 1
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000,
                                                                    1_000_000_000)
            sent[k * 1_000_000] = (time.perf_counter(), time.time())
            pub.publish(msg)
            deadline += PERIOD
            if deadline < now:  # far behind: start again from now
                deadline = now + PERIOD
        ex.spin_once(timeout_sec=max(0.0, deadline - time.perf_counter()))
    end = time.monotonic() + 0.2
    while time.monotonic() < end:  # the last answers in
        ex.spin_once(timeout_sec=0.01)
    return [(w, latency.get(ns, np.inf)) for ns, (_, w) in sorted(sent.items())]


def windows(answers: list[tuple[float, float]], marks: list[float]) -> list[tuple[float, int]]:
    """For each wall-clock mark, over the states sent in the WINDOW s from it: (the longest
    answer s, the periods missed)."""
    walls = np.array([w for w, _ in answers])
    lat = np.array([x for _, x in answers])
    out = []
    for m in marks:
        sel = lat[(walls >= m) & (walls < m + WINDOW)]
        out.append((float(sel.max()) if sel.size else np.inf, int((sel > PERIOD).sum())))
    return out


if __name__ == "__main__":
    main()
