"""``record``: record topics to a bag in rosbag2's MCAP layout, with ``ros2 bag record``'s habits.

  record -o run1 /joint_states /effort_controller/commands
  record -a --max-duration 10
  record                      # the controller's and the sim's topics

Subscribes as serialized messages (nothing is deserialized) and takes them in batches: no
executor wakes for each message; every 10 ms the recording loop takes what each topic's
reader holds, with its message info (the publish time stored is the publisher's). Between
takes the middleware keeps up to 5,000 messages per topic; a take that finds a queue full says
that older messages may be lost. ``--priority idle`` runs the recording loop at SCHED_IDLE,
on a core nothing else wants (the middleware's threads keep their priority): a control loop on
the same machine keeps more of its rate, but on a machine kept busy the recorder falls behind
and is as slow to stop. It subscribes once discovery has settled (the nodes it sees unchanged
for 0.5 s, at most 2 s), so that the middleware's port health checks for the participants it
finds do not stall its first messages. A line on stderr shows the count per topic. Ctrl-C or
SIGTERM finish the bag cleanly; after a SIGKILL the bag reads up to its last complete chunk.

Beside a 1 kHz loop, the controller's ``record_bag`` parameter records the same topics from
inside its process, without the middleware reader this process is (README, Bags).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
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
TAKE_PERIOD = 0.01  # s between two takes of every topic's queue
#: before subscribing, the nodes seen must stay the same this long (s), or ``SETTLE_LIMIT`` pass
SETTLE_QUIET = 0.5
SETTLE_LIMIT = 2.0
#: messages a topic's reader queue holds between takes (5 s at 1 kHz): Fast DDS keeps at most
#: 5,000 samples in a reader whatever depth is asked for (a depth of 10,000 kept 5,000)
DEPTH = 5_000


class Recorder:
    """Subscribes (raw) to topics as their types become known; ``take()`` writes what they hold.

    The subscriptions are taken from directly, so ``node`` must not be spun by an executor
    (an executor would hand the messages to the subscriptions' callbacks, which drop them).
    """

    def __init__(self, node, writer, topics: list[str] | None,
                 say: Callable[[str], None] | None = None) -> None:
        self.node = node
        self.say = say or _to_stderr  # one line about a topic (the controller: its logger)
        self.writer = writer
        self.wanted = topics  # None: all
        self.subs: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.full: dict[str, int] = {}  # topic -> takes that found its queue full
        self.t0 = time.monotonic()  # when recording began: each topic's start is told from it

    def discover(self) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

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
                self.say(f"skipping {name}: type {type_name} not installed ({exc})")
                self.subs[name] = None
                continue
            offered, type_hash = offered_qos(self.node, name)
            self.writer.add_topic(name, type_name, offered, type_hash)
            # rosbag2's adaptation: reliable / transient_local only when every publisher is
            reliable = all(q["reliability"] == "reliable" for q in offered) if offered else True
            latched = bool(offered) and all(q["durability"] == "transient_local"
                                            for q in offered)
            qos = QoSProfile(depth=DEPTH,
                             reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
            self.counts[name] = 0
            self.subs[name] = self.node.create_subscription(msg_class, name, _unused, qos,
                                                            raw=True)

    def take(self) -> int:
        """Write every message the topics' queues hold (receive time as log time, the
        publisher's source time as publish time); return how many."""
        total = 0
        for topic, sub in self.subs.items():
            if sub is None:
                continue
            batch = []
            with sub.handle:
                while (got := sub.handle.take_message(sub.msg_type, True)) is not None:
                    data, info = got
                    recv = info["received_timestamp"] or time.time_ns()
                    batch.append((data, recv, info["source_timestamp"] or recv))
            if not batch:
                continue
            self.writer.write_batch(topic, batch)
            n = len(batch)
            if not self.counts[topic]:  # the first message: say when this topic's record starts
                self.say(f"{topic}: recording from +{time.monotonic() - self.t0:.2f} s")
            if n >= DEPTH:
                self.full[topic] = self.full.get(topic, 0) + 1
                if self.full[topic] == 1:
                    self.say(f"{topic}: its queue of {DEPTH} messages was full: older "
                             "messages may be lost (the recorder fell behind: record fewer "
                             "topics, or without --priority idle on a machine this busy)")
            self.counts[topic] += n
            total += n
        return total

    def progress(self) -> str:
        return "  ".join(f"{t}: {c}" for t, c in self.counts.items())


def offered_qos(node, topic: str) -> tuple[list[dict], str]:
    """What ``topic``'s publishers offer, as rosbag2 stores it: their QoS profiles and the
    first one's type hash ('' with no publisher)."""
    from motion_control.bag.qos import profile_dict

    pubs = node.get_publishers_info_by_topic(topic)
    return ([profile_dict(p.qos_profile) for p in pubs],
            str(getattr(pubs[0], "topic_type_hash", "")) if pubs else "")


def _to_stderr(line: str) -> None:
    print(f"\n[record] {line}", file=sys.stderr, flush=True)


def _unused(_msg) -> None:
    """The subscriptions' callback: never called, nothing spins the recorder's node."""


def wait_for_discovery(node, stop=None, quiet: float = SETTLE_QUIET,
                       limit: float = SETTLE_LIMIT) -> set[tuple[str, str]]:
    """Wait until the nodes ``node`` sees have not changed for ``quiet`` s (at most ``limit``
    s, or until ``stop.requested``); return them as (namespace, name).

    Why: Fast DDS opens a newly discovered participant's shared-memory ports from its discovery
    thread, and an idle port's health check sleeps there for a third of its 1 s timeout while
    holding a lock the receive thread needs. With readers already matched, 333 ms of messages
    then overflow the recorder's port (512 messages) and are lost inside the middleware. It
    happened about once in 40 starts against a running 1 kHz loop. Subscribing once discovery
    has settled puts that stall before any data flows."""
    start = last_change = time.monotonic()
    seen: set[tuple[str, str]] = set()
    while not (stop is not None and stop.requested):
        now = time.monotonic()
        names = {(ns, n) for n, ns in node.get_node_names_and_namespaces()}
        if names != seen:
            seen, last_change = names, now
        if now - last_change >= quiet or now - start >= limit:
            break
        time.sleep(0.05)
    return seen


def idle_priority() -> str:
    """Put the calling thread at SCHED_IDLE, the lowest CPU priority: it runs only on a core
    nothing else wants. Return '' or why the system refused (then it stays as it was).

    Threads it starts inherit the policy; the middleware's threads, started before, keep
    theirs. Going back needs a privilege (RLIMIT_NICE), so there is no way back."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError) as exc:
        return str(exc) or type(exc).__name__
    return ""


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
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    from motion_control.bag.writer import BagWriter
    from motion_control.ros.run import StopSignals, close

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
    ap.add_argument("--priority", choices=("normal", "idle"), default="normal",
                    help="CPU priority of the recording loop: normal (the default) or idle "
                         "(SCHED_IDLE: it runs only on a core nothing else wants, so it never "
                         "takes one from a control loop; but on a machine kept busy it falls "
                         "behind, loses messages (and says so) and takes as long to stop)")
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
    # Nothing spins this node (its subscriptions are taken from directly), so it offers no
    # services that would never answer: no parameter services, no ~/get_type_description.
    node = rclpy.create_node("recorder", start_parameter_services=False, parameter_overrides=[
        Parameter("start_type_description_service", value=False)])
    if args.priority == "idle":  # after the node: the middleware's threads keep their priority
        refused = idle_priority()
        if refused:
            print(f"[record] the system refused the idle CPU priority ({refused}): recording "
                  "at normal priority", file=sys.stderr, flush=True)
    rec = Recorder(node, writer, None if args.all else (args.topics or list(DEFAULT_TOPICS)))
    next_discovery = next_progress = 0.0
    with StopSignals() as stop:  # Ctrl-C / SIGTERM end the loop; the bag is then closed
        try:
            wait_for_discovery(node, stop)
            t0 = rec.t0 = time.monotonic()  # --max-duration counts from the subscriptions
            while rclpy.ok() and not stop.requested:
                now = time.monotonic()
                if now >= next_discovery:
                    rec.discover()
                    next_discovery = now + 0.5
                rec.take()
                if not args.quiet and now >= next_progress:
                    print(f"\r[record] {rec.progress()}", end="", file=sys.stderr, flush=True)
                    next_progress = now + 1.0
                if args.max_duration and now - t0 >= args.max_duration:
                    break
                time.sleep(TAKE_PERIOD)
            rec.take()  # what arrived during the last sleep
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception as exc:  # noqa: BLE001
            if rclpy.ok():
                print(f"\nrecord: {type(exc).__name__}: {exc}", file=sys.stderr)
        finally:
            writer.close()
            close(None, [node])
    if not args.quiet:
        print(f"\r[record] {rec.progress()}", file=sys.stderr)
    for topic, times in rec.full.items():
        print(f"[record] {topic}: its queue was found full {times} time(s): messages may be "
              "missing", file=sys.stderr)
    print(f"record: {writer.message_count} messages in {out}/")
    return 0


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.record"))
