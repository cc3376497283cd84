"""``sim_and_controller``: sim_bridge and motion_controller in one process and one executor,
as a ROS component container would run them (fewer context switches at 1 kHz). Same
parameters and topics as the two separate executables; --ros-args apply to both nodes."""

from __future__ import annotations


def main(args: list[str] | None = None) -> int:
    from motion_control.core import parameters
    from motion_control.ros.controller_node import ControllerNode
    from motion_control.ros.run import executor_choice, print_help, run
    from sim_bridge.node import SimNode
    from sim_bridge.parameters import SIM

    summary = ("sim_and_controller: the sim and the controller in one process; --ros-args "
               "apply to both nodes, each reading the parameters it declares (the sim's "
               "first, then the controller's own).")
    names = {p.name for p in SIM}
    both = [*SIM, *(p for p in parameters.CONTROLLER if p.name not in names)]
    if print_help(args, "sim_and_controller", summary, both):
        return 0
    return run([SimNode, ControllerNode], args, executor=executor_choice(args))


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.cli.sim_and_controller"))
