"""motion_controller: one effort command per /joint_states message. Wiring only; the law,
the reference and the checks live in ControlLoop, Reference and settings.build."""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from motion_control.core import ik, settings
from motion_control.core.errors import MotionControlError, StateError
from motion_control.core.loop import ControlLoop, check_state
from motion_control.core.method1 import Method1
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.core.task_trajectory import (
    TaskReference,
    TaskTrajectory,
    unit_quaternion_matrix,
    validate_task_points,
)
from motion_control.core.trajectory import Point, Reference
from motion_control.ros.messages import (
    check_frame_id,
    pose_to_se3,
    se3_to_pose,
    stamp_to_sec,
    task_points,
    trajectory_points,
)
from motion_control.ros.run import Throttle

THROTTLE = 1.0  # s between repeats of one log line about bad input
#: the label of the watchdog's safe command (layout.dim[0].label): a realtime sim or a driver
#: applies it like any command; a lockstep sim never steps on it and re-offers its state
SAFE_LABEL = "safe_command"
#: every answer names the state it answers, "answers <stamp ns>": a lockstep sim steps only on
#: the answer to the state it waits on (a late duplicate is not taken for the next one);
#: ros2_control's effort controllers ignore the layout
ANSWER_LABEL = "answers "
LOCKSTEP_DEAD = 2.0  # s: a lockstep sim silent this long is reported stale (WARN)
WATCHDOG_PERIOD = 0.02  # s
PERIOD_SAMPLES = 50  # state periods measured before the stability check uses them
METHOD1_PERIOD = 0.005  # s between the joint samples of a Method 1 conversion (quintic between)
METHOD1_POSTURE_RATE = 1.0  # 1/s: Method 1's null-space pull towards the posture (7-DoF)
MAX_DT = 0.1  # s; a longer gap between states does not feed the integrator
TASK_AXES = ["x", "y", "z", "rx", "ry", "rz"]  # names of ~/task_error's six entries


def _poses(points) -> list[pin.SE3]:
    """The poses of task points (pin.SE3 each), validated as TaskTrajectory validates them
    (finite, quaternions unit to its tolerance and normalised): TrajectoryError otherwise."""
    validate_task_points(points)
    return [pin.SE3(unit_quaternion_matrix(p.quaternion), np.asarray(p.position, dtype=float))
            for p in points]


def _check_stamp(t: float) -> None:
    if not math.isfinite(t):
        raise StateError(f"state stamp {t} is not finite")


class ControllerNode(Node):
    """The motion_controller node."""

    def __init__(self, **kwargs) -> None:
        super().__init__("motion_controller", **kwargs)
        self._bad_input = Throttle(self.get_logger(), THROTTLE)
        ro = ParameterDescriptor(read_only=True)
        self.declare_parameter("robot_description", "", ro)
        self.declare_parameter("urdf_path", "", ro)
        self.declare_parameter("robot", "iiwa", ro)
        self.declare_parameter("joints", Parameter.Type.STRING_ARRAY, ro)
        self.declare_parameter("state_timeout", 0.1)
        # ~/reference and ~/error on every N-th command (1: every one), like JTC's
        # state_publish_rate: monitoring at full rate costs the 1 kHz loop two publishes.
        self.declare_parameter("monitor_every", 1)
        for key, default in settings.DEFAULTS.items():
            typed = isinstance(default, str | bool)
            self.declare_parameter(key, default,
                                   ParameterDescriptor(dynamic_typing=not typed))
        try:
            joints = list(self.get_parameter("joints").value)
        except ParameterUninitializedException:
            joints = []
        robot = self.get_parameter("robot").value
        description = self.get_parameter("robot_description").value
        urdf_path = self.get_parameter("urdf_path").value
        # ``robot`` only names the model when no URDF is given: its joints never apply to one
        from_robot = not description.strip() and not urdf_path
        if not joints and from_robot and robot in BUILTIN_ROBOTS:
            joints = list(BUILTIN_ROBOTS[robot].joints)
        self.model = RobotModel.load(description, urdf_path, robot if from_robot else "", joints)
        self._values = {k: self.get_parameter(k).value for k in settings.DEFAULTS}
        built = settings.build(self.model, self._values)
        self.loop = ControlLoop(built.law, built.effort_limit)
        self._built = built
        self._stale_command = built.stale_command
        self._dts: deque[float] = deque(maxlen=PERIOD_SAMPLES)  # sim-time state periods
        self._period_checked = False
        self.tripped: str | None = None  # the guard's (or the check's) reason, until cleared
        self._hold_kd: np.ndarray | None = None
        self.lockstep = False  # set once the plant shows it waits for us (a re-offered state)
        self._stale_logged = False
        self._reach: dict[int, tuple[np.ndarray, float]] = {}
        self.add_on_set_parameters_callback(self._on_set_parameters)

        n = self.model.n
        self.joint_names = [self.model.joint_names[i] for i in self.model.user_order]
        self._out = self.model.user_order  # model order -> command (``joints``) order
        self.reference: Reference | None = None
        self.task_reference: TaskReference | None = None
        self._index: dict[tuple[str, ...], np.ndarray] = {}
        self._t_prev: float | None = None
        self._t_last = 0.0
        self._q_last = np.zeros(n)
        self._last_valid_wall: float | None = None
        self.stale = False
        self._monitor_every = int(self.get_parameter("monitor_every").value)
        if self._monitor_every < 1:
            raise ValueError(f"monitor_every must be >= 1, got {self._monitor_every}")
        self._monitor_count = 0
        self.stats = {"states": 0, "states_rejected": 0, "trajectories": 0,
                      "trajectories_rejected": 0, "targets": 0, "targets_rejected": 0,
                      "commands": 0, "safe_commands": 0, "guard_trips": 0, "pauses": 0,
                      "reoffers": 0}
        self._compute_us: deque[float] = deque(maxlen=5000)  # callback start -> publish call
        self._publish_us: deque[float] = deque(maxlen=5000)  # the publish call itself
        self._period_us: deque[float] = deque(maxlen=5000)
        self._t_wall_prev: float | None = None

        # Relative names, as ros2_control's: /joint_states and /effort_controller/commands in
        # the root namespace, /left/joint_states ... under __ns:=/left.
        self._cmd_pub = self.create_publisher(Float64MultiArray, "effort_controller/commands", 10)
        self._ref_pub = self.create_publisher(JointState, "~/reference", 10)
        self._err_pub = self.create_publisher(JointState, "~/error", 10)
        self._task_ref_pub = self.create_publisher(PoseStamped, "~/task_reference", 10)
        self._task_err_pub = self.create_publisher(JointState, "~/task_error", 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "joint_states", self._on_state, 10)
        self.create_subscription(JointTrajectory, "~/joint_trajectory", self._on_trajectory, 10)
        self.create_subscription(MultiDOFJointTrajectory, "~/task_trajectory",
                                 self._on_task_trajectory, 10)
        self.create_subscription(PoseStamped, "~/target_pose", self._on_target_pose, 10)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog_tick: float | None = None
        self.create_timer(WATCHDOG_PERIOD, self._watchdog, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._cmd = Float64MultiArray()
        self._answer = MultiArrayDimension(label="", size=n, stride=n)
        self._cmd.layout.dim = [self._answer]
        self._safe_cmd = Float64MultiArray()
        self._safe_cmd.layout.dim = [MultiArrayDimension(label=SAFE_LABEL, size=n, stride=n)]
        self._ref_msg = JointState(name=self.joint_names)
        self._err_msg = JointState(name=self.joint_names)
        self._task_ref_msg = PoseStamped()
        self._task_ref_msg.header.frame_id = self.model.base_frame
        self._task_err_msg = JointState(name=TASK_AXES)
        self.get_logger().info(
            f"{self.model.name}: {n} joints {self.joint_names}, effort limits "
            f"{np.round(built.effort_limit, 3).tolist()}; {built.describe()} (gains derived "
            f"again at the first state)")

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in settings.DEFAULTS}
        for p in params:
            if p.name == "state_timeout" and not (
                    isinstance(p.value, float) and np.isfinite(p.value) and p.value > 0):
                return SetParametersResult(successful=False,
                                           reason=f"state_timeout must be a positive float, "
                                                  f"got {p.value!r}")
            if p.name == "monitor_every" and not (
                    isinstance(p.value, int) and not isinstance(p.value, bool) and p.value >= 1):
                return SetParametersResult(
                    successful=False, reason=f"monitor_every must be an integer >= 1, "
                                             f"got {p.value!r}")
        monitor = [p.value for p in params if p.name == "monitor_every"]
        if not changes:
            if monitor:
                self._monitor_every = monitor[-1]
            return SetParametersResult(successful=True)
        q = self._q_last if self.reference is not None else None
        try:
            built = settings.build(self.model, {**self._values, **changes}, q, self._period())
        except MotionControlError as exc:
            self.get_logger().warn(f"refused {changes}: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        if monitor:  # only now: a refused request changes nothing
            self._monitor_every = monitor[-1]
        old = self.loop.law
        self._values.update(changes)
        if built.law.space != old.space and self.reference is not None:
            # joint <-> task: the new space's reference holds the measured configuration
            self._hold(self._q_last)
        if self.reference is not None:
            built.law.hold_posture(self._q_last)
        self.loop.set_law(built.law)  # bumpless: the reference goes on, integrators restart
        self.loop.set_effort_limit(built.effort_limit)
        self._built = built
        self._stale_command = built.stale_command
        if self.tripped is not None and self.reference is not None:
            self._clear_trip("a parameter change")
        self.get_logger().info(f"applied {changes}; law {old.name} -> {built.describe()}")
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ safety
    def _period(self) -> float | None:
        """The measured state period (median of the last sim-time periods), or None."""
        return float(np.median(self._dts)) if len(self._dts) >= 10 else None

    def _rebuild_at(self, q: np.ndarray, why: str) -> None:
        """Derive the gains again at q and the measured period, and check them; a failure
        trips the controller into its safe hold with the reason (nothing else can refuse it)."""
        try:
            built = settings.build(self.model, self._values, q, self._period())
        except MotionControlError as exc:
            self._trip(f"the gains in force fail the check {why}: {exc}")
            return
        built.law.hold_posture(q)
        self.loop.set_law(built.law)
        self.loop.set_effort_limit(built.effort_limit)
        self._built = built
        self.get_logger().info(f"{why}: {built.describe()}")

    def _trip(self, reason: str) -> None:
        """Stop commanding the law: the safe hold until a new trajectory, target or parameter."""
        if self.tripped is None:
            self.tripped = reason
            self.stats["guard_trips"] += 1
            d = settings.derive_joint_gains("pd", self.model.mass_matrix(self._q_last),
                                            np.full(self.model.n, settings.DEFAULTS[
                                                "natural_frequency"]), np.ones(self.model.n))
            self._hold_kd = d["kv"]
            self.get_logger().error(f"safe hold (gravity and joint damping): {reason}; send a "
                                    f"trajectory or target, or set a parameter, to resume")

    def _clear_trip(self, why: str, hold: bool = True) -> None:
        """Leave the safe hold: the reference from the measured configuration (``hold``; a new
        trajectory already starts there), integrators at zero, the guard re-armed."""
        self.get_logger().info(f"{why} ends the safe hold: the law resumes from the measured "
                               f"configuration")
        self.tripped = None
        if hold:
            self._hold(self._q_last)
        self.loop.law.reset()
        self.loop.guard.reset()

    def _hold_command(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The safe hold while states flow (model order): τ = g(q) − K_d q̇, clamped, with K_d
        the derived PD K_v (stable by the check). States flow, so g(q) is exact; stale_command
        is for when they do not."""
        tau = self.model.gravity(q)
        tau -= self._hold_kd * v
        return np.clip(tau, self.loop.lower, self.loop.upper)

    # ------------------------------------------------------------------ state -> command
    def _state_vectors(self, msg: JointState) -> tuple[np.ndarray, np.ndarray]:
        key = tuple(msg.name)
        idx = self._index.get(key)
        if idx is None:
            missing = [j for j in self.model.joint_names if j not in key]
            if missing:
                raise StateError(f"/joint_states lacks joints {missing}")
            if len(set(key)) != len(key):
                raise StateError("/joint_states names a joint twice")
            idx = np.array([key.index(j) for j in self.model.joint_names])
            if len(self._index) > 64:
                self._index.clear()
            self._index[key] = idx
        if len(msg.position) != len(key) or len(msg.velocity) != len(key):
            raise StateError(f"/joint_states has {len(key)} names, {len(msg.position)} "
                             f"positions, {len(msg.velocity)} velocities; they must agree")
        return (np.frombuffer(msg.position, dtype=float)[idx],
                np.frombuffer(msg.velocity, dtype=float)[idx])

    def _on_state(self, msg: JointState) -> None:
        t0 = time.perf_counter()
        try:
            q, v = self._state_vectors(msg)
            t = stamp_to_sec(msg.header.stamp)
            # On the normal path loop.step refuses a non-finite state; off it, check first,
            # so the log names the NaN and a reset never holds one.
            if self._t_prev is not None and t == self._t_prev:
                # the same state again: a lockstep sim re-offering the state it waits on (it
                # saw our safe command, or our answer is late or was lost before matching):
                # the same answer again, which names that state, so it is never taken twice
                self._note_reoffer()
                self._cmd_pub.publish(self._cmd)
                return
            if self.reference is None:
                check_state(q, v)
                _check_stamp(t)
                self._begin(q, "first state")
                self._rebuild_at(q, "gains at the first state")
            elif self.stale:
                check_state(q, v)
                _check_stamp(t)
                if self._paused(t):
                    self._resume(t)
                else:
                    self._begin(q, "states are back")
            elif self._t_prev is not None and t < self._t_prev:
                check_state(q, v)
                raise StateError(f"state stamped {t:.6f} s is older than the last one "
                                 f"({self._t_prev:.6f} s); a restarted sim is taken up after "
                                 f"state_timeout")
            _check_stamp(t)
            dt = 0.0 if self._t_prev is None else min(t - self._t_prev, MAX_DT)
            if self.loop.law.space == "task":
                q_d, v_d, a_d = self.task_reference.sample(t)
            else:
                q_d, v_d, a_d = self.reference.sample(t)
            if self.tripped is None:
                tau = self.loop.step(q, v, q_d, v_d, a_d, dt)
                if self.loop.guard.reason is not None:
                    self._trip(f"divergence guard: {self.loop.guard.reason}")
            if self.tripped is not None:
                check_state(q, v)
                tau = self._hold_command(q, v)
        except StateError as exc:
            self.stats["states_rejected"] += 1
            self._bad_input.warn(f"state rejected, no command: {exc}")
            return
        if dt > 0:
            self._dts.append(dt)
            if not self._period_checked and len(self._dts) == PERIOD_SAMPLES:
                self._period_checked = True
                if self._period() > self._built.period * 1.01:
                    self._rebuild_at(q, f"the measured period {self._period() * 1e3:.3g} ms")
        self._cmd.data = tau[self._out].tolist()
        stamp = msg.header.stamp
        self._answer.label = f"{ANSWER_LABEL}{stamp.sec * 1_000_000_000 + stamp.nanosec}"
        t_pub = time.perf_counter()
        self._cmd_pub.publish(self._cmd)
        t1 = time.perf_counter()
        self._compute_us.append((t_pub - t0) * 1e6)
        self._publish_us.append((t1 - t_pub) * 1e6)
        if self._t_wall_prev is not None:
            self._period_us.append((t0 - self._t_wall_prev) * 1e6)
        self._t_wall_prev = t0
        self._t_prev = self._t_last = t
        self._q_last = q
        self._last_valid_wall = t1
        self.stats["states"] += 1
        self.stats["commands"] += 1
        self._monitor_count += 1
        if self._monitor_count >= self._monitor_every:
            self._monitor_count = 0
            if self.loop.law.space == "task":
                self._publish_task(msg.header.stamp, q_d)
            else:
                self._publish_reference(msg.header.stamp, q, v, q_d, v_d, tau)

    def _paused(self, t: float) -> bool:
        """After stale states: did the plant wait for us? Its time goes on from where it was by
        at most one period (a lockstep sim steps only on an answer), so the arm did not move."""
        period = self._period() or float(self._values["loop_period"])
        return self._t_prev is not None and 0.0 <= t - self._t_prev <= 1.5 * period

    def _resume(self, t: float) -> None:
        """A pause in which the plant did not move: go on as if nothing happened (reference,
        trajectory and integrators as they were)."""
        self.stale = False
        self.stats["pauses"] += 1
        self.get_logger().info(f"states are back at t = {t:.3f} s, the plant waited for us "
                               f"(lockstep pause): the run goes on")

    def _note_reoffer(self) -> None:
        """A re-offered state: the plant is a lockstep sim, alive and waiting for its answer."""
        self.stats["reoffers"] += 1
        self._last_valid_wall = time.perf_counter()
        if not self.lockstep:
            self.lockstep = True
            self.get_logger().info("the sim re-offered a state: lockstep plant, pauses are not "
                                   "faults")
        if self.stale:
            self.stale = False
            self.stats["pauses"] += 1

    def _hold(self, q: np.ndarray) -> None:
        """Both references hold the configuration q: joints at q, the task frame at T(q)."""
        T = self._pose(q)
        if self.reference is None:
            self.reference = Reference(self.model.joint_names, q)
            self.task_reference = TaskReference(T)
        else:
            self.reference.hold_at(q)
            self.task_reference.hold_at(T)

    def _pose(self, q: np.ndarray) -> pin.SE3:
        """T(q) of the task frame (the frame settings.task_config resolves, as the law's)."""
        frame = self._values["task_frame"] or self.model.default_task_frame
        return self.model.frame_placement(q, frame)

    def _begin(self, q: np.ndarray, why: str) -> None:
        """(Re)start: hold the measured position, integrators at zero."""
        self._hold(q)
        self.loop.law.hold_posture(q)
        self.loop.law.reset()
        self._t_prev = None
        if self.stale:
            self.stale = False
        self.get_logger().info(f"{why}: holding q = {np.round(q[self._out], 4).tolist()}")

    def _publish_reference(self, stamp, q, v, q_d, v_d, tau) -> None:
        o = self._out
        r, e = self._ref_msg, self._err_msg
        r.header.stamp = e.header.stamp = stamp
        r.position, r.velocity, r.effort = q_d[o].tolist(), v_d[o].tolist(), tau[o].tolist()
        e.position, e.velocity = (q_d - q)[o].tolist(), (v_d - v)[o].tolist()
        self._ref_pub.publish(r)
        self._err_pub.publish(e)

    def _publish_task(self, stamp, T_d: np.ndarray) -> None:
        law = self.loop.law
        r, e = self._task_ref_msg, self._task_err_msg
        r.header.stamp = e.header.stamp = stamp
        se3_to_pose(T_d, r.pose)
        e.position, e.velocity = law.error.tolist(), law.error_rate.tolist()
        self._task_ref_pub.publish(r)
        self._task_err_pub.publish(e)

    # ------------------------------------------------------------------ trajectories
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        if self.reference is None:
            self._reject_trajectory("no /joint_states received yet")
            return
        if self.loop.law.space == "task":
            self._reject_trajectory(f"a joint trajectory while the task-space law "
                                    f"{self.loop.law.name} runs; send ~/task_trajectory or "
                                    f"switch controller to a joint law")
            return
        now = self._t_last
        stamp = stamp_to_sec(msg.header.stamp)
        start = now if stamp == 0.0 else stamp
        if self.tripped is not None:  # after a safe hold, a new motion starts where the arm is
            self.reference.hold_at(self._q_last)
        try:
            traj = self.reference.start(msg.joint_names, trajectory_points(msg), start, now)
        except MotionControlError as exc:
            self._reject_trajectory(str(exc))
            return
        self.stats["trajectories"] += 1
        if self.tripped is not None:
            self._clear_trip("a new trajectory", hold=False)
        self.get_logger().info(
            f"trajectory accepted: {len(msg.points)} points for {len(traj.indices)} joints, "
            f"{traj.fields} segments, until t = {traj.end_time:.3f} s")

    def _task_input_refused(self, kind: str) -> str | None:
        """Why a task-space input cannot be taken now, or None. Under a task law it is followed
        by the law (Method 2), under a joint law through inverse kinematics (Method 1)."""
        if self.reference is None:
            return "no /joint_states received yet"
        return None

    @property
    def _method1(self) -> bool:
        return self.loop.law.space != "task"

    def _start_method1(self, points, start: float, now: float):
        """Method 1: the task trajectory through inverse kinematics into the joint reference.
        It starts where the joint reference will be at max(now, start), converted whole (or
        refused whole) before anything moves."""
        t0 = max(now, start)
        q, v, a = self.reference.sample(t0)
        task = self._built.task
        conv = Method1(self.model, task.frame, METHOD1_POSTURE_RATE, task.posture,
                       task.damping, task.manipulability_threshold)
        J = conv.jacobian(q)
        pin.forwardKinematics(self.model.model, conv.data, q, v, np.zeros(self.model.n))
        drift = pin.getFrameClassicalAcceleration(self.model.model, conv.data, conv.fid,
                                                  pin.LOCAL_WORLD_ALIGNED).vector
        current = (self.model.frame_placement(q, task.frame), J @ v, J @ a + drift)
        traj = TaskTrajectory(points, start, now, current)
        samples = conv.convert(traj.sample, t0, traj.end_time, METHOD1_PERIOD, q,
                               rates=self._built.method1_rates)
        joint_points = [Point(samples.q[k], samples.v[k], samples.a[k], samples.t[k] - t0)
                        for k in range(1, len(samples.t))]
        if joint_points:
            self.reference.start(self.model.joint_names, joint_points, t0, now)
        return traj, len(samples.t)

    def _on_task_trajectory(self, msg: MultiDOFJointTrajectory) -> None:
        why = self._task_input_refused("task trajectory")
        if why:
            self._reject_trajectory(why)
            return
        now = self._t_last
        stamp = stamp_to_sec(msg.header.stamp)
        start = now if stamp == 0.0 else stamp
        try:
            check_frame_id(msg.header.frame_id, self.model.base_frame)
            points = task_points(msg, self._built.task.frame)
            # Method 1's conversion solves the path itself (and refuses it with the time and the
            # joint): only the reach bound here; Method 2 gets the IK check per pose
            self._check_reachable(_poses(points), solve=not self._method1)
            if self._method1:
                if self.tripped is not None:
                    self.reference.hold_at(self._q_last)
                traj, k = self._start_method1(points, start, now)
                how = (f"Method 1 under {self.loop.law.name}: {k} joint samples, "
                       f"{self._built.method1_rates} rates")
            else:
                if self.tripped is not None:
                    self.task_reference.hold_at(self._pose(self._q_last))
                traj = self.task_reference.start(points, start, now)
                how = f"Method 2: {self.loop.law.name}"
        except MotionControlError as exc:
            self._reject_trajectory(str(exc))
            return
        self.stats["trajectories"] += 1
        if self.tripped is not None:
            self._clear_trip("a new task trajectory", hold=False)
        self.get_logger().info(f"task trajectory accepted: {len(msg.points)} poses "
                               f"({traj.fields}) until t = {traj.end_time:.3f} s ({how})")

    def _on_target_pose(self, msg: PoseStamped) -> None:
        why = self._task_input_refused("target pose")
        if why is None:
            try:
                check_frame_id(msg.header.frame_id, self.model.base_frame)
                T = pose_to_se3(msg.pose, "target pose")
                q_target = self._check_reachable([T])
            except MotionControlError as exc:
                why = str(exc)
        if why:
            self.stats["targets_rejected"] += 1
            self._bad_input.warn(f"target pose rejected, current motion continues: {why}")
            return
        if self.tripped is not None:
            self._clear_trip("a new target")
        if self._method1:  # regulation in joint space to the IK solution (Method 1)
            self.reference.hold_at(q_target)
        else:
            self.task_reference.hold_at(T)
        self.stats["targets"] += 1
        self.get_logger().info(f"target pose accepted: p = "
                               f"{np.round(T.translation, 4).tolist()}"
                               + (f" (Method 1: q_d = {np.round(q_target[self._out], 4).tolist()})"
                                  if self._method1 else ""))

    def _check_reachable(self, poses, solve: bool = True) -> np.ndarray:
        """MotionControlError unless every pose (pin.SE3) is within the arm's reach and (with
        ``solve``) has an inverse-kinematics solution inside the joint limits, warm-started pose
        to pose; the solution for the last pose (n,), or the measured q without ``solve``."""
        fid = self.model.frame_id(self._built.task.frame)
        if fid not in self._reach:  # per task frame (task_frame may change)
            self._reach[fid] = ik.reach(self.model.model, fid)
        center, radius = self._reach[fid]
        q = self._q_last
        for i, T in enumerate(poses):
            where = "target" if len(poses) == 1 else f"pose {i}"
            d = float(np.linalg.norm(T.translation - center))
            if d > radius:
                raise MotionControlError(
                    f"{where} is outside the workspace: {d:.3f} m from the first joint, the "
                    f"arm reaches at most {radius:.3f} m")
            if not solve:
                continue
            res = ik.solve(self.model.model, fid, T, q, self.model.lower, self.model.upper)
            if not res.success:
                raise MotionControlError(
                    f"{where} cannot be reached inside the joint limits: the closest "
                    f"configuration found misses it by {res.position_error:.3g} m and "
                    f"{res.rotation_error:.3g} rad")
            q = res.q
        return q

    def _reject_trajectory(self, why: str) -> None:
        self.stats["trajectories_rejected"] += 1
        self._bad_input.warn(f"trajectory rejected, current motion continues: {why}")

    # ------------------------------------------------------------------ watchdog, diagnostics
    def _state_timeout(self) -> float:
        return float(self.get_parameter("state_timeout").value)

    def _watchdog(self) -> None:
        now = time.perf_counter()
        late = self._watchdog_tick is not None and now - self._watchdog_tick > 3 * WATCHDOG_PERIOD
        self._watchdog_tick = now
        if self._last_valid_wall is None or late:
            # a late tick means this process itself was stalled: states may be waiting in the
            # queue, so the age proves nothing yet (measured: whole-process stalls of ~0.5 s on
            # a 2-core machine while another ROS process starts)
            return
        age = now - self._last_valid_wall
        if age <= self._state_timeout():
            return
        if not self.stale:
            self.stale = True
            self._stale_logged = False
        if not self._stale_logged and (not self.lockstep or age > LOCKSTEP_DEAD):
            self._stale_logged = True
            self.get_logger().warn(f"/joint_states stale for {age:.3f} s > state_timeout: "
                                   f"commanding {self._stale_command} torque")
        self._safe_cmd.data = self.safe_command().tolist()
        self._cmd_pub.publish(self._safe_cmd)
        self.stats["safe_commands"] += 1

    def safe_command(self) -> np.ndarray:
        """The command while stale, in ``joints`` order: zero, or g(q_last) clamped."""
        if self._stale_command == "gravity":
            g = self.model.gravity(self._q_last)
            return np.clip(g, self.loop.lower, self.loop.upper)[self._out]
        return np.zeros(self.model.n)

    def diagnostics(self) -> DiagnosticStatus:
        """The control loop's health as one DiagnosticStatus."""
        st = DiagnosticStatus(name=f"{self.get_fully_qualified_name()}: control loop",
                              hardware_id=self.model.name)
        waiting = self._last_valid_wall is None
        paused = self.stale and self.lockstep and not self._stale_logged
        st.level = (DiagnosticStatus.ERROR if self.tripped else
                    DiagnosticStatus.OK if paused else
                    DiagnosticStatus.WARN if (self.stale or waiting) else DiagnosticStatus.OK)
        st.message = (f"safe hold: {self.tripped}" if self.tripped else
                      "waiting for /joint_states" if waiting else
                      "lockstep sim paused" if paused else
                      "stale /joint_states: safe command" if self.stale else "running")

        def pct(values, p):
            return f"{np.percentile(values, p):.1f}" if values else "nan"

        c, pr, pu = list(self._compute_us), list(self._period_us), list(self._publish_us)
        kv = {
            "law": self.loop.law.name,
            "gains": self._built.describe(),
            "guard": "tripped" if self.tripped else "armed",
            "plant": "lockstep" if self.lockstep else "unknown",
            "watchdog": "stale" if self.stale else "ok",
            "saturations": str(self.loop.saturations),
            "compute_us_median": pct(c, 50), "compute_us_p99": pct(c, 99),
            "compute_us_max": f"{max(c):.1f}" if c else "nan",
            "publish_us_median": pct(pu, 50),
            "period_us_median": pct(pr, 50), "period_us_p99": pct(pr, 99),
            "period_us_max": f"{max(pr):.1f}" if pr else "nan",
            **{k: str(v) for k, v in self.stats.items()},
        }
        law = self.loop.law
        if law.space == "task" and not waiting and not self.tripped:
            sigma = np.linalg.svd(law.jacobian, compute_uv=False)
            kv.update({"task_frame": law.task.frame,
                       "manipulability": f"{law.manipulability:.4g}",
                       "sigma_min": f"{sigma[-1]:.4g}",
                       "damping_sq": f"{law.damping_sq:.3g}"})
            if law.damping_sq > 0 and not self.stale:
                st.level = DiagnosticStatus.WARN
                st.message = (f"near a singularity: manipulability {law.manipulability:.3g} < "
                              f"{law.task.manipulability_threshold:g}, damped least squares")
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        return st

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostics()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    """``controller`` executable."""
    from motion_control.ros.run import executor_choice, run

    return run([ControllerNode], args, executor=executor_choice(args))


if __name__ == "__main__":
    raise SystemExit(main())
