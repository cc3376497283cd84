"""Soak: sim + controller (two processes, iiwa) for a long run with a new trajectory every
second and a law switch every 5 s; reports resident memory growth of each node, the trend of
missed realtime deadlines and the tracking error per window, each against its first window.

Run: python bench/soak.py                      # 600 s of sim time in lockstep
     python bench/soak.py --realtime --seconds 120
CI runs a 20 s lockstep and a 10 s realtime version (test/test_soak.py) with the same checks.
Exit code 1 when a check fails: RSS growth >= 5 %, missed-deadline rate rising, error unbounded.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.ros.messages import stamp_to_sec

LAWS = ["inverse_dynamics", "pd_plus", "pd_feedforward", "pid_inverse_dynamics",
        "task_inverse_dynamics", "pd_gravity"]
TASK_LAWS = {"task_inverse_dynamics"}
JOINTS = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)
FRAME, BASE = "lbr_iiwa_link_7", "lbr_iiwa_link_0"
PARAMS = Path(__file__).resolve().parent.parent / "config" / "iiwa.yaml"
WARMUP = 5.0  # s of sim time before the memory baseline (imports, DDS, buffers filling)
# "bounded": joint laws 0.2 rad over a window (typical 0.02), task laws 1 cm settled (typical
# 0.1 mm); an unstable loop (e.g. realtime on an overloaded machine) shows rad-level errors.
ERROR_LIMIT = {False: 0.2, True: 0.01}


def rss_kib(pid: int) -> int:
    """Resident set size of a process (VmRSS), KiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


@dataclass
class Window:
    """One second of the run: sim time, RSS of (sim, controller), the error and misses."""

    t: float
    rss: tuple[int, int]
    law: str
    max_error: float  # joint laws: max |e| over the window (rad, tracking a 1 s move);
    # task laws: |e_p| at the end of the window (m, settled on the step to a new target)
    missed: int  # the sim's cumulative missed periods (realtime)
    guard_trips: int = 0  # the controller's cumulative divergence-guard trips
    zero_torque: int = 0  # the sim's cumulative zero-torque spells (no command for
    # command_timeout: the controller's process stalled, e.g. Fast DDS at start, README)


@dataclass
class Result:
    windows: list[Window] = field(default_factory=list)
    switches: int = 0
    trajectories: int = 0
    alive: bool = True
    parameter_ms_max: float = float("nan")  # the longest a law switch held the controller
    steps: int = 0  # states the controller answered
    switch_times: list[float] = field(default_factory=list)  # run time of each law switch
    at_start: tuple[int, int] = (0, 0)  # (guard trips, zero-torque spells) as the run began

    def missed_apart(self) -> tuple[float, float, int]:
        """(missed % of the periods away from the switches, extra missed periods per switch,
        the switches counted) after the warm-up. The sim reports its count once a second, so
        a switch at s reaches the windows ending in [s, s + 2): those are counted apart."""
        w = [x for x in self.windows if x.t >= WARMUP]
        quiet = [0, 0.0]
        near = [0, 0.0]
        for a, b in zip(w, w[1:], strict=False):
            bucket = near if any(a.t - 1.0 < t <= b.t for t in self.switch_times) else quiet
            bucket[0] += b.missed - a.missed
            bucket[1] += b.t - a.t
        switches = sum(1 for t in self.switch_times if w[0].t < t <= w[-1].t)
        rate = quiet[0] / max(quiet[1], 1e-9)  # per second
        extra = (near[0] - rate * near[1]) / max(switches, 1)
        return 100 * rate / 1000, extra, switches

    def rss_growth(self) -> tuple[float, float]:
        """(sim, controller) RSS growth from the first window after warm-up to the last,
        as a fraction of the first."""
        base = next(w for w in self.windows if w.t >= WARMUP)
        last = self.windows[-1]
        return tuple((last.rss[i] - base.rss[i]) / base.rss[i] for i in range(2))

    def missed_rates(self) -> tuple[float, float]:
        """Missed periods per second in the first and the last third of the run."""
        w = [x for x in self.windows if x.t >= WARMUP]
        k = max(len(w) // 3, 1)

        def rate(a, b):
            return (b.missed - a.missed) / max(b.t - a.t, 1e-9)

        return rate(w[0], w[k]), rate(w[-k - 1], w[-1])

    def max_errors(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for w in self.windows:
            out[w.law] = max(out.get(w.law, 0.0), w.max_error)
        return out

    def failures(self, realtime: bool, timing: bool = True) -> list[str]:
        """What failed. ``timing``: also judge the realtime missed-deadline trend, a wall-clock
        figure for the benchmark on a quiet machine, not for CI on a shared one."""
        bad = []
        if not self.alive:
            bad.append("a node died")
        for name, g in zip(("sim", "controller"), self.rss_growth(), strict=True):
            if g >= 0.05:
                bad.append(f"{name} RSS grew {100 * g:.1f} % (limit 5 %)")
        if realtime and timing:
            first, last = self.missed_rates()
            if last > 2 * first + 5:  # per second; noise allowance on a shared 2-core box
                bad.append(f"missed deadlines rose from {first:.1f}/s to {last:.1f}/s")
        for i, w in enumerate(self.windows):
            limit = ERROR_LIMIT[w.law in TASK_LAWS]
            if np.isfinite(w.max_error) and w.max_error <= limit:
                continue
            if realtime and not timing and self.excused(i):
                continue  # the machine did not keep up, and the guard or the sim held: safe
            bad.append(f"{w.law}: tracking error {w.max_error:.3g} > {limit} at t = "
                       f"{w.t:.0f} s" + (" (the guard did not trip and the sim never went to "
                                         "zero torque)" if realtime else ""))
        return bad

    def excused(self, i: int) -> bool:
        """Window i's error came from the machine, not the law, and the system did what it
        specifies: between window i − 1 and window i + 2 (both nodes' /diagnostics, at 1 Hz,
        report up to a second late) the divergence guard tripped into its safe hold, or the
        sim got no command for ``command_timeout`` and applied zero torque (the arm drops
        for as long as the controller's process is stalled)."""
        trips, spells = ((self.windows[i - 1].guard_trips, self.windows[i - 1].zero_torque)
                         if i > 0 else self.at_start)
        b = self.windows[min(i + 2, len(self.windows) - 1)]
        return b.guard_trips > trips or b.zero_torque > spells


def run(sim_seconds: float, realtime: bool, seed: int = 1, log_dir: Path | None = None,
        quiet: bool = False) -> Result:
    """The soak; sim_seconds of sim time (lockstep) or wall time (realtime)."""
    import pinocchio as pin
    import rclpy
    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from motion_control.cli.demo import stop
    from motion_control.core.model import RobotModel
    from motion_control.ros.run import make_executor

    rng = np.random.default_rng(seed)
    domain = random.Random(time.time_ns() ^ os.getpid()).randrange(100, 200)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    mode = "realtime" if realtime else "lockstep"
    procs = []
    # the monitor topics at their default rate (monitor_every 10: 100 Hz)
    for mod, extra in (("sim_bridge.node", ["-p", f"mode:={mode}"]),
                       ("motion_control.ros.controller_node", [])):
        out = (open(log_dir / f"{mod}.log", "w") if log_dir else subprocess.DEVNULL)  # noqa: SIM115
        procs.append(subprocess.Popen([sys.executable, "-m", mod, "--ros-args", "--params-file",
                                       str(PARAMS), *extra], env=env, stdout=out,
                                      stderr=subprocess.STDOUT, start_new_session=True))
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("soak", context=ctx)
    # the package's EventsExecutor: the soak's own node takes 4.4 % of a core with it, 10 %
    # with a SingleThreadedExecutor (measured, 30 s), CPU the loop shares on 2 cores
    ex = make_executor("events", ctx)
    ex.add_node(node)
    model = RobotModel.from_builtin("iiwa")
    T0 = model.frame_placement(Q0, FRAME)
    # joint error: max over the window; task error: the latest (settled) value. Kept apart:
    # after a switch, queued messages of the other space can still arrive.
    state = {"t": -1.0, "q": Q0.copy(), "joint_err": 0.0, "task_err": 0.0, "missed": 0,
             "guard_trips": 0, "zero_torque": 0}

    def on_state(m):
        state["t"] = stamp_to_sec(m.header.stamp)
        state["q"] = np.array(m.position[:7])

    def on_error(m):
        if m.position:
            state["joint_err"] = max(state["joint_err"],
                                     float(np.abs(np.array(m.position)).max()))

    def on_task_error(m):
        if m.position:
            state["task_err"] = float(np.linalg.norm(np.array(m.position[:3])))

    def on_diag(m):
        for st in m.status:
            if "sim_bridge" in st.name:
                kv = {k.key: k.value for k in st.values}
                state["missed"] = int(kv.get("missed_periods", state["missed"]))
                state["zero_torque"] = int(kv.get("zero_torque_spells", state["zero_torque"]))
                if realtime:  # no 1 kHz /joint_states subscription in realtime
                    state["t"] = float(kv.get("sim_time", state["t"]))
            elif "control loop" in st.name:
                kv = {k.key: k.value for k in st.values}
                state["guard_trips"] = int(kv.get("guard_trips", state["guard_trips"]))
                result.parameter_ms_max = float(kv.get("parameter_change_ms_max", "nan"))
                result.steps = int(kv.get("states", result.steps))

    if not realtime:  # lockstep: sim time is the clock of the run
        node.create_subscription(JointState, "/joint_states", on_state, 10)
    node.create_subscription(JointState, "/motion_controller/error", on_error, 10)
    node.create_subscription(JointState, "/motion_controller/task_error", on_task_error, 10)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    traj_pub = node.create_publisher(JointTrajectory, "/motion_controller/joint_trajectory", 10)
    pose_pub = node.create_publisher(PoseStamped, "/motion_controller/target_pose", 10)
    params = node.create_client(SetParameters, "/motion_controller/set_parameters")
    result = Result()

    def spin_until(pred, timeout):
        end = time.monotonic() + timeout
        while not pred() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        return pred()

    def switch(law: str) -> None:
        req = SetParameters.Request(parameters=[Parameter(name="controller", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=law))])
        fut = params.call_async(req)
        result.switch_times.append(ex_time() - start)
        spin_until(fut.done, 10)
        if fut.done() and fut.result().results[0].successful:
            result.switches += 1

    def send(law: str) -> None:
        if law in TASK_LAWS:
            msg = PoseStamped()
            msg.header.frame_id = BASE
            p = T0.translation + rng.uniform(-0.08, 0.08, 3)
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p.tolist()
            quat = pin.Quaternion(T0.rotation)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = float(quat.x), float(quat.y), float(quat.z), float(quat.w)
            pose_pub.publish(msg)
        else:
            goal = Q0 + rng.uniform(-0.3, 0.3, 7)
            traj_pub.publish(JointTrajectory(joint_names=JOINTS, points=[JointTrajectoryPoint(
                positions=goal.tolist(), time_from_start=Duration(sec=1))]))
        result.trajectories += 1

    try:
        if not spin_until(lambda: state["t"] >= 0.2 and traj_pub.get_subscription_count() > 0
                          and params.service_is_ready(), 60):
            raise RuntimeError("sim and controller did not come up within 60 s")
        ex_time = (lambda: state["t"]) if not realtime else time.monotonic
        start = ex_time()
        result.at_start = (state["guard_trips"], state["zero_torque"])
        law_i, next_traj, next_switch, next_window = 0, 0.0, 5.0, 0.999
        switch(LAWS[0])
        while ex_time() - start < sim_seconds:
            elapsed = ex_time() - start
            if elapsed >= next_switch:
                law_i = (law_i + 1) % len(LAWS)
                switch(LAWS[law_i])
                next_switch += 5.0
            if elapsed >= next_window:
                if any(p.poll() is not None for p in procs):
                    result.alive = False
                    break
                law = LAWS[law_i]
                err = state["task_err"] if law in TASK_LAWS else state["joint_err"]
                result.windows.append(Window(elapsed, (rss_kib(procs[0].pid),
                                                       rss_kib(procs[1].pid)),
                                             law, err, state["missed"],
                                             state["guard_trips"], state["zero_torque"]))
                if not quiet and round(next_window) % 30 == 0:
                    w = result.windows[-1]
                    print(f"t={elapsed:6.1f} s  rss sim {w.rss[0]} KiB ctl {w.rss[1]} KiB  "
                          f"{w.law} max err {w.max_error:.3g}  missed {w.missed}", flush=True)
                state["joint_err"] = 0.0
                next_window += 1.0
            if elapsed >= next_traj:  # after the window closed: its end is settled
                send(LAWS[law_i])
                next_traj += 1.0
            ex.spin_once(timeout_sec=0.005)
        result.alive = result.alive and all(p.poll() is None for p in procs)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        stop(procs)
    return result


def bare_missed_pct(seconds: float) -> float:
    """Missed periods (%) of the bare realtime loop, two processes, for ``seconds``."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_realtime import bare_run

    return bare_run(seconds, False)["missed_pct"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=600.0, help="sim time (lockstep) or wall")
    ap.add_argument("--realtime", action="store_true")
    args = ap.parse_args()
    t0 = time.monotonic()
    r = run(args.seconds, args.realtime)
    wall = time.monotonic() - t0
    sim_g, ctl_g = r.rss_growth()
    print(f"{'realtime' if args.realtime else 'lockstep'}: {args.seconds:.0f} s "
          f"({wall:.0f} s wall), {r.trajectories} trajectories, {r.switches} law switches")
    print(f"  RSS growth after {WARMUP:.0f} s warm-up: sim {100 * sim_g:+.2f} %, "
          f"controller {100 * ctl_g:+.2f} % (limit 5 %)")
    if args.realtime:
        first, last = r.missed_rates()
        print(f"  missed periods: {first:.2f}/s in the first third, {last:.2f}/s in the last")
        w = [x for x in r.windows if x.t >= WARMUP]
        ours = 100 * (w[-1].missed - w[0].missed) / max(1000 * (w[-1].t - w[0].t), 1)
        apart, extra, switches = r.missed_apart()
        bare = bare_missed_pct(args.seconds)
        print(f"  missed {ours:.2f} % of periods after the warm-up; the bare two-process loop "
              f"(bench/bare_realtime.py) right after, as long: {bare:.2f} % "
              f"(ratio {ours / max(bare, 1e-9):.2f})")
        print(f"  switches counted apart (the two 1 s windows each can reach): missed "
              f"{apart:.2f} % away from them (ratio {apart / max(bare, 1e-9):.2f} to the bare "
              f"loop), {extra:+.1f} missed periods per switch over that rate ({switches} "
              f"switches)")
        print(f"  the longest a law switch held the controller's thread: "
              f"{r.parameter_ms_max:.2f} ms")
        print(f"  the sim went to zero torque {r.windows[-1].zero_torque} times (no command for "
              f"command_timeout), the guard tripped {r.windows[-1].guard_trips} times")
    for law, e in r.max_errors().items():
        what = "settled error" if law in TASK_LAWS else "max tracking error"
        print(f"  {law:24s} {what} {e:.4g} {'m' if law in TASK_LAWS else 'rad'}")
    bad = r.failures(args.realtime)
    print("  OK" if not bad else "  FAILED: " + "; ".join(bad))
    for w in r.windows:
        if w.max_error > 0.25 * ERROR_LIMIT[w.law in TASK_LAWS]:
            print(f"    window ending t = {w.t:.1f} s: {w.law} error {w.max_error:.3g}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
