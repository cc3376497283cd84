"""``sim_and_controller``: sim_bridge and motion_controller in one process and one executor,
as a ROS component container would run them (fewer context switches at 1 kHz). Same
parameters and topics as the two separate executables; --ros-args apply to both nodes."""

from __future__ import annotations

import sys


def main(args: list[str] | None = None) -> int:
    from motion_control.ros.controller_node import ControllerNode
    from motion_control.ros.run import executor_choice, run
    from sim_bridge.node import SimNode

    return run([SimNode, ControllerNode], args, executor=executor_choice(args))


if __name__ == "__main__":
    sys.exit(main())
