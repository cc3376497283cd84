"""``replay``: publish a bag's messages with their original timing, as ``ros2 bag play`` does.

  replay run1                       # original timing
  replay run1 --rate 2 --loop --topics /joint_states /motion_controller/joint_trajectory
  replay run1 --clock               # also publish /clock from the bag's times
  replay run1 --fast                # as fast as the subscribers keep up (reliable, keep-all)

Exit codes: 0 done, 2 a bag that cannot be read or holds a type that is not installed.
"""

from __future__ import annotations

import argparse
import sys
import time

from motion_control.bag.reader import BagError, read_bag
from motion_control.cli import help_text
from motion_control.cli.record import message_class
from motion_control.ros.run import StopSignals, wait_for_subscribers

#: --fast publishes reliably with KEEP_ALL: a slow reader makes Fast DDS refuse a sample after
#: its blocking time ("cannot publish data"), which crashed the replay; it now waits and retries
BACKPRESSURE_LIMIT = 5.0  # s a reader may stall the replay before it gives up
#: s to wait for subscribers before the first message. Discovery between two processes took
#: 0.7-1.1 s from the replay's start on a 2-core machine with two CPU burners, but 3.5-3.7 s in
#: 5 runs of 12 (most likely a lost discovery message waiting for Fast DDS's next
#: announcement, ~3 s on): a wait of 2 s then lost the first 400-500 of 700 states to a
#: subscriber that was already up.
WAIT = 8.0


def publish(pub, msg, stop) -> None:
    """``pub.publish(msg)``, retried while a reliable reader is slow to acknowledge."""
    from rclpy._rclpy_pybind11 import RCLError

    end = time.monotonic() + BACKPRESSURE_LIMIT
    while True:
        try:
            pub.publish(msg)
            return
        except RCLError:
            if stop.requested:
                return
            if time.monotonic() > end:
                raise RuntimeError(f"a reader of {pub.topic_name} acknowledged nothing for "
                                   f"{BACKPRESSURE_LIMIT:g} s") from None
            time.sleep(0.005)


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args
    from rosgraph_msgs.msg import Clock

    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog="replay", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("--rate", type=float, default=1.0, help="speed factor (2: twice as fast)")
    ap.add_argument("--loop", action="store_true", help="start again at the end")
    ap.add_argument("--topics", nargs="+", help="only these topics")
    ap.add_argument("--clock", action="store_true", help="publish /clock from the bag's times")
    ap.add_argument("--fast", action="store_true",
                    help="no timing: publish as fast as the subscribers take the messages")
    ap.add_argument("--wait", type=float, default=WAIT,
                    help="s to wait for a subscriber on every topic before starting "
                         f"(default {WAIT:g}; 0: start at once)")
    args = ap.parse_args(remove_ros_args(argv)[1:])
    if not args.rate > 0:
        print("replay: --rate must be > 0", file=sys.stderr)
        return 2
    try:
        bag = read_bag(args.bag)
        topics = {t: ty for t, ty in bag.topics.items()
                  if args.topics is None or t in args.topics}
        classes = {}
        for t, ty in topics.items():
            try:
                classes[t] = message_class(ty)
            except (ImportError, AttributeError, ValueError) as exc:
                raise BagError(f"topic {t} has type {ty!r}, which is not installed here "
                               f"({exc})") from None
    except BagError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    if bag.truncated:
        print(f"replay: {args.bag} ends early (recorder killed?): replaying the "
              f"{len(bag.messages)} complete messages", file=sys.stderr)
    messages = [m for m in bag.messages if m.topic in topics]
    if not messages:
        print("replay: nothing to replay", file=sys.stderr)
        return 0
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("replay")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    if args.fast:
        qos = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                         reliability=ReliabilityPolicy.RELIABLE)
    pubs = {t: node.create_publisher(classes[t], t, qos) for t in topics}
    clock = node.create_publisher(Clock, "/clock", 10) if args.clock else None
    with StopSignals() as stop:  # Ctrl-C ends the replay between two messages
        try:
            if wait_for_subscribers(node, list(pubs.values()), args.wait,
                                    lambda: stop.requested):
                # a writer sees a reader before the reader has matched it: let discovery settle,
                # or the first messages are dropped (ros2 bag play has --delay for this)
                end = time.monotonic() + 0.3
                while time.monotonic() < end:
                    rclpy.spin_once(node, timeout_sec=0.05)
            elif args.wait > 0 and not stop.requested:
                alone = [t for t, p in pubs.items() if not p.get_subscription_count()]
                print(f"replay: no subscriber on {', '.join(alone)} after {args.wait:g} s; "
                      "publishing anyway (--wait S waits longer)", file=sys.stderr)
            while True:
                t_bag0, t_wall0 = messages[0].log_time, time.monotonic()
                for m in messages:
                    if stop.requested:
                        return 0
                    if not args.fast:
                        due = t_wall0 + (m.log_time - t_bag0) * 1e-9 / args.rate
                        delay = due - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                    if clock is not None:
                        c = Clock()
                        c.clock.sec, c.clock.nanosec = divmod(m.log_time, 1_000_000_000)
                        clock.publish(c)
                    publish(pubs[m.topic], m.data, stop)
                if not args.loop or stop.requested:
                    break
            from rclpy.duration import Duration

            for pub in pubs.values():  # a writer destroyed early drops its unacknowledged samples
                pub.wait_for_all_acked(Duration(seconds=2.0))
            print(f"replay: published {len(messages)} messages on {len(pubs)} topics")
            return 0
        except (KeyboardInterrupt, ExternalShutdownException):
            return 0
        except RuntimeError as exc:
            print(f"replay: {exc}", file=sys.stderr)
            return 1
        finally:
            node.destroy_node()
            rclpy.try_shutdown()


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.replay"))
