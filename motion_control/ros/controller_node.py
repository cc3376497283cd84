"""motion_controller: one effort command per /joint_states message. Wiring only: messages are
decoded into the core's types, motion_control.core.controller.ControllerCore decides, and what
it returns is published."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any, NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from motion_control.core import parameters
from motion_control.core.controller import (
    ANSWER_LABEL,
    SAFE_LABEL,
    WATCHDOG_PERIOD,
    ControllerCore,
)
from motion_control.core.errors import MotionControlError
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.core.warm import load as load_kernels
from motion_control.ros.cdr import JointStateReader, command_bytes
from motion_control.ros.controller_bag import ControllerBag
from motion_control.ros.follow_action import FollowJointTrajectoryServer
from motion_control.ros.messages import (
    DiagnosticsMessage,
    digest,
    pose_to_se3,
    se3_to_pose,
    stamp_to_ns,
    stamp_to_sec,
    task_points,
    trajectory_points,
)
from motion_control.ros.node_log import NodeLog
from motion_control.ros.parameter_thread import HandedChange, ParameterThread
from motion_control.ros.parameters import declare
from motion_control.ros.run import DeferredWork, apply_scheduling


class Answered(NamedTuple):
    """One answered state's monitor data: its stamp, the law, the state q, q̇ and reference
    q_d (task laws: T_d, a pin.SE3), q̇_d, q̈_d, the torque (model order; the core replaces
    these arrays at each state, never writes into them) and, for a task law, copies of its
    pose error and rate (6,)."""

    stamp: Any
    law: Any
    q: np.ndarray
    v: np.ndarray
    q_d: Any
    v_d: np.ndarray
    a_d: np.ndarray
    tau: np.ndarray
    error: np.ndarray | None
    error_rate: np.ndarray | None


TASK_AXES = ["x", "y", "z", "rx", "ry", "rz"]  # names of ~/task_error's six entries
#: s: deferred work runs this soon after a command went out (the next state is a period away)
JUST_ANSWERED = 0.2e-3
#: s: the parameter thread waits at most this long for the loop thread's verdict on a change
#: (states at 1 kHz: one step per period, ~10 ms; none: the watchdog's next tick)
APPLY_TIMEOUT = 5.0
#: ~/trajectory_status: one answer per trajectory or target received, kept for late joiners
STATUS_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def load_model(values: dict) -> RobotModel:
    """The model the parameters name: robot_description, else urdf_path, else robot (whose
    arm joints are the default ``joints``; ``robot`` never applies to a given URDF)."""
    joints = list(values["joints"])
    from_robot = not values["robot_description"].strip() and not values["urdf_path"]
    if not joints and from_robot and values["robot"] in BUILTIN_ROBOTS:
        joints = list(BUILTIN_ROBOTS[values["robot"]].joints)
    return RobotModel.load(values["robot_description"], values["urdf_path"],
                           values["robot"] if from_robot else "", joints)


class ControllerNode(Node):
    """The motion_controller node: topics and timers around a ControllerCore."""

    def __init__(self, **kwargs) -> None:
        # the parameter services are served on a thread of their own (ParameterThread)
        super().__init__("motion_controller", start_parameter_services=False, **kwargs)
        self._params: ParameterThread | None = None
        #: changes the parameter thread handed over, oldest first, until the loop thread has
        #: run their steps (_advance)
        self._handed: deque[HandedChange] = deque()
        self._log = NodeLog(self.get_logger())  # rclpy's costs 0.7 ms a message (node_log)
        values = declare(self, parameters.CONTROLLER)
        self.model = load_model(values)
        # JTC's per-joint constraints.<joint>.trajectory and .goal, once the joints are known
        values.update(declare(self, parameters.joint_constraints(self.model.joint_names)))
        self.core = ControllerCore(self.model, values, self._log)
        # the loop's compiled kernels, now: neither the first step nor a switch to a task law
        # loads them in the loop
        seconds = load_kernels(self.model)
        self._log.debug(f"the loop's kernels loaded in {seconds:.2f} s")
        self.add_on_set_parameters_callback(self._on_set_parameters)
        n = self.model.n
        names = self.core.joint_names
        # Relative names, as ros2_control's: /joint_states and /effort_controller/commands in
        # the root namespace, /left/joint_states ... under __ns:=/left.
        self._cmd_pub = self.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
        self._ref_pub = self.create_publisher(JointState, "~/reference", 10)
        self._err_pub = self.create_publisher(JointState, "~/error", 10)
        self._task_ref_pub = self.create_publisher(PoseStamped, "~/task_reference", 10)
        self._task_err_pub = self.create_publisher(JointState, "~/task_error", 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag = DiagnosticsMessage(f"{self.get_fully_qualified_name()}: control loop",
                                        self.model.name)
        self._status_pub = self.create_publisher(DiagnosticStatus, "~/trajectory_status",
                                                 STATUS_QOS)
        # the state as CDR bytes (cdr): rclpy's conversion of each message was the larger part
        # of the loop's cost
        self._states = JointStateReader()
        self._state_sub = self.create_subscription(JointState, "joint_states", self._on_state,
                                                   10, raw=True)
        # resolved names, once (each property is a call into rcl): the bag's topics
        self._state_topic, self._cmd_topic = self._state_sub.topic_name, self._cmd_pub.topic_name
        self.create_subscription(JointTrajectory, "~/joint_trajectory", self._on_trajectory, 10)
        self.create_subscription(MultiDOFJointTrajectory, "~/task_trajectory",
                                 self._on_task_trajectory, 10)
        self.create_subscription(PoseStamped, "~/target_pose", self._on_target_pose, 10)
        self.follow = FollowJointTrajectoryServer(self, self.core, values["action_monitor_rate"])
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(WATCHDOG_PERIOD, self._watchdog, clock=steady)
        # monitoring, feedback and /diagnostics right after a command, in the period's slack
        # (run()); in one process with a realtime sim, once the sim has taken the command
        self.deferred = DeferredWork(self.slack)
        self._t_answered = -math.inf
        self._monitored: Answered | None = None  # what the next monitor publish reports
        self.create_timer(1.0, lambda: self.deferred.due(self._publish_diagnostics),
                          clock=steady)
        self._cmd = b""  # the last command's bytes (cdr.command_bytes), sent again on a re-offer
        self._safe_cmd = Float64MultiArray()
        self._safe_cmd.layout.dim = [MultiArrayDimension(label=SAFE_LABEL, size=n, stride=n)]
        self._ref_msg, self._err_msg = JointState(name=names), JointState(name=names)
        self._task_ref_msg = PoseStamped()
        self._task_ref_msg.header.frame_id = self.model.base_frame
        self._task_err_msg = JointState(name=TASK_AXES)
        self._log.info(
            f"{self.model.name}: {n} joints {names}, effort limits "
            f"{np.round(self.core.loop.upper, 3).tolist()}; {self.core.describe()} (gains "
            f"derived again at the first state)")
        # record_bag: the bag this process writes (ControllerBag), swapped whole by a change
        self._bag: ControllerBag | None = None
        # held while a message is handed to the bag and while the bag is swapped: each message
        # goes to the bag before or to the one after, none to a bag being finished
        self._bag_lock = threading.Lock()
        self._bag_path = values["record_bag"]
        if self._bag_path:
            self._bag = self._open_bag(self._bag_path)  # refused: the node does not start
            self._log.info(f"record_bag: recording the default topics into {self._bag.path}")
        apply_scheduling(values["realtime_priority"], values["cpu_affinity"], self._log)
        self._params = ParameterThread(self)  # after the scheduling: it is not realtime

    def destroy_node(self) -> None:
        if self._params is not None:
            for handed in list(self._handed):
                handed.cancel()
            self._params.close()
            self._params = None
        if self._bag is not None:
            with self._bag_lock:
                bag, self._bag = self._bag, None
            bag.close()
        super().destroy_node()

    def _open_bag(self, path: str) -> ControllerBag:
        """A ControllerBag at ``path`` of this node's default topics (record's: the step-path
        ones tapped, the rest subscribed); SettingsError when the folder cannot be made."""
        tapped = {self._state_topic: "sensor_msgs/msg/JointState",
                  self._cmd_topic: "std_msgs/msg/Float64MultiArray",
                  self._ref_pub.topic_name: "sensor_msgs/msg/JointState",
                  self._err_pub.topic_name: "sensor_msgs/msg/JointState",
                  self._task_ref_pub.topic_name: "geometry_msgs/msg/PoseStamped",
                  self._task_err_pub.topic_name: "sensor_msgs/msg/JointState"}
        others = [self.resolve_topic_name(t) for t in (
            "~/joint_trajectory", "~/task_trajectory", "~/target_pose", "/diagnostics",
            "/parameter_events")]
        return ControllerBag(self, path, tapped, others, self._log)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """The verdict on a set of changes. On the parameter thread (``ros2 param set``) the
        work is handed to the loop thread, which validates, builds and checks the new law one
        step per period in the slack after a command and applies it (``_advance``), while this
        thread waits; called on the loop thread itself (the node's own code, a test), it is
        done at once."""
        changes = {p.name: p.value for p in params}
        path = changes.pop("record_bag", None)
        if path is None or path == self._bag_path:
            return self._set_core_parameters(changes)
        opened = None
        if path:
            try:  # first: a bag that cannot be made refuses the whole set
                opened = self._open_bag(path)
            except MotionControlError as exc:
                self._log.warning(f"refused record_bag {path!r}: {exc}")
                return SetParametersResult(successful=False, reason=str(exc))
        result = self._set_core_parameters(changes)
        if not result.successful:  # nothing half-applied: the new bag goes again
            if opened is not None:
                opened.discard()
            return result
        with self._bag_lock:
            old, self._bag, self._bag_path = self._bag, opened, path
        if opened is not None:  # said once the change is applied, not when it may be refused
            self._log.info(f"record_bag: recording the default topics into {opened.path}")
        if old is not None:
            old.close()
            self._log.info(f"record_bag: {old.path} finished, {old.writer.message_count} "
                           f"messages")
        return result

    def _set_core_parameters(self, changes: dict[str, Any]) -> SetParametersResult:
        """The core's verdict on ``changes`` (see _on_set_parameters), applied when accepted."""
        if not changes:
            return SetParametersResult(successful=True)
        if self._params is None or not self._params.is_current():
            t0 = time.perf_counter()
            try:
                change = self.core.accept_parameters(changes)
            except MotionControlError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.core.apply_parameters(change)
            timing = self.core.timing  # all of it held this thread
            timing.parameter_ms_max = max(timing.parameter_ms_max,
                                          (time.perf_counter() - t0) * 1e3)
        else:
            handed = HandedChange(self.core.accept_steps(changes))
            self._handed.append(handed)
            result = handed.wait(APPLY_TIMEOUT)
            if result is None:
                return SetParametersResult(successful=False, reason=(
                    f"the control loop did not take the change within {APPLY_TIMEOUT:g} s; "
                    f"nothing was applied"))
            if isinstance(result, str):
                return SetParametersResult(successful=False, reason=result)
            change = result
        if change.built is not None:
            self._log.info(change.describe())
        return SetParametersResult(successful=True)

    def _advance(self) -> None:
        """One step of the oldest change handed over by the parameter thread, due once per
        command (_on_state); its last step applies it (parameter_change_ms_max: the longest one
        step held the loop thread)."""
        if not self._handed:
            return
        handed = self._handed[0]
        t0 = time.perf_counter()
        if handed.step(self.core.apply_parameters):
            self._handed.popleft()
        timing = self.core.timing
        timing.parameter_ms_max = max(timing.parameter_ms_max, (time.perf_counter() - t0) * 1e3)

    def _on_state(self, raw: bytes) -> None:
        t0 = time.perf_counter()
        core = self.core
        if self._bag is not None:  # every state taken, as it came (unreadable ones too)
            self._to_bag(self._state_topic, raw)
        try:
            state = self._states.read(raw)
        except ValueError as exc:
            core.refuse_state(f"not a readable sensor_msgs/JointState: {exc}")
            return
        command = core.on_state(state.name, state.position, state.velocity,
                                stamp_to_sec(state))
        if command is None:
            return
        if core.resend:  # the same answer again: it names that state
            self._cmd_pub.publish(self._cmd)
            if self._bag is not None:
                self._to_bag(self._cmd_topic, self._cmd)
            return
        n = len(command)
        self._cmd = command_bytes(f"{ANSWER_LABEL}{stamp_to_ns(state)}", n, n, command)
        t_pub = time.perf_counter()
        self._cmd_pub.publish(self._cmd)
        self._t_answered = time.perf_counter()
        if self._bag is not None:
            self._to_bag(self._cmd_topic, self._cmd)
        core.timing.add(t0, t_pub, self._t_answered)
        if core.monitor:
            # what this command was computed from, kept now: the publish comes later, and a
            # state the core takes meanwhile (refused, or a restarted sim's first) moves core.*
            law = core.law
            task = law.space == "task"
            self._monitored = Answered(
                Time(sec=state.sec, nanosec=state.nanosec), law, core.q, core.v, core.q_d, core.v_d,
                core.a_d, core.tau,
                law.error.copy() if task else None, law.error_rate.copy() if task else None)
            self.deferred.due(self._publish_monitor)
        if core.goal is not None:
            self.deferred.due(self.follow.after_command)
        if self._handed:
            self.deferred.due(self._advance)

    def _to_bag(self, topic: str, data: bytes) -> None:
        """Hand one message to the bag in force (record_bag), if one still is."""
        with self._bag_lock:
            if self._bag is not None:
                self._bag.add(topic, data)

    def slack(self) -> float:
        """s left for deferred work: inf right after a command went out (JUST_ANSWERED) or
        whenever the plant is lockstep (it waits for our answers: no state can be late), else
        0 (a state may be on its way). With the 0.2 ms rule alone a controller preempted after
        each publish (a loaded machine: the sim it woke took the CPU) dropped 1,066 monitor
        samples of a lockstep run's ~8,000, and 0.6 s of a move had none."""
        if self.core.lockstep:
            return math.inf
        return math.inf if time.perf_counter() - self._t_answered < JUST_ANSWERED else 0.0

    def _publish_monitor(self) -> None:
        """The monitor topics of the last state answered when monitoring was due, from what
        that command was computed from (``Answered``), stamped with that state's stamp. A
        topic no one reads is not written (as a DDS writer delivers only to matched readers,
        a reader sees the same samples either way): building and writing the three joint
        topics held the loop thread ~0.3 ms live, at every 10th command, for nobody."""
        m = self._monitored
        if m is None:
            return
        self._monitored = None
        bag = self._bag  # record_bag: it reads every sample
        if m.law.space == "task":
            r, e = self._task_ref_msg, self._task_err_msg
            r.header.stamp = e.header.stamp = m.stamp
            read = (self._task_ref_pub.get_subscription_count(),
                    self._task_err_pub.get_subscription_count())
            if read[0] or bag is not None:
                se3_to_pose(m.q_d, r.pose)
                if read[0]:
                    self._task_ref_pub.publish(r)
                if bag is not None:
                    self._to_bag(self._task_ref_pub.topic_name, serialize_message(r))
            if read[1] or bag is not None:
                e.header.frame_id = m.law.name
                e.position, e.velocity = m.error.tolist(), m.error_rate.tolist()
                if read[1]:
                    self._task_err_pub.publish(e)
                if bag is not None:
                    self._to_bag(self._task_err_pub.topic_name, serialize_message(e))
            return
        read = (self._ref_pub.get_subscription_count(), self._err_pub.get_subscription_count(),
                self.follow.state_readers())
        if not any(read) and bag is None:
            return
        o, r, e = self.core.out, self._ref_msg, self._err_msg
        r.header.stamp = e.header.stamp = m.stamp
        r.header.frame_id = e.header.frame_id = m.law.name  # the law that computed them
        r.position, r.velocity = m.q_d[o].tolist(), m.v_d[o].tolist()
        r.effort = m.tau[o].tolist()
        e.position, e.velocity = (m.q_d - m.q)[o].tolist(), (m.v_d - m.v)[o].tolist()
        if read[0]:
            self._ref_pub.publish(r)
        if read[1]:
            self._err_pub.publish(e)
        if bag is not None:
            self._to_bag(self._ref_pub.topic_name, serialize_message(r))
            self._to_bag(self._err_pub.topic_name, serialize_message(e))
        if read[2]:
            self.follow.publish_state(r, e, m.q[o], m.v[o], m.a_d[o])

    def _answer_input(self, msg, topic: str, reason: str | None) -> None:
        """~/trajectory_status: what became of one input message (level OK: it runs; ERROR:
        refused, ``message`` says why), naming it by its digest."""
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if reason is None else DiagnosticStatus.ERROR,
            name=self.resolve_topic_name(topic), hardware_id=self.model.name,
            message=self.core.outcome,
            values=[KeyValue(key="digest", value=digest(msg)),
                    KeyValue(key="law", value=self.core.law.name),
                    # false: refused only because no state has come yet (worth resending)
                    KeyValue(key="ready", value=str(self.core.reference is not None).lower())])
        self._status_pub.publish(status)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        reason = self.core.on_trajectory(msg.joint_names, trajectory_points(msg),
                                         stamp_to_sec(msg.header.stamp))
        self._answer_input(msg, "~/joint_trajectory", reason)

    def _on_task_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        try:
            points = task_points(msg)
        except MotionControlError as exc:
            reason = self.core.reject_trajectory(str(exc))
        else:
            reason = self.core.on_task_trajectory(msg.header.frame_id, msg.joint_names, points,
                                                  stamp_to_sec(msg.header.stamp))
        self._answer_input(msg, "~/task_trajectory", reason)

    def _on_target_pose(self, msg: PoseStamped) -> None:
        try:
            T = pose_to_se3(msg.pose, "target pose")
        except MotionControlError as exc:
            reason = self.core.reject_target(str(exc))
        else:
            reason = self.core.on_target(msg.header.frame_id, T)
        self._answer_input(msg, "~/target_pose", reason)

    def _watchdog(self) -> None:
        if self._handed and time.perf_counter() - self._t_answered > WATCHDOG_PERIOD:
            while self._handed:  # no state is coming: the change must not wait for one
                self._advance()
        command = self.core.watchdog()
        if command is not None:
            self._safe_cmd.data = command.tolist()
            self._cmd_pub.publish(self._safe_cmd)
            if self._bag is not None:
                self._to_bag(self._cmd_topic, serialize_message(self._safe_cmd))

    def diagnostics(self) -> DiagnosticStatus:
        """The control loop's health as one DiagnosticStatus (refilled by the next call)."""
        level, message, values = self.core.diagnostics()
        # monitor samples, feedback and the like not sent for want of slack (a newer one went
        # instead), and jobs done without it after waiting STARVED s (DeferredWork)
        values["deferred_dropped"] = str(self.deferred.dropped)
        values["deferred_starved"] = str(self.deferred.starved)
        return self._diag.fill(bytes([level]), message, values)

    def _publish_diagnostics(self) -> None:
        """/diagnostics, when someone reads it (a DDS writer delivers only to matched readers:
        the same samples reach them either way)."""
        if not self._diag_pub.get_subscription_count():
            return
        self.diagnostics()
        self._diag.msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(self._diag.msg)


def main(args: list[str] | None = None) -> int:
    """``controller`` executable."""
    from motion_control.ros.run import executor_choice, print_help, run

    summary = ("motion_controller: one effort command per /joint_states message, by the law "
               "the `controller` parameter names.")
    if print_help(args, "controller", summary, parameters.CONTROLLER):
        return 0
    return run([ControllerNode], args, executor=executor_choice(args))


if __name__ == "__main__":
    from motion_control.cli.entry import guarded

    raise SystemExit(guarded(main, "python -m motion_control.ros.controller_node"))
