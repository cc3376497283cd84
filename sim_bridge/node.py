"""sim_bridge: the pybullet World behind ros2_control's topics. Wiring only.

Publishes /joint_states (stamped in sim time) and /clock; takes /effort_controller/commands.
``lockstep``: publish state k, step when the command answering it arrives (deterministic; a
bounded wait, then it steps on with the last command and warns). ``realtime``: step on a
wall-clock timer with the last command held, zero torque after ``command_timeout``; until the
first command arrives the joints are held (brakes), as on a real arm.
"""

from __future__ import annotations

import time

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.messages import sec_to_stamp
from motion_control.robots import BUILTIN_ROBOTS, builtin_urdf_path, resolve_urdf_path
from motion_control.ros_run import Throttle
from sim_bridge.world import CommandError, World, WorldConfig

THROTTLE = 1.0


class SimNode(Node):
    """The sim_bridge node."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim_bridge", **kwargs)
        self._bad_input = Throttle(self.get_logger(), THROTTLE)
        ro = ParameterDescriptor(read_only=True)
        dyn = ParameterDescriptor(read_only=True, dynamic_typing=True)
        p = {}
        for name, default, desc in [
            ("robot", "iiwa", ro), ("urdf_path", "", ro), ("mode", "lockstep", ro),
            ("time_step", 0.001, ro), ("command_timeout", 0.1, ro),
            ("lockstep_timeout", 0.5, ro), ("publish_clock", True, ro),
            ("initial_positions", 0.0, dyn), ("viscous_friction", 0.0, dyn),
            ("coulomb_friction", 0.0, dyn), ("disturbance", 0.0, dyn),
            ("payload_mass", 0.0, ro), ("payload_link", "", ro), ("effort_limit", 0.0, dyn),
            ("position_noise", 0.0, ro), ("velocity_noise", 0.0, ro), ("seed", 0, ro),
        ]:
            p[name] = self.declare_parameter(name, default, desc).value
        self.declare_parameter("joints", Parameter.Type.STRING_ARRAY, ro)
        try:
            joints = list(self.get_parameter("joints").value)
        except ParameterUninitializedException:
            joints = []
        robot = p["robot"]
        if p["urdf_path"]:
            urdf = str(resolve_urdf_path(p["urdf_path"]))
        elif robot in BUILTIN_ROBOTS:
            urdf = str(builtin_urdf_path(robot))
            joints = joints or list(BUILTIN_ROBOTS[robot].joints)
        else:
            raise ValueError(f"unknown robot {robot!r}; built-in robots are "
                             f"{sorted(BUILTIN_ROBOTS)} (or set urdf_path)")
        if p["mode"] not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be 'lockstep' or 'realtime', got {p['mode']!r}")
        for key in ("time_step", "command_timeout", "lockstep_timeout"):
            if not (isinstance(p[key], float) and p[key] > 0):
                raise ValueError(f"{key} must be a positive float, got {p[key]!r}")
        q0 = p["initial_positions"]
        limit = p["effort_limit"]
        self.world = World(WorldConfig(
            urdf_path=urdf, joints=joints, time_step=p["time_step"],
            initial_positions=[] if np.size(q0) == 1 and np.ravel(q0)[0] == 0 else q0,
            viscous_friction=p["viscous_friction"], coulomb_friction=p["coulomb_friction"],
            disturbance=p["disturbance"], payload_mass=p["payload_mass"],
            payload_link=p["payload_link"],
            effort_limit=None if np.size(limit) == 1 and np.ravel(limit)[0] == 0 else limit,
            position_noise=p["position_noise"], velocity_noise=p["velocity_noise"],
            seed=p["seed"]))
        self.mode = p["mode"]
        self.command_timeout = p["command_timeout"]
        self.lockstep_timeout = p["lockstep_timeout"]
        self.publish_clock = p["publish_clock"]
        w = self.world
        self._state = JointState(name=w.joint_names + list(w.held))
        self._held_q = list(w.held.values())
        self._zeros_held = [0.0] * len(w.held)
        self._last_cmd: np.ndarray | None = None
        self._last_cmd_wall = -np.inf
        self._awaiting_since: float | None = None
        self._timed_out = False
        self.rejected = 0
        self.late_steps = 0  # realtime: periods stepped late, caught up with the held command
        self._t_start: float | None = None
        self._state_pub = self.create_publisher(JointState, "/joint_states", 10)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                 self._on_command, 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == "realtime":
            self.create_timer(p["time_step"], self._tick_realtime, clock=steady)
        else:
            self.create_timer(min(0.01, self.lockstep_timeout / 5), self._check_lockstep,
                              clock=steady)
        self.get_logger().info(f"{robot if not p['urdf_path'] else urdf}: {w.n} joints "
                               f"{w.joint_names}, {self.mode}, dt = {p['time_step']} s")
        self._publish_state()

    def _publish_state(self) -> None:
        w = self.world
        q, v, tau = w.state()
        msg = self._state
        msg.header.stamp = sec_to_stamp(w.time)
        msg.position = q.tolist() + self._held_q
        msg.velocity = v.tolist() + self._zeros_held
        msg.effort = tau.tolist() + self._zeros_held
        if self.publish_clock:
            self._clock_pub.publish(ClockMsg(clock=msg.header.stamp))
        self._state_pub.publish(msg)
        self._awaiting_since = time.perf_counter()

    def _on_command(self, msg: Float64MultiArray) -> None:
        try:
            tau = self.world.check_command(msg.data)
        except CommandError as exc:
            self.rejected += 1
            self._bad_input.warn(f"command rejected, not applied: {exc}")
            return
        self._last_cmd = tau
        self._last_cmd_wall = time.perf_counter()
        if self.mode == "lockstep" and self._awaiting_since is not None:
            self._awaiting_since = None
            if self._timed_out:
                self._timed_out = False
                self.get_logger().info("commands are back: lockstep resumes")
            self.world.step(tau)
            self._publish_state()

    def _check_lockstep(self) -> None:
        since = self._awaiting_since
        if since is None or time.perf_counter() - since < self.lockstep_timeout:
            return
        if self._last_cmd is None:  # no controller yet: offer the state again, do not move
            self._publish_state()
            return
        if not self._timed_out:
            self._timed_out = True
        self.get_logger().warn(f"no command within lockstep_timeout = {self.lockstep_timeout}"
                               f" s: stepping with the last command",
                               throttle_duration_sec=THROTTLE)
        self.world.step(self._last_cmd)
        self._publish_state()

    def _tick_realtime(self) -> None:
        """Step as many periods as the wall clock says are due (sim time = wall time)."""
        now = time.perf_counter()
        if self._t_start is None:
            self._t_start = now - self.world.time
        due = int((now - self._t_start) / self.world.config.time_step) - self.world.steps
        if due <= 0:
            return
        if due > 1:
            self.late_steps += due - 1
            self.get_logger().warn(f"realtime: {self.late_steps} periods stepped late so far",
                                   throttle_duration_sec=10.0)
        fresh = now - self._last_cmd_wall <= self.command_timeout
        if fresh:
            if self._timed_out:
                self._timed_out = False
                self.get_logger().info("commands are back")
            tau = self._last_cmd
        else:
            if not self._timed_out and self._last_cmd is not None:
                self._timed_out = True
                self.get_logger().warn(f"no command for {self.command_timeout} s: zero torque")
            tau = np.zeros(self.world.n)
        for _ in range(min(due, 50)):
            if self._last_cmd is None:
                self.world.idle_step()  # brakes on until the first command arrives
            else:
                self.world.step(tau)
        if due > 50:  # far behind (e.g. suspended): resynchronise instead of racing
            self._t_start = now - self.world.time
        self._publish_state()

    def destroy_node(self) -> None:
        self.world.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``sim`` executable."""
    from motion_control.ros_run import run

    return run([SimNode], args)


if __name__ == "__main__":
    raise SystemExit(main())
