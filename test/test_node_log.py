"""NodeLog: a node's logger at the cost of one rcutils call writes what rclpy's logger writes
(real rclpy: the /rosout messages of both, side by side)."""

from __future__ import annotations

import sys
import time

import rclpy
from rcl_interfaces.msg import Log
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from motion_control.ros.node_log import NodeLog

from ros_helpers import fresh_domain


def test_node_log_writes_the_rosout_message_rclpy_writes():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=fresh_domain())
    try:
        node = rclpy.create_node("talker", context=ctx)
        probe = rclpy.create_node("probe", context=ctx)
        got: list[Log] = []
        probe.create_subscription(Log, "/rosout", got.append, QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        fast = NodeLog(node.get_logger())

        def caller() -> list[int]:
            lines = [sys._getframe().f_lineno + 1]
            node.get_logger().warning("the same words")
            lines.append(sys._getframe().f_lineno + 1)
            assert fast.warning("the same words") is True
            lines.append(sys._getframe().f_lineno + 1)
            assert fast.info("an info") is True
            assert fast.debug("below the logger's level") is False  # INFO by default
            return lines

        lines = caller()
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(probe)
        end = time.monotonic() + 10
        while len([m for m in got if m.name == "talker"]) < 3 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        ex.shutdown(timeout_sec=1.0)
        mine = [m for m in got if m.name == "talker"]
        assert len(mine) == 3, [m.msg for m in got]
        rclpys, ours, info = mine
        for field in ("name", "level", "msg", "function", "file"):
            assert getattr(ours, field) == getattr(rclpys, field), field
        assert ours.function == "caller" and ours.file.endswith("test_node_log.py")
        assert (rclpys.line, ours.line, info.line) == tuple(lines)
        assert ours.level == Log.WARN and info.level == Log.INFO and info.msg == "an info"
        assert repr(fast) == "NodeLog('talker')"
    finally:
        rclpy.try_shutdown(context=ctx)
