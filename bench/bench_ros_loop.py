"""The lockstep loop over DDS (sim and controller in two processes, iiwa, inverse_dynamics)
as a ratio to the loop without ROS, to a bare two-process ping-pong and to the bare lockstep
loop (bare_realtime.py's sim and controller, stepping on each answer), all in this run; and the
controller's compute time per state from /diagnostics.

Our nodes hand Fast DDS the package's profile (config/fastdds_profile.xml) unless the
environment sets one; the bare baselines run as they are (the middleware's defaults) and, for
the ping-pong and the bare lockstep loop, a second time with the package's profile, so both
ratios are printed.

``--rounds N`` measures the two ping-pongs and our lockstep N times, in turn (the order
reversed every other round, so the machine's drift within a run does not favour one), and
prints each round's ratios and their medians.

Run: python bench/bench_ros_loop.py [--seconds 5] [--executor events|single] [--rounds 1]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.loop import ControlLoop
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path, config_dir
from motion_control.ros.middleware import profile_path
from sim_bridge.closed_loop import constant, run
from sim_bridge.world import World, WorldConfig

HERE = Path(__file__).resolve().parent
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)


def no_ros_rate(seconds: float) -> float:
    """Iterations/s of World.step + ControlLoop.step (inverse dynamics) in one process."""
    model = RobotModel.from_builtin("iiwa")
    loop = ControlLoop(make_law("inverse_dynamics", model, make_gains(7, natural_frequency=20)))
    with World(WorldConfig(str(builtin_urdf_path("iiwa")), initial_positions=Q0)) as w:
        steps = 2000
        t0 = time.perf_counter()
        run(w, loop, constant(Q0), steps * 0.001)
        per = (time.perf_counter() - t0) / steps
        n = max(int(seconds / per), 1000)
        t0 = time.perf_counter()
        run(w, loop, constant(Q0), n * 0.001)
        return n / (time.perf_counter() - t0)


def env() -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(random.randrange(100, 200)),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}


def start_nodes(modules: list[str], ros_args: list[str], e: dict[str, str]
                ) -> list[subprocess.Popen]:
    """Each module (``python -m``) with ``--ros-args`` ros_args, in environment e, silent."""
    return [subprocess.Popen([sys.executable, "-m", m, "--ros-args", *ros_args], env=e,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for m in modules]


@contextmanager
def probe(e: dict[str, str], name: str):
    """(node, executor): a node on a context of its own in e's domain, spun by a
    SingleThreadedExecutor; torn down on leaving."""
    import rclpy

    ctx = rclpy.context.Context()
    rclpy.init(args=[], context=ctx, domain_id=int(e["ROS_DOMAIN_ID"]))
    node = rclpy.create_node(name, context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def terminate(procs: list[subprocess.Popen], sig: int = signal.SIGTERM,
              timeout: float = 10.0) -> None:
    """Signal every process, then wait for each (in the order given)."""
    for p in procs:
        p.send_signal(sig)
    for p in procs:
        p.wait(timeout)


def pingpong(seconds: float, executor: str, profile: bool = False) -> tuple[float, float]:
    """Ping-pong iterations/s and median round trip (µs); with ``profile`` both processes
    use the package's Fast DDS profile, as our nodes do."""
    e = env()
    if profile:
        e["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile_path())
    pong = subprocess.Popen([sys.executable, str(HERE / "pingpong.py"), "pong", "--executor",
                             executor], env=e)
    try:
        out = subprocess.run([sys.executable, str(HERE / "pingpong.py"), "ping", "--seconds",
                              str(seconds), "--executor", executor], env=e, capture_output=True,
                             text=True, timeout=seconds + 60, check=True).stdout.split()
        return float(out[0]), float(out[1])
    finally:
        pong.terminate()
        pong.wait(10)


def bare_lockstep(seconds: float, profile: bool = False) -> float:
    """Steps/s of the bare loop (bench/bare_realtime.py: pybullet iiwa, a pin.rnea computed
    torque, the same message types, nothing of this package) stepping on each answer; with
    ``profile`` both processes use the package's Fast DDS profile."""
    e = env()
    if profile:
        e["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile_path())
    ctrl = subprocess.Popen([sys.executable, str(HERE / "bare_realtime.py"), "ctrl", "--seconds",
                             str(seconds + 60)], env=e, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, str(HERE / "bare_realtime.py"), "sim",
                              "--lockstep", "--seconds", str(seconds)], env=e,
                             capture_output=True, text=True, timeout=seconds + 60,
                             check=True).stdout.split()
        return float(out[-1])
    finally:
        ctrl.terminate()
        ctrl.wait(10)


def lockstep(seconds: float, executor: str, extra: list[str],
             record_to: str | None = None) -> dict[str, float]:
    """Run sim + controller (and a recorder); read the loop rate and compute time from
    /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray

    e = env()
    params = str(config_dir() / "iiwa.yaml")
    procs = []
    if record_to:
        procs.append(subprocess.Popen([sys.executable, "-m", "motion_control.cli.record", "-o",
                                       record_to, "--quiet"], env=e,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(2.0)  # the recorder's subscriptions exist before the loop starts
    procs += start_nodes(["sim_bridge.node", "motion_control.ros.controller_node"],
                         ["--params-file", params, "-p", f"executor:={executor}", *extra], e)
    seen: list[tuple[float, dict[str, str]]] = []

    def on_diag(m):
        for st in m.status:
            if "motion_controller:" in st.name:
                seen.append((time.monotonic(), {kv.key: kv.value for kv in st.values}))

    try:
        with probe(e, "bench") as (node, ex):
            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
            return _lockstep_rates(seen, ex, seconds)
    finally:
        terminate(list(reversed(procs)), signal.SIGINT, 20)  # the recorder last: it sees all


def _lockstep_rates(seen, ex, seconds: float) -> dict[str, float]:
    """The loop rate and the controller's timing from its /diagnostics (``seen``)."""
    end = time.monotonic() + 60
    while (not seen or int(seen[-1][1].get("states", "0")) < 1000) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    k = len(seen)
    end = time.monotonic() + seconds + 5
    while len(seen) < k + int(seconds) + 1 and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
    (t0, d0), (t1, d1) = seen[k], seen[-1]
    rate = (int(d1["states"]) - int(d0["states"])) / (t1 - t0)
    return {"rate": rate, "compute_median": float(d1["compute_us_median"]),
            "compute_p99": float(d1["compute_us_p99"]),
            "publish_median": float(d1["publish_us_median"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--executor", default="events", choices=["events", "single"])
    ap.add_argument("--rounds", type=int, default=1,
                    help="ping-pongs and lockstep this many times, in turn")
    ap.add_argument("--node-args", nargs=argparse.REMAINDER, default=[],
                    help="extra --ros-args for both nodes, e.g. -p use_sim_time:=false")
    args = ap.parse_args()
    base = no_ros_rate(args.seconds)
    bare = bare_lockstep(args.seconds)
    rounds = []
    for r in range(args.rounds):
        got = {}
        steps = [("pp", lambda: pingpong(args.seconds, args.executor)),
                 ("pf", lambda: pingpong(args.seconds, args.executor, profile=True)),
                 ("bf", lambda: bare_lockstep(args.seconds, profile=True)),
                 ("ls", lambda: lockstep(args.seconds, args.executor, args.node_args))]
        for key, measure in (steps if r % 2 == 0 else steps[::-1]):
            got[key] = measure()
        rounds.append(got)
        if args.rounds > 1:
            print(f"round {r + 1}: ping-pong {got['pp'][0]:.0f}, with the profile "
                  f"{got['pf'][0]:.0f}, bare lockstep with the profile {got['bf']:.0f}, "
                  f"lockstep {got['ls']['rate']:.0f} it/s = "
                  f"{got['ls']['rate'] / got['pp'][0]:.2f}, "
                  f"{got['ls']['rate'] / got['pf'][0]:.2f} and "
                  f"{got['ls']['rate'] / got['bf']:.2f} of them", flush=True)
    (pp_rate, pp_rtt), (pf_rate, pf_rtt), bare_pf, ls = (rounds[-1][k] for k in
                                                         ("pp", "pf", "bf", "ls"))
    print(f"executor {args.executor}, {args.seconds:.0f} s each")
    print(f"  no-ROS loop (pybullet + inverse_dynamics): {base:8.0f} it/s")
    print(f"  bare ping-pong, two processes:              {pp_rate:8.0f} it/s "
          f"(median round trip {pp_rtt:.0f} µs)")
    print(f"  bare ping-pong with the package's profile:  {pf_rate:8.0f} it/s "
          f"(median round trip {pf_rtt:.0f} µs)")
    print(f"  bare lockstep (pybullet + pin.rnea):        {bare:8.0f} it/s "
          f"= {bare / pp_rate:.2f} of ping-pong")
    print(f"  bare lockstep with the package's profile:   {bare_pf:8.0f} it/s "
          f"= {bare_pf / pf_rate:.2f} of the ping-pong with the profile")
    print(f"  lockstep sim + controller, two processes:   {ls['rate']:8.0f} it/s "
          f"= {ls['rate'] / base:.2f} of no-ROS, {ls['rate'] / pp_rate:.2f} of ping-pong, "
          f"{ls['rate'] / pf_rate:.2f} of the ping-pong with the profile, "
          f"{ls['rate'] / bare:.2f} of the bare lockstep, {ls['rate'] / bare_pf:.2f} of the bare "
          f"lockstep with the profile; real-time factor "
          f"{ls['rate'] * 0.001:.2f}")
    print(f"  controller compute per state (diagnostics): median {ls['compute_median']:.1f} µs,"
          f" p99 {ls['compute_p99']:.1f} µs up to the publish call; the publish call itself "
          f"median {ls['publish_median']:.1f} µs")
    if args.rounds > 1:
        to_pp = [g["ls"]["rate"] / g["pp"][0] for g in rounds]
        to_pf = [g["ls"]["rate"] / g["pf"][0] for g in rounds]
        to_bf = [g["ls"]["rate"] / g["bf"] for g in rounds]
        print(f"  {args.rounds} rounds (the lines above: the last): lockstep / ping-pong median "
              f"{statistics.median(to_pp):.2f} ({min(to_pp):.2f}-{max(to_pp):.2f}), / the "
              f"ping-pong with the profile median {statistics.median(to_pf):.2f} "
              f"({min(to_pf):.2f}-{max(to_pf):.2f}), / the bare lockstep with the profile "
              f"median {statistics.median(to_bf):.2f} ({min(to_bf):.2f}-{max(to_bf):.2f})")


if __name__ == "__main__":
    main()
