"""sim_bridge: the pybullet World behind ros2_control's topics. Wiring only.

Publishes /joint_states (stamped in sim time) and /clock; takes /effort_controller/commands.
``lockstep``: publish state k, step when the command answering it arrives (deterministic; a
bounded wait, then it steps on with the last command and warns). ``realtime``: step on a
wall-clock timer with the last command held, zero torque after ``command_timeout``; until the
first command arrives the joints are held (brakes), as on a real arm.
"""

from __future__ import annotations

import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path, resolve_urdf_path
from motion_control.ros.run import Throttle
from sim_bridge.world import CommandError, World, WorldConfig, loadable_urdf

THROTTLE = 1.0
SAFE_LABEL = "safe_command"  # motion_controller's watchdog command (layout.dim[0].label)
ANSWER_LABEL = "answers "  # motion_controller's answers name their state: "answers <stamp ns>"
STARTUP_REOFFER = 0.5  # s: lockstep, until a first command, the state is offered this often


def _effort_limit(value):
    """The sim's actuator limit: 0 (the default) the URDF's, inf none, else the values."""
    if np.size(value) == 1:
        x = float(np.ravel(value)[0])
        if x == 0:
            return "urdf"
        if x == np.inf:
            return None
    return value


class SimNode(Node):
    """The sim_bridge node."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim_bridge", **kwargs)
        self._bad_input = Throttle(self.get_logger(), THROTTLE)
        ro = ParameterDescriptor(read_only=True)
        dyn = ParameterDescriptor(read_only=True, dynamic_typing=True)
        p = {}
        for name, default, desc in [
            ("robot_description", "", ro), ("robot", "iiwa", ro), ("urdf_path", "", ro),
            ("mode", "lockstep", ro),
            ("time_step", 0.001, ro), ("command_timeout", 0.1, ro),
            ("lockstep_timeout", 2.0, ro), ("publish_clock", True, ro),
            ("wait_for_subscribers", 0, ro),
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
        self._tmp: tempfile.TemporaryDirectory | None = None
        if p["robot_description"].strip():  # the ROS convention, as the controller reads it
            self._tmp = tempfile.TemporaryDirectory(prefix="sim_bridge_")
            urdf = str(Path(self._tmp.name) / "robot_description.urdf")
            try:
                text, missing = loadable_urdf(p["robot_description"])
            except Exception as exc:  # noqa: BLE001 - xml.etree's ParseError and friends
                self._tmp.cleanup()
                raise ValueError(f"robot_description is not a URDF: {exc}") from None
            if missing:
                self.get_logger().info(
                    f"robot_description: {len(missing)} mesh file(s) not found here (e.g. "
                    f"{missing[0]}); simulated without that geometry, the dynamics come from "
                    f"the URDF's inertias")
            Path(urdf).write_text(text)
            robot = "robot_description"
        elif p["urdf_path"]:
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
        try:
            self.world = World(WorldConfig(
                urdf_path=urdf, joints=joints, time_step=p["time_step"],
                initial_positions=[] if np.size(q0) == 1 and np.ravel(q0)[0] == 0 else q0,
                viscous_friction=p["viscous_friction"], coulomb_friction=p["coulomb_friction"],
                disturbance=p["disturbance"], payload_mass=p["payload_mass"],
                payload_link=p["payload_link"],
                effort_limit=_effort_limit(limit),
                position_noise=p["position_noise"], velocity_noise=p["velocity_noise"],
                seed=p["seed"]))
        except Exception as exc:  # noqa: BLE001 - pybullet raises plain errors
            if self._tmp is not None:
                self._tmp.cleanup()
            raise ValueError(f"cannot simulate {robot}: {exc}") from None
        self.mode = p["mode"]
        self.command_timeout = p["command_timeout"]
        self.lockstep_timeout = p["lockstep_timeout"]
        self.publish_clock = p["publish_clock"]
        # lockstep: no step until this many readers listen to /joint_states (a recorder
        # attached before the run starts, as a paused simulator would wait)
        self.wait_for_subscribers = int(p["wait_for_subscribers"])
        w = self.world
        self._state = JointState(name=w.joint_names + list(w.held))
        self._clock = ClockMsg()
        self._held_q = list(w.held.values())
        self._zeros_held = [0.0] * len(w.held)
        self._last_cmd: np.ndarray | None = None
        self._last_cmd_wall = -np.inf
        self._awaiting_since: float | None = None
        self._timed_out = False
        self.rejected = 0
        self.reoffers = 0  # lockstep: states offered again (a watchdog's safe command, a timeout)
        self.late_answers = 0  # lockstep: answers to a state already stepped past, ignored
        self.late_steps = 0  # realtime: periods stepped late, caught up with the held command
        self.missed = 0  # realtime: steps taken before the answer to the previous state came
        self.steps_published = 0
        self._t_state_wall = 0.0
        self._answered = True
        self._latency_us: deque[float] = deque(maxlen=20000)
        self._state_pub = self.create_publisher(JointState, "joint_states", 10)  # ns-relative
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self.create_subscription(Float64MultiArray, "effort_controller/commands",
                                 self._on_command, 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._lock = threading.Lock()  # the realtime thread and the command callback
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.mode == "realtime":
            # A thread sleeping to absolute deadlines: executor timers fire early and
            # irregularly here, which aliased steps against the replies (seen: 23 % missed).
            self._thread = threading.Thread(target=self._realtime_loop, daemon=True)
        else:
            self.create_timer(min(0.01, STARTUP_REOFFER / 5), self._check_lockstep,
                              clock=steady)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(f"{robot if not p['urdf_path'] else p['urdf_path']}: {w.n} joints "
                               f"{w.joint_names}, {self.mode}, dt = {p['time_step']} s")
        self._publish_state()
        if self.mode == "lockstep":  # offered twice: a controller knows the plant waits for it
            self._publish_state(reoffer=True)
        if self._thread is not None:
            self._thread.start()

    def _realtime_loop(self) -> None:
        """Step at absolute deadlines k·time_step; a late period is counted in late_steps."""
        period = self.world.config.time_step
        deadline = time.perf_counter() + period
        while not self._stop.is_set():
            delay = deadline - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif -delay > period:
                self.late_steps += 1
                if -delay > 50 * period:  # far behind (suspended?): resynchronise
                    deadline = time.perf_counter()
            with self._lock:
                if self._stop.is_set():
                    return
                try:
                    self._tick_realtime()
                except Exception as exc:  # noqa: BLE001
                    if not self.context.ok():
                        return  # Ctrl-C shut rclpy down under us: end quietly
                    self.get_logger().error(f"realtime step failed: {exc}")
                    return
            deadline += period

    def _publish_state(self, reoffer: bool = False) -> None:
        w = self.world
        q, v, tau = w.state_lists()
        msg = self._state
        ns = w.time_ns
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        msg.position = q + self._held_q
        msg.velocity = v + self._zeros_held
        msg.effort = tau + self._zeros_held
        self._state_pub.publish(msg)  # first: the controller is waiting for it
        self._awaiting_since = time.perf_counter()
        if reoffer:  # the same state k again: latency and answers still count from its first offer
            return
        self._t_state_wall = self._awaiting_since
        self._answered = False
        self.steps_published += 1
        if self.publish_clock:
            self._clock.clock = stamp
            self._clock_pub.publish(self._clock)

    def _on_command(self, msg: Float64MultiArray) -> None:
        with self._lock:
            self._command(msg)

    def _command(self, msg: Float64MultiArray) -> None:
        if self.mode == "lockstep" and msg.layout.dim:
            label = msg.layout.dim[0].label
            if label == SAFE_LABEL:
                # the controller's watchdog: it has not seen our state. The plant waits (it is
                # paused, not moving): offer the state again instead of stepping on zero torque.
                if self._awaiting_since is not None:
                    self.reoffers += 1
                    self._publish_state(reoffer=True)
                return
            if label.startswith(ANSWER_LABEL) and label[len(ANSWER_LABEL):] != str(
                    self.world.time_ns):
                self.late_answers += 1  # answers a state already stepped past: not ours now
                return
        try:
            tau = self.world.check_command(msg.data)
        except CommandError as exc:
            self.rejected += 1
            self._bad_input.warn(f"command rejected, not applied: {exc}")
            return
        if self.mode == "lockstep" and self.wait_for_subscribers and \
                self._state_pub.get_subscription_count() < self.wait_for_subscribers:
            return  # still waiting for listeners: state 0 is offered again by the timer
        self.wait_for_subscribers = 0
        self._last_cmd = tau
        self._last_cmd_wall = time.perf_counter()
        if not self._answered:
            self._answered = True
            self._latency_us.append((self._last_cmd_wall - self._t_state_wall) * 1e6)
        if self.mode == "lockstep" and self._awaiting_since is not None:
            self._awaiting_since = None
            if self._timed_out:
                self._timed_out = False
                self.get_logger().info("commands are back: lockstep resumes")
            self.world.step_checked(tau)
            self._publish_state()

    def _check_lockstep(self) -> None:
        since = self._awaiting_since
        wait = STARTUP_REOFFER if self._last_cmd is None else self.lockstep_timeout
        if since is None or time.perf_counter() - since < wait:
            return
        # No answer: the plant stays paused (a lockstep sim never moves without its answer) and
        # offers the state again, so a controller that missed it, or a new one, takes it up.
        if self._last_cmd is not None and not self._timed_out:
            self._timed_out = True
            self.get_logger().warn(f"no command within lockstep_timeout = "
                                   f"{self.lockstep_timeout} s: paused, offering the state "
                                   f"again until a controller answers")
        self.reoffers += 1
        if self._last_cmd is None:  # never answered: a fresh offer (latency counts from it),
            self._publish_state()  # twice, as the first
        self._publish_state(reoffer=True)

    def _tick_realtime(self) -> None:
        """One period: the last command held (zero after command_timeout), one step, state."""
        now = time.perf_counter()
        if not self._answered and self._last_cmd is not None:
            self.missed += 1
        if now - self._last_cmd_wall <= self.command_timeout:
            if self._timed_out:
                self._timed_out = False
                self.get_logger().info("commands are back")
            self.world.step_checked(self._last_cmd)
        elif self._last_cmd is None:
            self.world.idle_step()  # brakes on until the first command arrives
        else:
            if not self._timed_out:
                self._timed_out = True
                self.get_logger().warn(f"no command for {self.command_timeout} s: zero torque")
            self.world.step_checked(np.zeros(self.world.n))
        self._publish_state()

    def diagnostics(self) -> DiagnosticStatus:
        """The simulator's health: steps, rejected commands, realtime misses and latency."""
        lat = list(self._latency_us)

        def pct(q):
            return f"{np.percentile(lat, q):.1f}" if lat else "nan"

        kv = {"mode": self.mode, "sim_time": f"{self.world.time:.3f}",
              "steps": str(self.world.steps), "commands_rejected": str(self.rejected),
              "reoffers": str(self.reoffers), "late_answers": str(self.late_answers),
              "missed_periods": str(self.missed), "late_steps": str(self.late_steps),
              "latency_us_median": pct(50), "latency_us_p99": pct(99)}
        return DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: simulator",
                                hardware_id="pybullet",
                                level=DiagnosticStatus.OK, message=self.mode,
                                values=[KeyValue(key=k, value=v) for k, v in kv.items()])

    def _publish_diagnostics(self) -> None:
        self._diag_pub.publish(DiagnosticArray(status=[self.diagnostics()]))

    def destroy_node(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=2.0)
        with self._lock:
            self.world.close()
        if self._tmp is not None:
            self._tmp.cleanup()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``sim`` executable."""
    from motion_control.ros.run import executor_choice, run

    return run([SimNode], args, executor=executor_choice(args))


if __name__ == "__main__":
    raise SystemExit(main())
