"""A bare two-process ping-pong with the loop's message types, executor and QoS.

ping: publishes a 7-joint JointState, waits for the Float64MultiArray answer, repeats.
pong: answers each JointState at once with a 7-value Float64MultiArray.
  python bench/pingpong.py pong & python bench/pingpong.py ping --seconds 5
ping prints one line: iterations/s and the median round trip in µs.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.ros.run import close, make_executor

NAMES = [f"j{i}" for i in range(7)]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("role", choices=["ping", "pong"])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--executor", default="events")
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node(f"bench_{args.role}")
    ex = make_executor(args.executor)
    ex.add_node(node)
    try:
        if args.role == "pong":
            pub = node.create_publisher(Float64MultiArray, "/bench/commands", 10)
            reply = Float64MultiArray(data=[0.0] * 7)
            node.create_subscription(JointState, "/bench/joint_states",
                                     lambda m: pub.publish(reply), 10)
            end = time.monotonic() + 120  # bounded even if ping never comes
            while rclpy.ok() and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.1)
            return 0
        pub = node.create_publisher(JointState, "/bench/joint_states", 10)
        rtt: list[float] = []
        state = {"sent": 0.0, "n": 0}
        msg = JointState(name=NAMES, position=[0.0] * 7, velocity=[0.0] * 7, effort=[0.0] * 7)

        def send():
            state["sent"] = time.perf_counter()
            pub.publish(msg)

        def on_reply(_):
            rtt.append(time.perf_counter() - state["sent"])
            state["n"] += 1
            send()

        node.create_subscription(Float64MultiArray, "/bench/commands", on_reply, 10)
        end = time.monotonic() + 20
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        t_warm = time.monotonic() + 1.0
        send()
        while time.monotonic() < t_warm:  # warm up; a lost message is re-sent after 0.1 s
            ex.spin_once(timeout_sec=0.1)
        n0, t0 = state["n"], time.monotonic()
        last = n0
        while time.monotonic() - t0 < args.seconds:
            ex.spin_once(timeout_sec=0.1)
            if state["n"] == last:
                send()
            last = state["n"]
        rate = (state["n"] - n0) / (time.monotonic() - t0)
        print(f"{rate:.1f} {np.median(rtt[-int(rate * args.seconds):]) * 1e6:.1f}")
        return 0
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        return 0
    finally:
        close(ex, [node])


if __name__ == "__main__":
    sys.exit(main())
