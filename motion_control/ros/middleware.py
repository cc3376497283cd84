"""The package's Fast DDS profile (config/fastdds_profile.xml), handed to Fast DDS by the
nodes that carry the step path when the user has configured none of their own."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from motion_control.core.robots import config_dir

PROFILE_FILE = "fastdds_profile.xml"
#: the variable Fast DDS 2.x (Jazzy) reads; Fast DDS 3.x reads the second as well
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: files Fast DDS loads from the working directory when no variable names one
CWD_PROFILES = ("DEFAULT_FASTRTPS_PROFILES.xml", "DEFAULT_FASTDDS_PROFILES.xml")
#: RMW implementations built on Fast DDS; an unset RMW_IMPLEMENTATION is Jazzy's default, one
FASTDDS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")


def profile_path() -> Path:
    """The package's profile file (source tree or installed share/)."""
    return config_dir() / PROFILE_FILE


def chosen_profile(environ: Mapping[str, str], cwd: Path) -> Path | None:
    """The package's profile if Fast DDS is the RMW and the user has no profile of their own
    (a profile variable set, a default profile file in ``cwd``, or ``SKIP_DEFAULT_XML``) and
    the file is there; else None: the user's configuration is left exactly as it is."""
    if (environ.get("RMW_IMPLEMENTATION") or FASTDDS_RMWS[0]) not in FASTDDS_RMWS:
        return None
    if any(environ.get(v) for v in PROFILE_VARIABLES) or environ.get("SKIP_DEFAULT_XML"):
        return None
    if any((cwd / name).is_file() for name in CWD_PROFILES):
        return None
    path = profile_path()
    return path if path.is_file() else None  # an install without it: Fast DDS as it comes


def use_package_profile() -> Path | None:
    """Before rclpy.init: point Fast DDS at the package's profile when chosen_profile() picks
    it (this process's environment, and so its children's); the profile used, or None."""
    path = chosen_profile(os.environ, Path.cwd())
    if path is not None:
        os.environ[PROFILE_VARIABLES[0]] = str(path)
    return path
