"""The console scripts' entry points: Ctrl-C while Python is still importing rclpy, Pinocchio
and pybullet (about a second) ends the program quietly (exit 130) instead of printing a
traceback (a KeyboardInterrupt inside numpy's C import even surfaces as an ImportError); once
a node runs, its own SIGINT/SIGTERM handling takes over. This module imports nothing heavy."""

from __future__ import annotations

import importlib
import os
import signal
import sys
from collections.abc import Callable


def _run(module: str) -> int:
    interrupted: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(signum))
    try:
        try:
            main = importlib.import_module(module).main  # Ctrl-C now only sets the flag
        finally:
            signal.signal(signal.SIGINT, previous)
    except KeyboardInterrupt:  # a Ctrl-C just as the default handler came back
        return 130
    if interrupted:
        return 130
    return guarded(main, os.path.basename(sys.argv[0]) or module)


def guarded(main: Callable[[], int], prog: str) -> int:
    """``main()``, with rcl's refusal of the command line as one line and exit 2, ``prog``
    (the program's name) first. Every program's ``python -m`` entry calls it too, so both ways
    of starting one behave alike."""
    try:
        return main()
    except RuntimeError as exc:
        # rcl refusing the command line (a -p value that is not YAML, such as a URDF's text
        # pasted after robot_description:=) raises from rclpy.init or remove_ros_args in any
        # program: one line naming what to change, exit 2, not a traceback
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        if not isinstance(exc, _rclpy.RCLError):
            raise
        print(f"{prog}: error: the --ros-args were refused (check each "
              f"-p NAME:=VALUE; a long text such as a URDF goes in a --params-file): {exc}",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # a Ctrl-C before the program's own handlers are in place
        return 130


def controller() -> int:
    return _run("motion_control.ros.controller_node")


def sim() -> int:
    return _run("sim_bridge.node")


def sim_and_controller() -> int:
    return _run("motion_control.cli.sim_and_controller")


def send_trajectory() -> int:
    return _run("motion_control.cli.send_trajectory")


def task_to_joint() -> int:
    return _run("motion_control.cli.task_to_joint")


def record() -> int:
    return _run("motion_control.cli.record")


def replay() -> int:
    return _run("motion_control.cli.replay")


def report() -> int:
    return _run("motion_control.cli.report")


def param() -> int:
    return _run("motion_control.cli.param")


def demo() -> int:
    return _run("motion_control.cli.demo")
