"""``send_trajectory``: send the controller a joint trajectory, a task trajectory or a target
pose, and report what the controller did with it.

  send_trajectory --joints lbr_iiwa_joint_2 lbr_iiwa_joint_4 \\
                  --point 0.3,-1.0 --time 1.0 --point 0.0,-1.2 --time 2.0
  send_trajectory --file config/trajectory_example.yaml [--ros-args -r __ns:=/left]
  send_trajectory --pose 0.5,0.0,0.6,1,0,0,0 --time 2.0 [--frame lbr_iiwa_link_7]
  send_trajectory --target 0.5,0.1,0.6,1,0,0,0

A pose is x,y,z (m) and the quaternion qx,qy,qz,qw, in the base frame; ``--frame`` is the
controller's task_frame (default: whatever the controller's task_frame is).

It waits (bounded by --wait) until the controller itself subscribes (another reader, such as
``record``, does not count), publishes, and waits (bounded by --answer-timeout) for the
controller's answer on ``~/trajectory_status``. Exit codes: 0 accepted, 1 refused (the
controller's reason is printed), 2 bad arguments or a bad file, 3 no controller or no answer.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import yaml
from builtin_interfaces.msg import Duration

from motion_control.cli import help_text
from motion_control.core.errors import TrajectoryError
from motion_control.core.task_trajectory import TaskPoint, validate_task_points
from motion_control.core.trajectory import Point, validate

CONTROLLER = "motion_controller"  # relative: resolved in the node's namespace
READY_RETRY = 0.5  # s between sends refused because the controller had no state yet
SETTLE = 0.3  # s of spinning after the match, so both ends have matched (see wait_for_controller)


def duration(t: float) -> Duration:
    sec = int(t)
    return Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)))


def floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") \
            from exc


def pose(text: str) -> list[float]:
    """x,y,z,qx,qy,qz,qw."""
    v = floats(text)
    if len(v) != 7:
        raise argparse.ArgumentTypeError(f"a pose is 7 numbers x,y,z,qx,qy,qz,qw; got {text!r}")
    return v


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


def to_task_message(frame: str, points: list[TaskPoint]):
    """A MultiDOFJointTrajectory of one frame (joint_names [] means the controller's
    task_frame)."""
    from geometry_msgs.msg import Transform
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    msg = MultiDOFJointTrajectory(joint_names=[frame] if frame else [])
    for p in points:
        tf = Transform()
        tf.translation.x, tf.translation.y, tf.translation.z = (float(x) for x in p.position)
        (tf.rotation.x, tf.rotation.y, tf.rotation.z,
         tf.rotation.w) = (float(x) for x in p.quaternion)
        msg.points.append(MultiDOFJointTrajectoryPoint(
            transforms=[tf], time_from_start=duration(p.time_from_start)))
    return msg


def to_pose_message(values: list[float]):
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = (float(x) for x in values)
    return msg


def build(ap: argparse.ArgumentParser, args) -> tuple[str, object, str]:
    """(topic suffix, message, what it is in words) from the arguments; TrajectoryError or
    ap.error for bad ones."""
    modes = [m for m in ("file", "joints", "pose", "target") if getattr(args, m)]
    if len(modes) != 1:
        ap.error("give exactly one of --file, --joints (with --point/--time), --pose (with "
                 "--time) or --target")
    if args.target:
        if args.point or args.time:
            ap.error("--target takes no --point or --time")
        validate_task_points([TaskPoint(args.target[:3], args.target[3:], (), (), 0.0)])
        return "target_pose", to_pose_message(args.target), "target pose"
    if args.pose:
        if len(args.pose) != len(args.time):
            ap.error("give as many --time as --pose")
        points = [TaskPoint(p[:3], p[3:], (), (), t)
                  for p, t in zip(args.pose, args.time, strict=True)]
        validate_task_points(points)
        return ("task_trajectory", to_task_message(args.frame, points),
                f"{len(points)} poses")
    if args.file:
        names, points = from_file(args.file)
    else:
        if not args.point or len(args.point) != len(args.time):
            ap.error("give --joints with as many --point as --time")
        names = args.joints
        points = [Point(p, (), (), t) for p, t in zip(args.point, args.time, strict=True)]
    validate(names, points, names)  # the shape checks the controller will also make
    return "joint_trajectory", to_message(names, points), f"{len(points)} points for {names}"


def controller_matched(node, pub, status_sub, topic: str, status_topic: str) -> bool:
    """The node answering on ``status_topic`` (the controller) subscribes to ``topic``, our
    writer has matched every reader the graph shows, and our status reader has matched."""
    answering = {(p.node_namespace, p.node_name)
                 for p in node.get_publishers_info_by_topic(status_topic)}
    readers = node.get_subscriptions_info_by_topic(topic)
    return (bool(answering & {(s.node_namespace, s.node_name) for s in readers})
            and pub.get_subscription_count() >= len(readers)
            and status_sub.get_publisher_count() >= 1)


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog="send_trajectory", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--file", help="YAML file with joint_names and points")
    ap.add_argument("--joints", nargs="+", help="joint names (with --point/--time)")
    ap.add_argument("--point", action="append", type=floats, default=[],
                    help="positions of one point, comma-separated (repeat)")
    ap.add_argument("--time", action="append", type=float, default=[],
                    help="time_from_start of each --point or --pose, s (repeat)")
    ap.add_argument("--pose", action="append", type=pose, default=[],
                    help="a task trajectory pose x,y,z,qx,qy,qz,qw (repeat, with --time)")
    ap.add_argument("--frame", default="",
                    help="the task frame of --pose (default: the controller's task_frame)")
    ap.add_argument("--target", type=pose, help="a target pose x,y,z,qx,qy,qz,qw")
    ap.add_argument("--controller", default=CONTROLLER,
                    help="the controller node's name (default %(default)s, in the namespace)")
    ap.add_argument("--wait", type=float, default=10.0, help="s to wait for the controller")
    ap.add_argument("--answer-timeout", type=float, default=5.0,
                    help="s to wait for the controller's answer after publishing")
    args = ap.parse_args(remove_ros_args(argv)[1:])
    try:
        suffix, msg, what = build(ap, args)
    except TrajectoryError as exc:
        print(f"send_trajectory: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    node = rclpy.create_node("send_trajectory", start_parameter_services=False)
    try:
        answer = send(node, lambda t: rclpy.spin_once(node, timeout_sec=t), msg, suffix,
                      args.controller, args.wait, args.answer_timeout)
    except NoAnswerError as exc:
        print(f"send_trajectory: {what}: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if answer.level == DiagnosticStatus.OK:
        print(f"send_trajectory: {answer.message}")
        return 0
    print(f"send_trajectory: refused by the controller: {answer.message}", file=sys.stderr)
    return 1


class NoAnswerError(Exception):
    """No controller to send to, or no answer from it in time."""


def send(node, spin_once, msg, suffix: str, controller: str = CONTROLLER, wait: float = 10.0,
         answer_timeout: float = 5.0):
    """Publish ``msg`` on ``<controller>/<suffix>`` once the controller itself has matched,
    and return its answer (a DiagnosticStatus from ~/trajectory_status: level OK accepted,
    ERROR refused, ``message`` says what or why). ``spin_once(timeout)`` spins ``node``.
    NoAnswerError when no controller matched within ``wait`` s or none answered within
    ``answer_timeout`` s."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from motion_control.ros.controller_node import STATUS_QOS
    from motion_control.ros.messages import digest

    pub = node.create_publisher(type(msg), f"{controller}/{suffix}", 10)
    topic = pub.topic_name
    status_topic = node.resolve_topic_name(f"{controller}/trajectory_status")
    answers: list[DiagnosticStatus] = []
    status_sub = node.create_subscription(DiagnosticStatus, status_topic, answers.append,
                                          STATUS_QOS)
    try:
        wait_end = end = time.monotonic() + wait
        while not controller_matched(node, pub, status_sub, topic, status_topic):
            if time.monotonic() > end:
                raise NoAnswerError(
                    f"no controller subscribes to {topic} and answers on {status_topic} "
                    f"after {wait:g} s (is it running, in this namespace and ROS_DOMAIN_ID?)")
            spin_once(0.05)
        # a writer can see a reader before the reader has matched the writer: let both ends
        # settle, and drain the answers kept for late joiners (they answer earlier messages)
        end = time.monotonic() + SETTLE
        while time.monotonic() < end:
            spin_once(0.05)
        key = digest(msg)
        while True:
            answer = _publish_and_wait(pub, msg, key, answers, spin_once, answer_timeout)
            values = {kv.key: kv.value for kv in answer.values}
            # refused only because the controller has no state yet (it just started): resend
            # while --wait lasts, as a user would
            if values.get("ready") != "false" or time.monotonic() + READY_RETRY > wait_end:
                return answer
            end = time.monotonic() + READY_RETRY
            while time.monotonic() < end:
                spin_once(0.05)
    finally:
        node.destroy_subscription(status_sub)
        node.destroy_publisher(pub)


def _publish_and_wait(pub, msg, key: str, answers: list, spin_once, timeout: float):
    """Publish once; the controller's answer naming ``key`` (NoAnswerError after
    ``timeout`` s)."""
    answers.clear()
    pub.publish(msg)
    end = time.monotonic() + timeout
    while True:
        for a in answers:
            if a.name == pub.topic_name and any(kv.key == "digest" and kv.value == key
                                                for kv in a.values):
                return a
        if time.monotonic() > end:
            raise NoAnswerError(f"published on {pub.topic_name}, but the controller did not "
                                f"answer within {timeout:g} s")
        spin_once(0.05)


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.send_trajectory"))
