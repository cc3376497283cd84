"""sim_bridge: the pybullet World behind ros2_control's topics. Wiring only: the protocol
lives in sim_bridge.core.SimCore, the parameters in sim_bridge.parameters.

Publishes /joint_states (stamped in sim time) and /clock; takes /effort_controller/commands.
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.ros.cdr import JointStateWriter, read_command
from motion_control.ros.messages import DiagnosticsMessage
from motion_control.ros.node_log import NodeLog
from motion_control.ros.parameters import declare
from motion_control.ros.run import DeferredWork, apply_scheduling
from sim_bridge.core import STARTUP_REOFFER, SimCore, load_world
from sim_bridge.parameters import SIM


class SimNode(Node):
    """The sim_bridge node."""

    def __init__(self, **kwargs) -> None:
        super().__init__("sim_bridge", **kwargs)
        self._log = NodeLog(self.get_logger())  # rclpy's costs 0.7 ms a message (node_log)
        values = declare(self, SIM)
        self.world, what, self._tmp = load_world(values, self._log)
        w = self.world
        self.publish_clock = values["publish_clock"]
        if self.publish_clock:
            self._drop_own_clock_reader()
        self.clock_every = int(values["clock_every"])
        # the state and the command as CDR bytes (motion_control.ros.cdr): rclpy's conversion
        # of each message was the larger part of the loop's cost
        self._state = JointStateWriter(w.joint_names + list(w.held))
        self._clock_msg = ClockMsg()
        self._held_q = list(w.held.values())
        self._zeros_held = [0.0] * len(w.held)
        self._state_pub = self.create_publisher(JointState, "joint_states", 10)  # ns-relative
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        # /clock and /diagnostics in a period's slack, never between a deadline and its
        # step or between a state and its answer (run())
        self.deferred = DeferredWork(self.slack)
        self.core = SimCore(w, values, self._log, self._publish_state,
                            self._state_pub.get_subscription_count)
        self.mode = self.core.mode
        self.create_subscription(Float64MultiArray, "effort_controller/commands",
                                 self._on_command, 10, raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # realtime: stepped at absolute deadlines on the executor's own thread (run() spins up
        # to next_deadline() and calls on_deadline()): one thread, one clock. A thread of its
        # own contended with the executor for the GIL; executor timers fire early and
        # irregularly here, which aliased steps against the replies (seen: 23 % missed).
        self._deadline: float | None = None
        self.skipped_periods = 0  # realtime: periods dropped when resynchronising
        if self.mode != "realtime":
            self.create_timer(min(0.01, STARTUP_REOFFER / 5), self.core.check_lockstep,
                              clock=steady)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag = DiagnosticsMessage(f"{self.get_fully_qualified_name()}: simulator",
                                        "pybullet")
        self.create_timer(1.0, lambda: self.deferred.due(self._publish_diagnostics),
                          clock=steady)
        self._log.info(f"{what}: {w.n} joints {w.joint_names}, {self.mode}, "
                       f"dt = {values['time_step']} s")
        apply_scheduling(values["realtime_priority"], values["cpu_affinity"], self._log)
        self.core.start()

    def next_deadline(self) -> float | None:
        """realtime: the time.perf_counter() at which the next step is due; lockstep: None."""
        if self.mode != "realtime":
            return None
        if self._deadline is None:
            self._deadline = time.perf_counter() + self.period
        return self._deadline

    def slack(self) -> float:
        """s left before the next step for deferred work: realtime, once the state offered
        has its answer (or no controller is answering), the time to the next deadline, else 0;
        lockstep has no deadline (inf)."""
        if self._deadline is None:
            return math.inf
        if self.core.awaiting_answer:
            return 0.0
        return self._deadline - time.perf_counter()

    @property
    def period(self) -> float:
        """s between steps (time_step)."""
        return self.world.config.time_step

    def awaiting_answer(self) -> bool:
        """The state offered last awaits its answer from a controller that is answering
        (SimCore.awaiting_answer): it may be queued."""
        return self.core.awaiting_answer

    def on_deadline(self) -> None:
        """realtime: the step due at next_deadline() (k·time_step); a period begun more than
        one period late counts in late_steps, and far behind (suspended?) resynchronises: the
        periods it drops count in skipped_periods."""
        period = self.period
        late = time.perf_counter() - self._deadline
        if late > period:
            self.core.late_steps += 1
            if late > 50 * period:
                self.skipped_periods += int(late / period)
                self._deadline = time.perf_counter()
        self._deadline += period
        self.core.tick_realtime()

    def _publish_state(self, reoffer: bool = False) -> None:
        q, v, tau = self.world.state_lists()
        sec, nanosec = divmod(self.world.time_ns, 1_000_000_000)
        if self._held_q:  # held joints (the panda's fingers) after the world's joints
            zeros = self._zeros_held
            q, v, tau = q + self._held_q, v + zeros, tau + zeros
        self._state_pub.publish(self._state.write(sec, nanosec, q, v, tau))  # first: it is awaited
        self.core.offered(reoffer)
        if self.publish_clock and not reoffer and self.world.steps % self.clock_every == 0:
            clock = self._clock_msg.clock
            clock.sec, clock.nanosec = sec, nanosec
            # after the answer: in one process it would delay the controller's callback, and
            # every use_sim_time node's clock callback with it
            self.deferred.due(self._publish_clock)

    def _drop_own_clock_reader(self) -> None:
        """With use_sim_time, rclpy's TimeSource subscribes this node to /clock, which this
        node publishes: its clock is set where /clock is published instead (_publish_clock), in
        step with the world and without the reader (in one process each /clock cost ~45 µs of
        callback for this reader, every clock_every steps)."""
        for sub in list(self.subscriptions):
            if sub.topic_name == "/clock":
                self.destroy_subscription(sub)

    def _publish_clock(self) -> None:
        self._clock_pub.publish(self._clock_msg)
        clock = self.get_clock()
        if clock.ros_time_is_active:  # use_sim_time: this node's clock is the world's
            c = self._clock_msg.clock
            clock.set_ros_time_override(
                Time(seconds=c.sec, nanoseconds=c.nanosec, clock_type=ClockType.ROS_TIME))

    def _on_command(self, raw: bytes) -> None:
        try:
            command = read_command(raw)
        except ValueError as exc:
            self.core.refuse(f"not a readable std_msgs/Float64MultiArray: {exc}")
            return
        self.core.on_command(command.label, command.data)

    def diagnostics(self) -> DiagnosticStatus:
        """The simulator's health as one DiagnosticStatus (refilled by the next call)."""
        return self._diag.fill(DiagnosticStatus.OK, self.mode, self.core.diagnostics())

    def _publish_diagnostics(self) -> None:
        """/diagnostics, when someone reads it (as the controller's)."""
        if self._diag_pub.get_subscription_count():
            self.diagnostics()
            self._diag_pub.publish(self._diag.msg)

    def destroy_node(self) -> None:
        self.world.close()
        if self._tmp is not None:
            self._tmp.cleanup()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``sim`` executable."""
    from motion_control.ros.run import executor_choice, print_help, run

    summary = "sim_bridge: a pybullet arm behind /joint_states and /effort_controller/commands."
    if print_help(args, "sim", summary, SIM):
        return 0
    return run([SimNode], args, executor=executor_choice(args))


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m sim_bridge.node"))
