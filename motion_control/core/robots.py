"""Built-in robots: name -> URDF file, controlled joints and end-effector frame."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class BuiltinRobot:
    """A robot that ships with pybullet_data or with this package."""

    name: str
    urdf: str  # relative to its root (pybullet_data or this package's config/)
    root: str  # "pybullet_data" or "config"
    joints: tuple[str, ...]
    task_frame: str
    home: tuple[float, ...] = ()  # a configuration away from limits and singularities (rad)


BUILTIN_ROBOTS: dict[str, BuiltinRobot] = {
    "iiwa": BuiltinRobot(
        "iiwa",
        "kuka_iiwa/model.urdf",
        "pybullet_data",
        tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8)),
        "lbr_iiwa_link_7",
        (0.0, 0.5, 0.0, -1.0, 0.0, 0.8, 0.0),
    ),
    "panda": BuiltinRobot(
        "panda",
        "franka_panda/panda.urdf",
        "pybullet_data",
        tuple(f"panda_joint{i}" for i in range(1, 8)),
        "panda_grasptarget",
        (0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8),
    ),
    "xarm6": BuiltinRobot(
        "xarm6",
        "xarm/xarm6_robot.urdf",
        "pybullet_data",
        tuple(f"joint{i}" for i in range(1, 7)),
        "link6",
        (0.0, 0.2, -1.6, 0.0, 1.2, 0.0),
    ),
    "pendulum": BuiltinRobot("pendulum", "pendulum.urdf", "config", ("pendulum_joint",), "tip",
                             (0.0,)),
}


def config_dir() -> Path:
    """This package's config/ folder: the source tree's in a checkout (an editable install
    sees edits at once), else the installed share/ copy (colcon, pip)."""
    here = Path(__file__).resolve().parents[2] / "config"
    if (here / "pendulum.urdf").is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("motion_control")) / "config"
    except Exception:  # noqa: BLE001 - no ament index either: report the source path
        return here


def builtin_urdf_path(name: str) -> Path:
    """Absolute path of a built-in robot's URDF file."""
    robot = BUILTIN_ROBOTS[name]
    if robot.root == "pybullet_data":
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / robot.urdf
    return config_dir() / robot.urdf


def resolve_urdf_path(path: str) -> Path:
    """A URDF path, with ``~`` and environment variables expanded."""
    return Path(os.path.expandvars(os.path.expanduser(path)))
