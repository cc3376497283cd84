"""``record``: record topics to a bag in rosbag2's MCAP layout, with ``ros2 bag record``'s habits.

  record -o run1 /joint_states /effort_controller/commands
  record -a --max-duration 10
  record                      # the controller's and the sim's topics

Subscribes as serialized messages (nothing is deserialized), so it keeps up at 1 kHz. A line
on stderr shows the count per topic. Ctrl-C or SIGTERM finish the bag cleanly; after a
SIGKILL the bag reads up to its last complete chunk.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime
from pathlib import Path

from motion_control.cli import help_text

#: The package's topics and their types: subscribed at once, before discovery lists them.
DEFAULT_TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/effort_controller/commands": "std_msgs/msg/Float64MultiArray",
    "/motion_controller/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
    "/motion_controller/reference": "sensor_msgs/msg/JointState",
    "/motion_controller/error": "sensor_msgs/msg/JointState",
    "/motion_controller/task_trajectory": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/motion_controller/target_pose": "geometry_msgs/msg/PoseStamped",
    "/motion_controller/task_reference": "geometry_msgs/msg/PoseStamped",
    "/motion_controller/task_error": "sensor_msgs/msg/JointState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
}
HIDDEN = ("/rosout",)


class Recorder:
    """Subscribes (raw) to topics as their types become known, and writes them to a bag."""

    def __init__(self, node, writer, topics: list[str] | None, with_info: bool = False) -> None:
        """``with_info``: take publish times from message info (SingleThreadedExecutor only;
        rclpy's EventsExecutor cannot deliver it, so there publish time = receive time)."""
        self.node = node
        self.writer = writer
        self.wanted = topics  # None: all
        self.with_info = with_info
        self.subs: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.t0 = time.monotonic()  # when recording began: each topic's start is told from it

    def discover(self) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from motion_control.bag.qos import profile_dict

        known = [(t, [ty]) for t, ty in DEFAULT_TOPICS.items()
                 if self.wanted is not None and t in self.wanted]
        for name, types in known + self.node.get_topic_names_and_types():
            if name in self.subs or not types:
                continue
            if self.wanted is None and name in HIDDEN:
                continue
            if self.wanted is not None and name not in self.wanted:
                continue
            type_name = types[0]
            try:
                msg_class = message_class(type_name)
            except (ImportError, AttributeError, ValueError) as exc:
                print(f"\n[record] skipping {name}: type {type_name} not installed ({exc})",
                      file=sys.stderr)
                self.subs[name] = None
                continue
            pubs = self.node.get_publishers_info_by_topic(name)
            offered = [profile_dict(p.qos_profile) for p in pubs]
            type_hash = str(getattr(pubs[0], "topic_type_hash", "")) if pubs else ""
            self.writer.add_topic(name, type_name, offered, type_hash)
            # rosbag2's adaptation: reliable / transient_local only when every publisher is
            reliable = all(q["reliability"] == "reliable" for q in offered) if offered else True
            latched = bool(offered) and all(q["durability"] == "transient_local"
                                            for q in offered)
            qos = QoSProfile(depth=1000,
                             reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
            self.counts[name] = 0
            if self.with_info:
                def callback(data, info, t=name):
                    self._on(t, data, info.get("received_timestamp"),
                             info.get("source_timestamp"))
            else:
                def callback(data, t=name):
                    self._on(t, data, None, None)
            self.subs[name] = self.node.create_subscription(msg_class, name, callback, qos,
                                                            raw=True)

    def _on(self, topic: str, data: bytes, recv: int | None, sent: int | None) -> None:
        recv = recv or time.time_ns()
        self.writer.write(topic, data, recv, sent or recv)
        if not self.counts[topic]:  # the first message: say when this topic's record starts
            print(f"[record] {topic}: recording from +{time.monotonic() - self.t0:.2f} s",
                  file=sys.stderr, flush=True)
        self.counts[topic] += 1

    def progress(self) -> str:
        return "  ".join(f"{t}: {c}" for t, c in self.counts.items())


def message_class(type_name: str):
    """The Python class of 'pkg/msg/Type'."""
    import importlib

    parts = type_name.split("/")
    if len(parts) != 3:
        raise ValueError(f"not a message type: {type_name!r}")
    return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    from motion_control.bag.writer import BagWriter
    from motion_control.ros.run import StopSignals, close, make_executor

    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog="record", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("topics", nargs="*", help="topics to record (default: the package's)")
    ap.add_argument("-o", "--output", help="bag folder (default rosbag2_<date>-<time>)")
    ap.add_argument("-a", "--all", action="store_true", help="record every topic")
    ap.add_argument("-d", "--max-duration", type=float, default=0.0,
                    help="stop after this many seconds (0: until Ctrl-C)")
    ap.add_argument("--custom-data", action="append", default=[], metavar="KEY=VALUE",
                    help="stored in metadata.yaml's custom_data")
    ap.add_argument("--quiet", action="store_true", help="no progress line")
    args = ap.parse_args(remove_ros_args(argv)[1:])
    out = Path(args.output or datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    custom = dict(kv.split("=", 1) for kv in args.custom_data if "=" in kv)
    try:
        writer = BagWriter(out, custom_data=custom)
    except (FileExistsError, OSError) as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 2
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("recorder")
    executor = make_executor("events")
    executor.add_node(node)
    rec = Recorder(node, writer, None if args.all else (args.topics or list(DEFAULT_TOPICS)))
    t0 = time.monotonic()
    next_discovery = next_progress = 0.0
    with StopSignals() as stop:  # Ctrl-C / SIGTERM end the loop; the bag is then closed
        try:
            while rclpy.ok() and not stop.requested:
                now = time.monotonic()
                if now >= next_discovery:
                    rec.discover()
                    next_discovery = now + 0.5
                if not args.quiet and now >= next_progress:
                    print(f"\r[record] {rec.progress()}", end="", file=sys.stderr, flush=True)
                    next_progress = now + 1.0
                if args.max_duration and now - t0 >= args.max_duration:
                    break
                executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as exc:  # noqa: BLE001
            if rclpy.ok():
                print(f"\nrecord: {type(exc).__name__}: {exc}", file=sys.stderr)
        finally:
            writer.close()
            close(executor, [node])
    if not args.quiet:
        print(f"\r[record] {rec.progress()}", file=sys.stderr)
    print(f"record: {writer.message_count} messages in {out}/")
    return 0


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.record"))
