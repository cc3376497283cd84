"""Conversions between ROS messages and the pure types (messages only; no node, no rclpy spin)."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from trajectory_msgs.msg import JointTrajectory

from motion_control.trajectory import Point


def stamp_to_sec(stamp: Time) -> float:
    """A builtin_interfaces/Time as seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float) -> Time:
    """Seconds as a builtin_interfaces/Time."""
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def trajectory_points(msg: JointTrajectory) -> list[Point]:
    """The message's points as Points (validation happens in trajectory.validate)."""
    return [Point(p.positions, p.velocities, p.accelerations,
                  p.time_from_start.sec + p.time_from_start.nanosec * 1e-9) for p in msg.points]
