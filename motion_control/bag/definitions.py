"""Complete message definitions in rosbag2's ``ros2msg`` encoding, from the ament index.

The root .msg text comes first; every dependency follows once, depth first in sorted order,
after a line of 80 '=' and a line 'MSG: <type as the field names it>' — as rosbag2's
LocalMessageDefinitionSource writes them.
"""

from __future__ import annotations

import re
from pathlib import Path

FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
              "int32", "uint32", "int64", "uint64", "string"}
DELIMITER = "=" * 80 + "\n"


class DefinitionError(LookupError):
    """A message type whose .msg file is not installed."""


def msg_path(type_name: str) -> Path:
    """share/<pkg>/msg/<Type>.msg for 'pkg/msg/Type' or 'pkg/Type'."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    parts = type_name.split("/")
    if len(parts) == 2:
        pkg, ns, name = parts[0], "msg", parts[1]
    elif len(parts) == 3:
        pkg, ns, name = parts
    else:
        raise DefinitionError(f"not a message type name: {type_name!r}")
    try:
        share = Path(get_package_share_directory(pkg))
    except PackageNotFoundError as exc:
        raise DefinitionError(f"package {pkg!r} of {type_name} is not installed") from exc
    path = share / ns / f"{name}.msg"
    if not path.is_file():
        raise DefinitionError(f"no .msg file for {type_name} ({path})")
    return path


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text, as written, sorted (rosbag2's std::set)."""
    deps = set()
    for m in FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def full_text(type_name: str) -> str:
    """The complete ros2msg definition of ``type_name`` (e.g. 'sensor_msgs/msg/JointState')."""
    seen: set[str] = set()

    def walk(name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionError(f"definition of {type_name} nests too deeply")
        text = msg_path(name).read_text()
        out = text
        for dep in dependencies(text, name.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + walk(dep, depth - 1)
        return out

    return walk(type_name, 50)
