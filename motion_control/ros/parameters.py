"""A node's parameters declared from its schema (motion_control.core.parameters): one
ParameterDescriptor per parameter with its description, range and constraints."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from motion_control.core.parameters import Param

INT64_MAX = 2**63 - 1


def descriptor(p: Param) -> ParameterDescriptor:
    """What ``ros2 param describe`` shows for ``p``."""
    d = ParameterDescriptor(
        name=p.name,
        description=p.description + (f" [{p.unit}]" if p.unit else ""),
        read_only=p.read_only,
        dynamic_typing=p.kind in ("double", "doubles"),  # -p x:=1 is an int
    )
    constraints = [c for c in (p.range_text().replace("\\|", "|"), p.constraint) if c]
    constraints.append("read-only: set at start" if p.read_only else "applied at the next state")
    d.additional_constraints = "; ".join(constraints)
    if p.kind in ("double", "doubles") and (p.low is not None or p.high is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if p.low is None else float(p.low),
            to_value=math.inf if p.high is None else float(p.high))]
    if p.kind == "int" and (p.low is not None or p.high is not None):
        d.integer_range = [IntegerRange(
            from_value=-INT64_MAX if p.low is None else int(p.low),
            to_value=INT64_MAX if p.high is None else int(p.high), step=1)]
    return d


def declare(node: Node, params: Iterable[Param]) -> dict[str, Any]:
    """Declare every parameter on ``node``; name → value (overrides applied)."""
    values = {}
    for p in params:
        if p.kind == "strings":  # an empty default has no type: declare it typed, unset
            node.declare_parameter(p.name, Parameter.Type.STRING_ARRAY, descriptor(p))
            try:
                values[p.name] = list(node.get_parameter(p.name).value)
            except ParameterUninitializedException:
                values[p.name] = []
        else:
            values[p.name] = node.declare_parameter(p.name, p.default, descriptor(p)).value
    return values
