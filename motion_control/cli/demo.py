"""``demo``: sim and controller as real processes over DDS; a trajectory; laws switched live.

The iiwa follows a smooth motion while the demo sets the ``controller`` parameter through the
SetParameters service (what ``ros2 param set`` calls) every few seconds of sim time, then
prints the table ``report`` makes of the bag it recorded (RMS and max tracking error norm,
saturated commands, rate per law). Exits 0 only if every law ran and tracked sanely.
``--offline`` runs the laws in pybullet without ROS instead.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from motion_control.cli import help_text
from motion_control.core.robots import BUILTIN_ROBOTS, config_dir
from motion_control.ros.messages import stamp_to_sec

LAWS = ("pd_gravity", "pd_plus", "inverse_dynamics", "pid_inverse_dynamics",
        "approximate_inverse_dynamics", "pd_feedforward", "pid", "pd")
JOINTS = [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)
AMPLITUDE = np.array([0.3, 0.2, 0.3, 0.25, 0.4, 0.4, 0.5])
FREQUENCY = 0.25  # Hz
SANE_MAX_ERROR = 0.1  # rad: every law must stay within this on the demo motion
DEMO_BANDWIDTH = 30.0  # rad/s: natural_frequency, the one gain parameter the demo sets


def motion_points(duration: float, step: float = 0.25):
    """Points of q = Q0 + A sin(2π f t) with exact velocities and accelerations (quintic)."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectoryPoint

    w = 2 * math.pi * FREQUENCY
    pts = []
    for k in range(1, int(round(duration / step)) + 1):
        t = k * step
        s, c = math.sin(w * t), math.cos(w * t)
        pts.append(JointTrajectoryPoint(
            positions=(Q0 + AMPLITUDE * s).tolist(), velocities=(AMPLITUDE * w * c).tolist(),
            accelerations=(-AMPLITUDE * w * w * s).tolist(),
            time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))))
    return pts


class Demo:
    """The demo's own node: sends, switches, listens to ~/error and ~/reference."""

    def __init__(self, node) -> None:
        from rcl_interfaces.srv import SetParameters
        from sensor_msgs.msg import JointState

        self.node = node
        self.errors: list[tuple[float, float, np.ndarray]] = []  # (sim t, wall t, e)
        self.non_finite = 0
        node.create_subscription(JointState, "/motion_controller/error", self._on_error, 100)
        node.create_subscription(JointState, "/motion_controller/reference", self._on_ref, 100)
        self.params = node.create_client(SetParameters, "/motion_controller/set_parameters")

    def _on_error(self, msg) -> None:
        t = stamp_to_sec(msg.header.stamp)
        self.errors.append((t, time.monotonic(), np.array(msg.position)))

    def _on_ref(self, msg) -> None:
        tau = np.array(msg.effort)
        if not np.isfinite(tau).all():
            self.non_finite += 1

    @staticmethod
    def recorder_ready(log: Path) -> bool:
        """The recorder has recorded the controller's error (its log says so at the first
        message): its bag then holds the run. Its subscription showing in this node's graph was
        not enough: the controller's writer may match it later, and what it writes before
        reaches no one (seen once in a full suite: a bag whose ~/error began 1.3 s into the
        run, the first law missing from the table)."""
        try:
            return "/motion_controller/error: recording from" in log.read_text()
        except OSError:
            return False

    def sim_time(self) -> float:
        return self.errors[-1][0] if self.errors else -1.0

    def set_controller(self, name: str):
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        req = SetParameters.Request(parameters=[Parameter(
            name="controller",
            value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=name))])
        return self.params.call_async(req)


def _spin_once(executor, timeout: float, stop) -> None:
    """One spin; KeyboardInterrupt once ``stop`` (a StopSignals) saw SIGINT or SIGTERM."""
    if stop.requested:
        raise KeyboardInterrupt
    executor.spin_once(timeout_sec=timeout)


def spin_until(executor, predicate, timeout: float, what: str, stop) -> None:
    """Spin until ``predicate()``; TimeoutError after ``timeout`` s, KeyboardInterrupt once
    ``stop`` (a StopSignals) saw SIGINT or SIGTERM."""
    end = time.monotonic() + timeout
    while not predicate():
        if stop.requested:
            raise KeyboardInterrupt
        if time.monotonic() > end:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the demo dies, even by SIGKILL (Linux
    prctl(PR_SET_PDEATHSIG)), so no sim or controller outlives it."""
    import contextlib
    import ctypes

    with contextlib.suppress(OSError, AttributeError):  # not Linux: children may outlive it
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def start(module: str, args: list[str], log: Path) -> subprocess.Popen:
    fh = open(log, "w")  # noqa: SIM115 - the child owns it
    return subprocess.Popen([sys.executable, "-m", module, "--ros-args", *args],
                            stdout=fh, stderr=subprocess.STDOUT, start_new_session=True,
                            preexec_fn=_die_with_parent,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)


def run_ros(args) -> int:
    """The demo over DDS; SIGINT and SIGTERM stop it cleanly (children too): exit 130."""
    from motion_control.ros.run import StopSignals

    with StopSignals() as signals:
        return _run_ros(args, signals)


def _run_ros(args, signals) -> int:
    import rclpy

    from motion_control.ros.run import close, make_executor

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = str(config_dir() / "iiwa.yaml")
    mode = "realtime" if args.realtime else "lockstep"
    print(f"demo: starting sim ({mode}) and controller; logs in {out}/", flush=True)
    procs = [start("sim_bridge.node", ["--params-file", params, "-p", f"mode:={mode}"],
                   out / "sim.log"),
             start("motion_control.ros.controller_node", ["--params-file", params,
                                           "-p", f"controller:={LAWS[0]}",
                                           # one bandwidth for every law (the default 20
                                           # rad/s leaves PD 0.155 rad under gravity here,
                                           # beyond SANE_MAX_ERROR; 30 passes the check)
                                           "-p", f"natural_frequency:={DEMO_BANDWIDTH}",
                                           # the approximate law's model: 20 % light, no C
                                           "-p", "approximate.mass_scale:=0.8",
                                           "-p", "approximate.drop_coriolis:=true"],
                   out / "controller.log")]
    import shutil

    bag_dir = out / "bag"
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    fh = open(out / "record.log", "w")  # noqa: SIM115 - the child owns it
    procs.append(subprocess.Popen(
        # no --custom-data: the report finds the laws and limits in what the controller sent
        [sys.executable, "-m", "motion_control.cli.record", "-o", str(bag_dir), "--quiet"],
        stdout=fh, stderr=subprocess.STDOUT, start_new_session=True,
        preexec_fn=_die_with_parent, env={**os.environ, "PYTHONUNBUFFERED": "1"}))
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=["demo"], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("demo")
    executor = make_executor("events")
    executor.add_node(node)
    demo = Demo(node)
    try:
        spin_until(executor, lambda: demo.sim_time() > 0.2, 60, "the control loop to run",
                   signals)
        duration = args.seconds_per_law * len(LAWS)
        spin_until(executor, lambda: demo.recorder_ready(out / "record.log"), 20,
                   "the recorder", signals)
        from trajectory_msgs.msg import JointTrajectory

        from motion_control.cli.send_trajectory import NoAnswerError, send

        t0 = demo.sim_time()
        # longer than the schedule: a law whose switch is answered late still gets its time
        try:
            answer = send(node, lambda t: _spin_once(executor, t, signals), JointTrajectory(
                joint_names=JOINTS, points=motion_points(2 * duration + 0.5)),
                "joint_trajectory", wait=20)
        except NoAnswerError as exc:
            raise RuntimeError(f"the trajectory: {exc}") from None
        if answer.level != answer.OK:
            raise RuntimeError(f"the trajectory was refused: {answer.message}")
        print(f"demo: trajectory sent at sim t = {t0:.3f} s; {len(LAWS)} laws, "
              f"{args.seconds_per_law} s each", flush=True)
        for k, law in enumerate(LAWS):
            if k > 0:
                future = demo.set_controller(law)
                spin_until(executor, future.done, 10, f"the switch to {law}", signals)
                res = future.result().results[0]
                if not res.successful:
                    raise RuntimeError(f"switch to {law} refused: {res.reason}")
            # each law's window counts from its own switch: the SetParameters answer can come
            # back late (a DDS stall) while the lockstep sim runs 2-3x real time, and a fixed
            # schedule then left a law with no samples at all
            start_t = demo.sim_time()
            end_t = start_t + args.seconds_per_law
            spin_until(executor, lambda e=end_t: demo.sim_time() >= e, 120,
                       f"sim time {end_t:.2f} s", signals)
            print(f"  [{k + 1}/{len(LAWS)}] {law} from sim t = {start_t:.3f} s", flush=True)
            demo.errors = demo.errors[-10:]
    except (TimeoutError, RuntimeError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        close(executor, [node])
        stop(procs)
    # the table is the report's, of the bag just recorded: one computation for both
    from motion_control.bag.reader import BagError
    from motion_control.cli.report import make_report

    try:
        rep_dir, text = make_report(bag_dir, out / "report")
        segments = analyse_bag(bag_dir)
    except BagError as exc:
        print(f"demo: no report: {exc}", file=sys.stderr)
        return 1
    (out / "demo_table.md").write_text(text + "\n")
    print(text)
    print(f"demo: bag {bag_dir}/, report {rep_dir}/report.md (+ joints.png, error.png, "
          f"torque.png)")
    ran = {s.law for s in segments}
    sane = (demo.non_finite == 0 and set(LAWS) <= ran
            and all(s.max_error < SANE_MAX_ERROR for s in segments))
    print(f"demo: {'tracking sane' if sane else 'TRACKING NOT SANE'}; table in "
          f"{out / 'demo_table.md'}")
    return 0 if sane else 1


def analyse_bag(bag_dir: Path):
    """The report's segments of a bag."""
    from motion_control.bag.reader import read_bag
    from motion_control.cli.report import analyse

    return analyse(read_bag(bag_dir)).segments


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="demo", description=help_text(__doc__))
    ap.add_argument("--offline", action="store_true", help="pybullet only, no ROS")
    ap.add_argument("--realtime", action="store_true", help="sim in realtime mode (1 kHz)")
    ap.add_argument("--seconds-per-law", type=float, default=2.0, help="sim seconds per law")
    ap.add_argument("--out", default="out/demo", help="folder for logs and the table")
    from rclpy.utilities import remove_ros_args

    argv = remove_ros_args(list(sys.argv if argv is None else argv))[1:]
    args = ap.parse_args(argv)
    if args.offline:
        from motion_control.cli import demo_offline

        return demo_offline.main(["--duration", str(args.seconds_per_law * 2)])
    return run_ros(args)


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.demo"))
