"""QoS profiles as rosbag2 writes them (metadata.yaml v9 lists, MCAP channel YAML strings)."""

from __future__ import annotations

from typing import Any

import yaml

INFINITE = {"sec": 9223372036, "nsec": 854775807}


def _duration(d) -> dict[str, int]:
    ns = d.nanoseconds if hasattr(d, "nanoseconds") else int(d)
    if ns <= 0 or ns >= 9223372036854775807:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def profile_dict(qos) -> dict[str, Any]:
    """An rclpy QoSProfile (as discovery reports it) as rosbag2's YAML mapping."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, ReliabilityPolicy

    def name(enum, value) -> str:
        try:
            return enum(int(value)).name.lower()
        except ValueError:
            return "unknown"

    return {
        "history": name(HistoryPolicy, qos.history),
        "depth": int(qos.depth),
        "reliability": name(ReliabilityPolicy, qos.reliability),
        "durability": name(DurabilityPolicy, qos.durability),
        "deadline": _duration(qos.deadline),
        "lifespan": _duration(qos.lifespan),
        "liveliness": name(LivelinessPolicy, qos.liveliness),
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def profiles_yaml(profiles: list[dict[str, Any]]) -> str:
    """The channel-metadata form: the list as a YAML string."""
    return yaml.safe_dump(profiles, sort_keys=False) if profiles else ""
