"""``param``: get, set, describe and list a node's parameters without the ros2 CLI.

  param list /motion_controller
  param get /motion_controller controller
  param set /motion_controller controller pd_plus
  param describe /motion_controller natural_frequency

The same services and the same output as ``ros2 param get|set|describe|list``: a value is
read as YAML (``20`` an integer, ``20.0`` a double, ``[1.0, 2.0]`` an array), a refusal prints
``Setting parameter failed: <the node's reason>``. Exit codes: 0 done, 1 refused / not found /
no answer, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import sys

from motion_control.cli import help_text

TYPE_NAMES = {1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array",
              6: "boolean array", 7: "integer array", 8: "double array", 9: "string array"}
GET_LABELS = {1: ("Boolean value is:", "bool_value"), 2: ("Integer value is:", "integer_value"),
              3: ("Double value is:", "double_value"), 4: ("String value is:", "string_value"),
              5: ("Byte values are:", "byte_array_value"),
              6: ("Boolean values are:", "bool_array_value"),
              7: ("Integer values are:", "integer_array_value"),
              8: ("Double values are:", "double_array_value"),
              9: ("String values are:", "string_array_value")}


class ParamError(Exception):
    """What to print on stderr before exiting 1."""


def call(node, srv_type, service: str, request, timeout: float):
    """The response of one service call, bounded by ``timeout`` (ParamError otherwise)."""
    import rclpy

    client = node.create_client(srv_type, service)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            raise ParamError(f"Node not found (no service {service} after {timeout:g} s)")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        if not future.done():
            raise ParamError(f"no answer from {service} within {timeout:g} s")
        return future.result()
    finally:
        node.destroy_client(client)


def value_text(value) -> tuple[str, object]:
    """(label, value) as ``ros2 param get`` prints a ParameterValue."""
    if value.type not in GET_LABELS:
        return "Parameter not set.", None
    label, field = GET_LABELS[value.type]
    v = getattr(value, field)
    return label, list(v) if value.type >= 5 else v


def get(node, target: str, name: str, timeout: float) -> str:
    from rcl_interfaces.srv import GetParameters

    res = call(node, GetParameters, f"{target}/get_parameters",
               GetParameters.Request(names=[name]), timeout)
    if not res.values or res.values[0].type == 0:
        raise ParamError("Parameter not set")
    label, v = value_text(res.values[0])
    return f"{label} {v}"


def set_(node, target: str, name: str, text: str, timeout: float) -> str:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import get_parameter_value

    p = Parameter(name=name, value=get_parameter_value(string_value=text))
    res = call(node, SetParameters, f"{target}/set_parameters",
               SetParameters.Request(parameters=[p]), timeout)
    r = res.results[0]
    if not r.successful:
        raise ParamError("Setting parameter failed" + (f": {r.reason}" if r.reason else ""))
    return "Set parameter successful" + (f": {r.reason}" if r.reason else "")


def describe(node, target: str, name: str, timeout: float) -> str:
    from rcl_interfaces.srv import DescribeParameters

    res = call(node, DescribeParameters, f"{target}/describe_parameters",
               DescribeParameters.Request(names=[name]), timeout)
    if not res.descriptors or res.descriptors[0].type == 0:
        raise ParamError(f"Parameter not declared: {name}")
    d = res.descriptors[0]
    lines = [f"Parameter name: {d.name}", f"  Type: {TYPE_NAMES.get(d.type, d.type)}"]
    if d.description:
        lines.append(f"  Description: {d.description}")
    lines.append("  Constraints:")
    if d.read_only:
        lines.append("    Read only: true")
    if d.dynamic_typing:
        lines.append("    Dynamic typing: true")
    for r in list(d.floating_point_range) + list(d.integer_range):
        lines += [f"    Min value: {r.from_value}", f"    Max value: {r.to_value}"]
        if r.step:
            lines.append(f"    Step: {r.step}")
    if d.additional_constraints:
        lines.append(f"    Additional constraints: {d.additional_constraints}")
    return "\n".join(lines)


def list_(node, target: str, timeout: float) -> str:
    from rcl_interfaces.srv import ListParameters

    res = call(node, ListParameters, f"{target}/list_parameters", ListParameters.Request(),
               timeout)
    return "\n".join(f"  {n}" for n in sorted(res.result.names))


def absolute(name: str) -> str:
    return name if name.startswith("/") else "/" + name


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog="param", description=help_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="verb", required=True)
    for verb, extra in (("get", ["name"]), ("set", ["name", "value"]),
                        ("describe", ["name"]), ("list", [])):
        p = sub.add_parser(verb)
        p.add_argument("node", help="node name, e.g. /motion_controller")
        p.add_argument("--timeout", type=float, default=5.0,
                       help="s to wait for the node's parameter services and their answer")
        for e in extra:
            p.add_argument(e)
    args = ap.parse_args(remove_ros_args(argv)[1:])
    target = absolute(args.node)
    rclpy.init(args=argv)
    node = rclpy.create_node("param_cli", start_parameter_services=False)
    try:
        if args.verb == "get":
            out = get(node, target, args.name, args.timeout)
        elif args.verb == "set":
            out = set_(node, target, args.name, args.value, args.timeout)
        elif args.verb == "describe":
            out = describe(node, target, args.name, args.timeout)
        else:
            out = list_(node, target, args.timeout)
        print(out)
        return 0
    except ParamError as exc:
        print(exc, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.param"))
