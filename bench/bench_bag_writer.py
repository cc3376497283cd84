"""µs per message written to an MCAP file: the package's McapWriter (a batch at a time, as the
recorder hands it a take) against mcap's own Writer (one call per message), the baseline,
interleaved in this run. The messages are the sim's: a 7-joint sensor_msgs/JointState (CDR,
356 bytes) on one channel and a Float64MultiArray command on another, alternating in batches
of ``--batch`` (a 10 ms take at 1 kHz holds ~10 of each), zstd chunks of 128 KiB, into memory.

Run: python bench/bench_bag_writer.py [--messages 100000] [--batch 10] [--rounds 5]
"""

from __future__ import annotations

import argparse
import io
import statistics
import time

from mcap.writer import CompressionType, Writer
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.bag.mcap_writer import McapWriter
from motion_control.bag.writer import CHUNK_SIZE


def messages(n: int) -> list[tuple[int, bytes, int, int]]:
    """(channel 1 or 2, data, log ns, publish ns) × n, states and commands alternating."""
    out = []
    for k in range(n):
        if k % 2 == 0:
            js = JointState(name=[f"iiwa_joint_{i}" for i in range(1, 8)],
                            position=[0.1 * k % 1.0] * 7, velocity=[0.2] * 7, effort=[0.3] * 7)
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
            out.append((1, serialize_message(js), 10**18 + k * 1000, 10**18 + k * 1000 - 7))
        else:
            cmd = Float64MultiArray(data=[float(k)] * 7)
            out.append((2, serialize_message(cmd), 10**18 + k * 1000, 10**18 + k * 1000 - 7))
    return out


def start(w) -> None:
    w.start(profile="ros2", library="bench")
    for name in ("/joint_states", "/effort_controller/commands"):
        schema = w.register_schema(name, "ros2msg", b"")
        w.register_channel(name, "cdr", schema, {})


def theirs(msgs) -> float:
    """mcap.Writer, one add_message per message; return µs per message."""
    w = Writer(io.BytesIO(), chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
    start(w)
    seq = {1: 0, 2: 0}
    t = time.perf_counter()
    for ch, data, log, pub in msgs:
        w.add_message(ch, log_time=log, data=data, publish_time=pub, sequence=seq[ch])
        seq[ch] += 1
    w.finish()
    return (time.perf_counter() - t) / len(msgs) * 1e6


def ours(msgs, batch: int) -> float:
    """McapWriter, one add_messages per batch of one channel; return µs per message."""
    w = McapWriter(io.BytesIO(), CHUNK_SIZE)
    start(w)
    batches, k = [], 0
    while k < len(msgs):  # ``batch`` states, then ``batch`` commands, ...
        for ch in (1, 2):
            batches.append((ch, [(d, lg, p) for c, d, lg, p in msgs[k:k + 2 * batch] if c == ch]))
        k += 2 * batch
    t = time.perf_counter()
    for ch, b in batches:
        w.add_messages(ch, b)
    w.finish()
    return (time.perf_counter() - t) / len(msgs) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--messages", type=int, default=100_000)
    ap.add_argument("--batch", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    msgs = messages(args.messages)
    a, b = [], []
    for _ in range(args.rounds):
        a.append(theirs(msgs))
        b.append(ours(msgs, args.batch))
    ta, tb = statistics.median(a), statistics.median(b)
    print(f"mcap.Writer (baseline): {ta:.2f} µs/message; McapWriter, batches of {args.batch}: "
          f"{tb:.2f} µs/message = {tb / ta:.2f} × the baseline "
          f"({args.rounds} interleaved rounds of {args.messages} messages, medians)")


if __name__ == "__main__":
    main()
