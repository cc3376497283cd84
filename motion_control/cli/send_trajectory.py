"""``send_trajectory``: publish one JointTrajectory from the command line or a YAML file.

  send_trajectory --joints lbr_iiwa_joint_1 lbr_iiwa_joint_2 \\
                  --point 0.3,0.6 --time 1.0 --point 0.0,0.5 --time 2.0
  send_trajectory --file config/trajectory_example.yaml [--ros-args -r __ns:=/left]

It waits (bounded by --wait) for a subscriber, publishes, and exits 0; 1 when nobody
subscribed in time; 2 for bad arguments or a bad file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml
from builtin_interfaces.msg import Duration

from motion_control.core.errors import TrajectoryError
from motion_control.core.trajectory import Point, validate

DEFAULT_TOPIC = "/motion_controller/joint_trajectory"


def duration(t: float) -> Duration:
    sec = int(t)
    return Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") \
            from exc


def from_file(path: str) -> tuple[list[str], list[Point]]:
    """(joint_names, points) from a YAML file in the trajectory_example.yaml form."""
    try:
        data = yaml.safe_load(Path(path).read_text())
        names = [str(n) for n in data["joint_names"]]
        points = [Point(p["positions"], p.get("velocities", ()), p.get("accelerations", ()),
                        float(p["time_from_start"])) for p in data["points"]]
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise TrajectoryError(f"cannot read trajectory file {path!r}: "
                              f"{type(exc).__name__}: {exc}") from exc
    return names, points


def to_message(names: list[str], points: list[Point]):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    msg = JointTrajectory(joint_names=names)
    for p in points:
        msg.points.append(JointTrajectoryPoint(
            positions=[float(x) for x in p.positions],
            velocities=[float(x) for x in p.velocities],
            accelerations=[float(x) for x in p.accelerations],
            time_from_start=duration(p.time_from_start)))
    return msg


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args
    from trajectory_msgs.msg import JointTrajectory

    from motion_control.ros.run import wait_for_subscribers

    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog="send_trajectory", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--file", help="YAML file with joint_names and points")
    ap.add_argument("--joints", nargs="+", help="joint names (with --point/--time)")
    ap.add_argument("--point", action="append", type=floats, default=[],
                    help="positions of one point, comma-separated (repeat)")
    ap.add_argument("--time", action="append", type=float, default=[],
                    help="time_from_start of each --point, s (repeat)")
    ap.add_argument("--topic", default=DEFAULT_TOPIC)
    ap.add_argument("--wait", type=float, default=10.0, help="s to wait for a subscriber")
    args = ap.parse_args(remove_ros_args(argv)[1:])
    try:
        if args.file:
            names, points = from_file(args.file)
        else:
            if not args.joints or not args.point or len(args.point) != len(args.time):
                ap.error("give --file, or --joints with as many --point as --time")
            names = args.joints
            points = [Point(p, (), (), t) for p, t in zip(args.point, args.time, strict=True)]
        validate(names, points, names)  # the shape checks the controller will also make
    except TrajectoryError as exc:
        print(f"send_trajectory: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    node = rclpy.create_node("send_trajectory")
    try:
        pub = node.create_publisher(JointTrajectory, args.topic, 10)
        if not wait_for_subscribers(node, [pub], args.wait):
            print(f"send_trajectory: no subscriber on {pub.topic_name} after {args.wait} s",
                  file=sys.stderr)
            return 1
        from rclpy.duration import Duration

        pub.publish(to_message(names, points))
        # a writer destroyed before the reader acknowledged drops the sample
        if not pub.wait_for_all_acked(Duration(seconds=5.0)):
            print("send_trajectory: the trajectory was not acknowledged within 5 s",
                  file=sys.stderr)
            return 1
        print(f"sent {len(points)} points for {names} on {pub.topic_name}")
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
