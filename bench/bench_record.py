"""Recording the controller's and the sim's topics during a 1 kHz lockstep run: messages lost
(gaps in the 1 ms state stamps, commands vs states) and the loop rate with recording as a
ratio to the loop rate without it, in the same run.

Run: python bench/bench_record.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from bench_ros_loop import lockstep
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from motion_control.bag.reader import read_bag
from motion_control.core import parameters


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    bare = lockstep(args.seconds, "events", [])
    with tempfile.TemporaryDirectory() as tmp:
        bag_dir = str(Path(tmp) / "bench_bag")
        rec = lockstep(args.seconds, "events", [], record_to=bag_dir)
        bag = read_bag(bag_dir)
        stamps = np.array([s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in
                           (deserialize_message(m.data, JointState)
                            for m in bag.on("/joint_states"))])
        distinct = np.unique(stamps)
        gaps = int(np.sum(np.diff(distinct) != 1_000_000))
        expected_states = int((distinct[-1] - distinct[0]) // 1_000_000) + 1
        ref_stamps = np.unique([r.header.stamp.sec * 10**9 + r.header.stamp.nanosec for r in
                                (deserialize_message(m.data, JointState)
                                 for m in bag.on("/motion_controller/reference"))])
        # ~/reference on every monitor_every-th command (the default, 10: every 10 ms)
        every = parameters.defaults(parameters.NODE)["monitor_every"]
        ref_gaps = int(np.sum(np.diff(ref_stamps) != every * 1_000_000))
        late = int((ref_stamps[0] - distinct[0]) // 1_000_000)
        n_cmd = len(bag.on("/effort_controller/commands"))
    print(f"lockstep without recording: {bare['rate']:.0f} it/s; with recording "
          f"{rec['rate']:.0f} it/s: ratio {rec['rate'] / bare['rate']:.2f}")
    print(f"recorded {len(bag.messages)} messages: /joint_states {len(distinct)} distinct stamps "
          f"of {expected_states} steps ({expected_states - len(distinct)} lost, {gaps} gaps); "
          f"~/reference {len(ref_stamps)} stamps (every {every} ms), {ref_gaps} gaps after the "
          f"first; the first state "
          f"and the first reference recorded are {abs(late)} steps apart (DDS discovery); "
          f"commands {n_cmd}")


if __name__ == "__main__":
    main()
