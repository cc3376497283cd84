"""``task_to_joint``: a task trajectory file → the JointTrajectory Method 1 makes of it.

  task_to_joint config/task_trajectory_example.yaml --robot iiwa \\
                --start 0,0.5,0,-1,0,0.8,0 [--rates numerical] [--period 0.005] [-o joint.yaml]

The task file (frame optional, the robot's end effector by default; twist and acceleration
optional, [linear; angular] in the base frame; times from the start):

  frame: lbr_iiwa_link_7
  points:
    - position: [0.45, 0.0, 0.85]
      orientation: [0.0, 1.0, 0.0, 0.0]   # quaternion x, y, z, w
      time_from_start: 1.0

The first knot is the pose of the task frame at --start (the arm at rest there), as the
controller does with the configuration it holds. The output is send_trajectory's file format
(joint_names, points with positions, velocities, accelerations, time_from_start), so
``send_trajectory --file joint.yaml`` publishes it to this controller or any joint trajectory
controller. Exit 0; 2 for bad arguments, a bad file, or a path with no joint solution (the
reason on stderr). No ROS needed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml

from motion_control.cli import help_text
from motion_control.core.errors import MotionControlError
from motion_control.core.method1 import RATES, Method1
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.core.task_trajectory import TaskPoint, TaskTrajectory


def read_task_file(path: str) -> tuple[str | None, list[TaskPoint]]:
    """(frame or None, points) from a task trajectory YAML file."""
    try:
        data = yaml.safe_load(Path(path).read_text())
        points = [TaskPoint([float(x) for x in p["position"]],
                            [float(x) for x in p["orientation"]],
                            [float(x) for x in p.get("twist", ())],
                            [float(x) for x in p.get("acceleration", ())],
                            float(p["time_from_start"])) for p in data["points"]]
        frame = data.get("frame")
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise MotionControlError(f"cannot read task trajectory file {path!r}: "
                                 f"{type(exc).__name__}: {exc}") from exc
    return (None if frame is None else str(frame)), points


def task_to_joint(model: RobotModel, frame: str, points: list[TaskPoint], q_start: np.ndarray,
                  rates: str = "analytic", period: float = 0.005) -> dict:
    """The JointTrajectory (as send_trajectory's YAML dict, joints in the model's order) that
    Method 1 makes of ``points`` starting at rest at q_start (n,)."""
    T0 = model.frame_placement(q_start, frame)
    traj = TaskTrajectory(points, 0.0, 0.0, (T0, np.zeros(6), np.zeros(6)))
    samples = Method1(model, frame).convert(traj.sample, 0.0, traj.end_time, period, q_start,
                                            rates=rates)
    return {"joint_names": list(model.joint_names), "points": [
        {"positions": samples.q[k].tolist(), "velocities": samples.v[k].tolist(),
         "accelerations": samples.a[k].tolist(), "time_from_start": float(samples.t[k])}
        for k in range(1, len(samples.t))]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="task_to_joint", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", help="the task trajectory YAML file")
    ap.add_argument("--robot", default="iiwa", choices=sorted(BUILTIN_ROBOTS),
                    help="built-in robot (default iiwa)")
    ap.add_argument("--urdf", help="a URDF file instead of --robot")
    ap.add_argument("--start", required=True,
                    help="the configuration it starts from: comma-separated, one per joint")
    ap.add_argument("--rates", choices=RATES, default="analytic",
                    help="q̇_d, q̈_d from J⁺ (analytic) or by differences of q_d (numerical)")
    ap.add_argument("--period", type=float, default=0.005, help="s between samples")
    ap.add_argument("-o", "--output", help="write here instead of standard output")
    args = ap.parse_args(argv)
    try:
        model = (RobotModel.from_urdf_path(args.urdf) if args.urdf
                 else RobotModel.from_builtin(args.robot))
        q = np.array([float(x) for x in args.start.split(",") if x.strip()])
        if q.size != model.n:
            raise MotionControlError(f"--start has {q.size} values; {model.name} has "
                                     f"{model.n} joints {model.joint_names}")
        frame, points = read_task_file(args.file)
        out = task_to_joint(model, frame or model.default_task_frame, points, q, args.rates,
                            args.period)
    except (MotionControlError, ValueError) as exc:
        print(f"task_to_joint: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C mid-conversion: nothing written, no traceback
        print("task_to_joint: interrupted, nothing written", file=sys.stderr)
        return 130
    text = yaml.safe_dump(out, sort_keys=False)
    if args.output:
        Path(args.output).write_text(text)
        print(f"{len(out['points'])} joint points until t = "
              f"{out['points'][-1]['time_from_start']:.3f} s -> {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.task_to_joint"))
