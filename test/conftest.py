"""Shared fixtures. Every test run keeps DDS on this machine with its own domain id."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))

from motion_control.core.model import RobotModel  # noqa: E402
from motion_control.core.robots import BUILTIN_ROBOTS


class Log:
    """A logger that keeps its lines (info, warning, error), for the in-process cores."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, m):
        self.lines.append(("info", m))

    def warning(self, m):
        self.lines.append(("warning", m))

    def error(self, m):
        self.lines.append(("error", m))

    def has(self, level: str, text: str) -> bool:
        return any(lv == level and text in m for lv, m in self.lines)


# A configuration of the iiwa away from singularities and joint limits, with real gravity load.
IIWA_Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)


@pytest.fixture(scope="session")
def iiwa() -> RobotModel:
    return RobotModel.from_builtin("iiwa")


@pytest.fixture(scope="session")
def pendulum() -> RobotModel:
    return RobotModel.from_builtin("pendulum")


def _interrupt(signum, frame):
    """SIGTERM (a CI timeout, a killed job) ends the run as Ctrl-C does: pytest then tears the
    fixtures down, so no_process_left_behind stops the nodes (they run in sessions of their
    own: a terminated pytest left a lockstep sim and controller spinning at full CPU)."""
    raise KeyboardInterrupt


signal.signal(signal.SIGTERM, _interrupt)


@pytest.fixture(scope="session", autouse=True)
def no_process_left_behind():
    """Whatever a test did, the nodes it started do not outlive the session."""
    yield
    from ros_helpers import kill_all

    kill_all()


@pytest.fixture
def system(tmp_path, request):
    """sim + controller processes (params: test/data/iiwa_explicit_gains.yaml) and a probe;
    ``@pytest.mark.system_args(sim_args=..., ctl_args=..., params=...)`` changes them."""
    from ros_helpers import System

    marker = request.node.get_closest_marker("system_args")
    with System(tmp_path, **(marker.kwargs if marker else {})) as s:
        yield s
