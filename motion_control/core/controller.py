"""The motion controller's behaviour, without ROS: states in, commands out.

``ControllerCore`` holds everything the node does besides decoding and publishing: the law and
its parameters (a change is validated whole, nothing half-applied), the references (joint and
task), the restart / stale / time-went-back state machine, the lockstep protocol's re-offers,
the watchdog's decisions, the divergence guard's safe hold, task inputs through Method 1 or 2,
timing statistics and the diagnostics. Every behaviour is testable in-process
(test/test_controller_core.py); the node (motion_control.ros.controller_node) is wiring.

Vectors are in model joint order inside, and in command order (the ``joints`` parameter) at
the edges: ``on_state`` returns the command in command order.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable, Generator, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from motion_control.core import ik, parameters, settings
from motion_control.core.errors import MotionControlError, StateError, TrajectoryError
from motion_control.core.follow import (
    CANCELED,
    INVALID_GOAL,
    PATH_TOLERANCE_VIOLATED,
    PREEMPTED,
    SUCCESSFUL,
    GoalMonitor,
    Outcome,
    default_tolerances,
    goal_tolerances,
    refusal_code,
)
from motion_control.core.loop import ControlLoop, check_state
from motion_control.core.method1 import Method1
from motion_control.core.metrics import Window, window_figures
from motion_control.core.model import RobotModel
from motion_control.core.task_trajectory import (
    TaskPoint,
    TaskReference,
    TaskTrajectory,
    unit_quaternion_matrix,
    validate_task_points,
)
from motion_control.core.throttle import Throttle
from motion_control.core.trajectory import Point, Reference

THROTTLE = 1.0  # s between repeats of one log line about bad input
LOCKSTEP_DEAD = 2.0  # s: a lockstep sim silent this long is reported stale (WARN)
WATCHDOG_PERIOD = 0.02  # s between watchdog ticks (the node's steady timer)
PERIOD_SAMPLES = 50  # state periods measured before the stability check uses them
METHOD1_PERIOD = 0.005  # s between the joint samples of a Method 1 conversion (quintic between)
METHOD1_POSTURE_RATE = 1.0  # 1/s: Method 1's null-space pull towards the posture (7-DoF)
TARGET_SPEED_FRACTION = 0.5  # of the URDF velocity limit: a Method 1 target's peak joint speed
TARGET_MIN_TIME = 1.0  # s: the shortest move to a target (Method 1)
MAX_DT = 0.1  # s; a longer gap between states does not feed the integrator
#: /diagnostics' timing windows: the last second at 1 kHz, the commands since the message before
#: (5,000 samples held the loop thread ~0.15 ms per series)
TIMING_SAMPLES = 1000
OK, WARN, ERROR = 0, 1, 2  # diagnostic levels, as diagnostic_msgs/DiagnosticStatus's
#: the lockstep protocol's command labels (layout.dim[0].label), shared by the controller node
#: and the sim: the watchdog's safe command, which a realtime sim or a driver applies like any
#: command and a lockstep sim never steps on (it re-offers its state) ...
SAFE_LABEL = "safe_command"
#: ... and every answer's "answers <stamp ns>": a lockstep sim steps only on the answer to the
#: state it waits on (a late duplicate is not taken for the next one); ros2_control's effort
#: controllers ignore the layout
ANSWER_LABEL = "answers "


class LoopTiming:
    """Wall-clock figures of the last TIMING_SAMPLES commands (µs): compute (state in →
    publish call), the publish call itself, and the period between states."""

    def __init__(self) -> None:
        self.compute_us = Window(TIMING_SAMPLES)
        self.publish_us = Window(TIMING_SAMPLES)
        self.period_us = Window(TIMING_SAMPLES)
        #: the longest a parameter change (a law switch builds and checks the new law) held
        #: the thread that steps the loop, ms
        self.parameter_ms_max = 0.0
        self._t_prev: float | None = None

    def add(self, t_in: float, t_publish: float, t_done: float) -> None:
        """One command: state callback entered at t_in, publish called at t_publish and
        returned at t_done (s, one monotonic clock)."""
        self.compute_us.append((t_publish - t_in) * 1e6)
        self.publish_us.append((t_done - t_publish) * 1e6)
        if self._t_prev is not None:
            self.period_us.append((t_in - self._t_prev) * 1e6)
        self._t_prev = t_in

    def summary(self) -> dict[str, str]:
        """The figures as text: median, p99 and max of each series (µs), "nan" when empty.

        publish_us_max is the longest publish call: the middleware can hold the command's write
        (Fast DDS, 60-350 ms, on a 2-core machine where several processes started)."""
        out = {}
        for name, values in (("compute_us", self.compute_us), ("publish_us", self.publish_us),
                             ("period_us", self.period_us)):
            median, p99, top = window_figures(values, (50.0, 99.0))
            out |= {f"{name}_median": f"{median:.1f}", f"{name}_p99": f"{p99:.1f}",
                    f"{name}_max": f"{top:.1f}"}
        out["parameter_change_ms_max"] = f"{self.parameter_ms_max:.2f}"
        return out

    def __repr__(self) -> str:
        return f"LoopTiming({len(self.compute_us)} samples)"


def poses(points: Sequence[TaskPoint]) -> list[pin.SE3]:
    """The poses of task points (pin.SE3 each), validated as TaskTrajectory validates them
    (finite, quaternions unit to its tolerance and normalised): TrajectoryError otherwise."""
    validate_task_points(points)
    return [pin.SE3(unit_quaternion_matrix(p.quaternion), np.asarray(p.position, dtype=float))
            for p in points]


def check_frame_id(frame_id: str, base: str) -> None:
    """Poses must be in the model's base frame ("" means it)."""
    if frame_id not in ("", base):
        raise TrajectoryError(f"header.frame_id {frame_id!r} is not the model's base frame "
                              f"{base!r}; poses must be given in it")


class ParameterChange(NamedTuple):
    """A set of parameter changes accepted whole (ControllerCore.accept_parameters), ready to
    apply: the changes, those of them the law depends on, the law built from them (None when
    none does) and the name of the law in force when it was accepted."""

    changes: dict[str, Any]
    law_changes: dict[str, Any]
    built: settings.Built | None
    law_before: str

    def describe(self) -> str:
        """The log line of an applied change."""
        if self.built is None:
            return f"applied {self.changes}"
        return f"applied {self.law_changes}; law {self.law_before} -> {self.built.describe()}"


class ControllerCore:
    """One controller: ``on_state`` → the command; trajectories, targets and parameter changes
    in; ``watchdog`` and ``diagnostics`` when the node's timers ask.

    model: the RobotModel; values: parameter name → value (core.parameters.CONTROLLER; missing
    ones take their defaults); log: any logger with info/warning/error (the node's); clock:
    the wall clock of the watchdog (s, monotonic).

    >>> from motion_control.core.model import RobotModel
    >>> core = ControllerCore(RobotModel.load(robot="pendulum"), {"controller": "pd_gravity"})
    >>> tau = core.on_state(["pendulum_joint"], [0.0], [0.0], 0.0)  # first state: hold there
    >>> core.on_trajectory(["pendulum_joint"], [Point([0.5], (), (), 1.0)], 0.0) is None
    True
    """

    def __init__(self, model: RobotModel, values: Mapping[str, Any] | None = None,
                 log: Any = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.model = model
        self.log = log or logging.getLogger("motion_controller")
        self._bad_input = Throttle(self.log, THROTTLE)
        self.clock = clock
        given = dict(values or {})
        node = {**parameters.defaults(parameters.NODE), **{
            k: v for k, v in given.items() if k in parameters.defaults(parameters.NODE)}}
        parameters.check_all(parameters.NODE, node)
        self.state_timeout = float(node["state_timeout"])
        self.monitor_every = int(node["monitor_every"])
        #: FollowJointTrajectory: its parameters, the active goal, and how the last one ended
        self._follow_params = parameters.FOLLOW + parameters.joint_constraints(model.joint_names)
        follow = {**parameters.defaults(self._follow_params),
                  **{k: v for k, v in given.items() if k.startswith("constraints.")}}
        parameters.check_all(self._follow_params, follow)
        self._follow = follow
        self.goal: GoalMonitor | None = None
        #: called with the Outcome when the active goal ends (the node ends its goal handle)
        self.on_goal_end: Callable[[Outcome], None] | None = None
        self.refusal: MotionControlError | None = None  # why the last input was refused
        self._values = {k: given.get(k, d) for k, d in settings.DEFAULTS.items()}
        built = settings.build(model, self._values)
        self.loop = ControlLoop(built.law, built.effort_limit)
        self._built = built
        n = model.n
        self.out = model.user_order  # model order -> command (``joints``) order
        self._out_identity = bool((self.out == np.arange(n)).all())
        self.joint_names = [model.joint_names[i] for i in self.out]
        self.reference: Reference | None = None
        self.task_reference: TaskReference | None = None
        self._dts: deque[float] = deque(maxlen=PERIOD_SAMPLES)  # sim-time state periods
        self._period_checked = False
        self.tripped: str | None = None  # the guard's (or the check's) reason, until cleared
        self._hold_kd = np.zeros(n)
        self.lockstep = False  # set once the plant shows it waits for us (a re-offered state)
        self.stale = False
        self._stale_logged = False
        self._reach: dict[int, tuple[np.ndarray, float]] = {}
        self._index: dict[tuple[str, ...], np.ndarray] = {}
        self._t_prev: float | None = None
        self.t_last = 0.0  # the last state's time (s)
        self.q = np.zeros(n)  # the last valid state and what was computed from it (model order)
        self.v = np.zeros(n)
        self.q_d: Any = np.zeros(n)  # task laws: the pose T_d (pin.SE3)
        self.v_d = np.zeros(n)
        self.a_d = np.zeros(n)
        self.tau = np.zeros(n)
        self.command = np.zeros(n)  # the last command sent (command order)
        self.resend = False  # on_state answered a re-offered state with the last command
        self.monitor = False  # on_state: this command's reference and error are due
        self._monitor_count = 0
        self._last_valid_wall: float | None = None
        self._watchdog_tick: float | None = None
        self.timing = LoopTiming()
        #: the last trajectory / target input's outcome in words ("trajectory accepted: ..."
        #: or the reason it was refused): what the node's ~/trajectory_status answers with
        self.outcome = ""
        self.stats = {"states": 0, "states_rejected": 0, "trajectories": 0,
                      "trajectories_rejected": 0, "targets": 0, "targets_rejected": 0,
                      "commands": 0, "safe_commands": 0, "guard_trips": 0, "pauses": 0,
                      "reoffers": 0, "goals_succeeded": 0, "goals_aborted": 0,
                      "goals_canceled": 0}

    def __repr__(self) -> str:
        return (f"ControllerCore({self.model.name}, {self.loop.law.name}, "
                f"{'tripped' if self.tripped else 'stale' if self.stale else 'running'}, "
                f"{self.stats['commands']} commands)")

    @property
    def law(self):
        return self.loop.law

    @property
    def task_frame(self) -> str:
        return self._built.task.frame

    def describe(self) -> str:
        """The law and the gains in force, one line."""
        return self._built.describe()

    # ------------------------------------------------------------------ parameters
    def set_parameters(self, changes: Mapping[str, Any]) -> str | None:
        """Apply a set of parameter changes whole, or none of them: None, or the reason.
        ``accept_parameters`` then ``apply_parameters``, on one thread."""
        try:
            change = self.accept_parameters(changes)
        except MotionControlError as exc:
            return str(exc)
        self.apply_parameters(change)
        if change.built is not None:
            self.log.info(change.describe())
        return None

    def accept_parameters(self, changes: Mapping[str, Any]) -> ParameterChange:
        """``accept_steps`` run to the end: the accepted change, or the MotionControlError."""
        return settings.run_steps(self.accept_steps(changes))

    def accept_steps(self, changes: Mapping[str, Any]
                     ) -> Generator[None, None, ParameterChange]:
        """Validate a set of parameter changes as the whole configuration they make, and build
        the law it describes (derived at the last state, checked at the measured period): the
        verdict, and what ``apply_parameters`` puts in force. Raises the MotionControlError
        naming what to change (logged as a warning); nothing is applied.

        The costly part of a switch (the gains, the law, the stability check: ~1 ms in-process,
        several live) is here, in steps (a generator, settings.build_steps): the node runs one
        step per period, in the slack after a command. Until the last step it only reads the
        core (the configuration and period at its start); the last keeps the law values
        accepted, so the next change is validated on top of this one even before it is
        applied."""
        q = self.q if self.reference is not None else None
        period = self.period()
        values = self._values
        try:
            for name in changes:
                p = parameters.BY_NAME.get(name)
                if p is not None and p.read_only:
                    raise MotionControlError(f"{name} is read-only: it is set at start")
            parameters.check_all(parameters.NODE, changes)
            parameters.check_all(self._follow_params, changes)
            unknown = [k for k in changes if k.startswith("constraints.")
                       and k not in {p.name for p in self._follow_params}]
            if unknown:
                raise MotionControlError(f"{unknown[0]}: no such parameter; per-joint "
                                         f"constraints are constraints.<joint>.trajectory and "
                                         f".goal for the joints {self.model.joint_names}")
            law_changes = {k: v for k, v in changes.items() if k in settings.DEFAULTS}
            built = None
            if law_changes:
                built = yield from settings.build_steps(self.model, {**values, **law_changes},
                                                        q, period)
        except MotionControlError as exc:
            self.log.warning(f"refused {dict(changes)}: {exc}")
            raise
        self._values = {**self._values, **law_changes}
        return ParameterChange(dict(changes), law_changes, built, self.loop.law.name)

    def apply_parameters(self, change: ParameterChange) -> None:
        """Put an accepted change in force (on the loop's thread, between two states; cannot
        fail): node settings, the new law bumpless (the reference goes on, integrators
        restart), the safe hold left. A switch to a task law ends an active goal."""
        changes = change.changes
        self.state_timeout = float(changes.get("state_timeout", self.state_timeout))
        self.monitor_every = int(changes.get("monitor_every", self.monitor_every))
        self._follow.update({k: v for k, v in changes.items() if k in self._follow})
        built = change.built
        if built is None:
            return
        if built.law.space == "task" and self.goal is not None:
            self._end_goal(Outcome("aborted", INVALID_GOAL, f"Aborted: the controller switched "
                                   f"to the task-space law {built.law.name}"))
        old = self.loop.law
        self._built = built  # first: hold() takes the new task_frame
        if built.law.space != old.space and self.reference is not None:
            self.hold(self.q)  # joint <-> task: the new space's reference holds q
        if self.reference is not None:
            built.law.hold_posture(self.q)
        self._apply(built)
        if self.tripped is not None and self.reference is not None:
            self._clear_trip("a parameter change")

    def _apply(self, built: settings.Built) -> None:
        self.loop.set_law(built.law)
        self.loop.set_effort_limit(built.effort_limit)
        self._built = built

    def period(self) -> float | None:
        """The measured state period (median of the last sim-time periods), or None."""
        # window_figures, not np.median: its first call imports numpy.ma (~8 ms, measured),
        # and it is first called on the step path (the period check, a law switch)
        return window_figures(self._dts, (50.0,))[0] if len(self._dts) >= 10 else None

    # ------------------------------------------------------------------ safety
    def _rebuild_at(self, q: np.ndarray, why: str) -> None:
        """Derive the gains again at q and the measured period, and check them; a failure
        trips the controller into its safe hold with the reason (nothing else can refuse it)."""
        try:
            built = settings.build(self.model, self._values, q, self.period())
        except MotionControlError as exc:
            self._trip(f"the gains in force fail the check {why}: {exc}")
            return
        built.law.hold_posture(q)
        self._apply(built)
        self.log.info(f"{why}: {built.describe()}")

    def _trip(self, reason: str) -> None:
        """Stop commanding the law: the safe hold until a new trajectory, target or parameter."""
        if self.tripped is not None:
            return
        self.tripped = reason
        self.stats["guard_trips"] += 1
        n = self.model.n
        omega = np.full(n, settings.DEFAULTS["natural_frequency"])
        self._hold_kd = settings.derive_joint_gains("pd", self.model.mass_matrix(self.q), omega,
                                                    np.ones(n))["kv"]
        self.log.error(f"safe hold (gravity and joint damping): {reason}; send a trajectory or "
                       f"target, or set a parameter, to resume")
        if self.goal is not None:
            self._end_goal(Outcome("aborted", PATH_TOLERANCE_VIOLATED,
                                   f"Aborted: the arm cannot follow: {reason}"))

    def _clear_trip(self, why: str, hold: bool = True) -> None:
        """Leave the safe hold: the reference from the measured configuration (``hold``; a new
        trajectory already starts there), integrators at zero, the guard re-armed."""
        self.log.info(f"{why} ends the safe hold: the law resumes from the measured "
                      f"configuration")
        self.tripped = None
        if hold:
            self.hold(self.q)
        self.loop.law.reset()
        self.loop.guard.reset()

    def hold_command(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The safe hold while states flow (model order): τ = g(q) − K_v q̇, clamped, with K_v
        the derived PD K_v (stable by the check). States flow, so g(q) is exact; stale_command
        is for when they do not."""
        tau = self.model.gravity(q) - self._hold_kd * v
        return np.clip(tau, self.loop.lower, self.loop.upper)

    # ------------------------------------------------------------------ state -> command
    def refuse_state(self, reason: str) -> None:
        """A state that could not be read at all (``reason`` says why): counted and logged
        (throttled) as a refused state; no command."""
        self.stats["states_rejected"] += 1
        self._bad_input.warn(f"state rejected, no command: {reason}")

    def state_vectors(self, names: Sequence[str], position, velocity
                      ) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) in model order from a JointState's names, positions and velocities (any
        order, extra joints ignored); StateError when they do not fit."""
        key = tuple(names)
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
        if len(position) != len(key) or len(velocity) != len(key):
            raise StateError(f"/joint_states has {len(key)} names, {len(position)} "
                             f"positions, {len(velocity)} velocities; they must agree")
        return (np.asarray(position, dtype=float)[idx], np.asarray(velocity, dtype=float)[idx])

    def on_state(self, names: Sequence[str], position, velocity, t: float
                 ) -> np.ndarray | None:
        """The command (command order) for a measured state at time t (s), or None: the state
        was refused (logged, throttled) and nothing is to be sent. ``resend`` tells a
        re-offered state (the same stamp again) answered with the last command."""
        self.resend = False
        try:
            q, v = self.state_vectors(names, position, velocity)
            if self._t_prev is not None and t == self._t_prev:
                # the same state again: a lockstep sim re-offering the state it waits on (it
                # saw our safe command, or our answer is late or was lost before matching):
                # the same answer again, which names that state, so it is never taken twice
                self._note_reoffer()
                self.resend = True
                return self.command
            tau, dt = self._step(q, v, t)
        except StateError as exc:
            self.stats["states_rejected"] += 1
            self._bad_input.warn(f"state rejected, no command: {exc}")
            return None
        if dt > 0:
            self._dts.append(dt)
            if not self._period_checked and len(self._dts) == PERIOD_SAMPLES:
                self._period_checked = True
                if self.period() > self._built.period * 1.01:
                    self._rebuild_at(q, f"the measured period {self.period() * 1e3:.3g} ms")
        self.tau = tau
        self.command = tau if self._out_identity else tau[self.out]  # tau is the step's own
        self._t_prev = self.t_last = t
        self.q, self.v = q, v
        if self.goal is not None:
            self._judge_goal(t, q, v)
        self._last_valid_wall = self.clock()
        self.stats["states"] += 1
        self.stats["commands"] += 1
        self._monitor_count += 1
        self.monitor = self._monitor_count >= self.monitor_every
        if self.monitor:
            self._monitor_count = 0
        return self.command

    def _step(self, q: np.ndarray, v: np.ndarray, t: float) -> tuple[np.ndarray, float]:
        """(τ (n,), dt) for a new state; StateError refuses it."""
        # On the normal path loop.step refuses a non-finite state; off it, check first, so the
        # log names the NaN and a reset never holds one.
        if self.reference is None or self.stale:
            check_state(q, v)
            _check_stamp(t)
            if self.reference is None:
                self._begin(q, "first state")
                self._rebuild_at(q, "gains at the first state")
            elif self._paused(t):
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
        ref = self.task_reference if self.loop.law.space == "task" else self.reference
        self.q_d, self.v_d, self.a_d = ref.sample(t)
        if self.tripped is None:
            tau = self.loop.step(q, v, self.q_d, self.v_d, self.a_d, dt)
            if self.loop.guard.reason is None:
                return tau, dt
            self._trip(f"divergence guard: {self.loop.guard.reason}")
        check_state(q, v)
        return self.hold_command(q, v), dt

    def _paused(self, t: float) -> bool:
        """After stale states: did the plant wait for us? Its time goes on from where it was by
        at most one period (a lockstep sim steps only on an answer), so the arm did not move."""
        period = self.period() or float(self._values["loop_period"])
        return self._t_prev is not None and 0.0 <= t - self._t_prev <= 1.5 * period

    def _resume(self, t: float) -> None:
        """A pause in which the plant did not move: go on as if nothing happened (reference,
        trajectory and integrators as they were)."""
        self.stale = False
        self.stats["pauses"] += 1
        self.log.info(f"states are back at t = {t:.3f} s, the plant waited for us (lockstep "
                      f"pause): the run goes on")

    def _note_reoffer(self) -> None:
        """A re-offered state: the plant is a lockstep sim, alive and waiting for its answer."""
        self.stats["reoffers"] += 1
        self._last_valid_wall = self.clock()
        if not self.lockstep:
            self.lockstep = True
            self.log.info("the sim re-offered a state: lockstep plant, pauses are not faults")
        if self.stale:
            self.stale = False
            self.stats["pauses"] += 1

    def hold(self, q: np.ndarray) -> None:
        """Both references hold the configuration q: joints at q, the task frame at T(q)."""
        T = self.pose(q)
        if self.reference is None:
            self.reference = Reference(self.model.joint_names, q)
            self.task_reference = TaskReference(T)
        else:
            self.reference.hold_at(q)
            self.task_reference.hold_at(T)

    def pose(self, q: np.ndarray) -> pin.SE3:
        """T(q) of the task frame (the frame settings.task_config resolves, as the law's)."""
        return self.model.frame_placement(q, self._built.task.frame)

    def _begin(self, q: np.ndarray, why: str) -> None:
        """(Re)start: hold the measured position, integrators at zero (an active goal ends)."""
        if self.goal is not None:
            self._end_goal(Outcome("aborted", INVALID_GOAL, f"Aborted: {why}: the controller "
                                   f"started again, holding where the arm is"))
        self.hold(q)
        self.loop.law.hold_posture(q)
        self.loop.law.reset()
        self._t_prev = None
        self.stale = False
        self.log.info(f"{why}: holding q = {np.round(q[self.out], 4).tolist()}")

    # ------------------------------------------------------------------ trajectories, targets
    def on_trajectory(self, joint_names: Sequence[str], points: Sequence[Point],
                      stamp: float = 0.0) -> str | None:
        """A joint trajectory (points' times from ``stamp``, 0: now): None when it runs, else
        the reason it was refused (the current motion continues)."""
        try:
            if self.reference is None:
                raise MotionControlError("no /joint_states received yet")
            if self.loop.law.space == "task":
                raise MotionControlError(
                    f"a joint trajectory while the task-space law {self.loop.law.name} runs; "
                    f"send ~/task_trajectory or switch controller to a joint law")
            now = self.t_last
            start = now if stamp == 0.0 else stamp
            if self.tripped is not None:  # after a safe hold, a new motion starts at the arm
                self.reference.hold_at(self.q)
            traj = self.reference.start(joint_names, points, start, now)
        except MotionControlError as exc:
            self.refusal = exc
            return self.reject_trajectory(str(exc))
        return self._accepted("trajectory", f"{len(points)} points for {len(traj.indices)} "
                              f"joints, {traj.fields} segments, until t = {traj.end_time:.3f} s")

    def _accepted(self, what: str, details: str) -> None:
        """A trajectory runs: counted, the safe hold (if any) ended, logged; None."""
        self.stats["trajectories"] += 1
        if self.tripped is not None:
            self._clear_trip(f"a new {what}", hold=False)
        self.outcome = f"{what} accepted: {details}"
        self.log.info(self.outcome)
        if self.goal is not None and self.reference is not None:
            # an active goal now follows this motion, as JTC's goal does a topic trajectory
            self.goal.end_time = self.reference.end_time

    # ------------------------------------------------------------------ FollowJointTrajectory
    def on_goal(self, joint_names: Sequence[str], points: Sequence[Point], stamp: float = 0.0,
                path: Sequence[tuple[str, float, float, float]] = (),
                goal: Sequence[tuple[str, float, float, float]] = (),
                goal_time: float = 0.0) -> tuple[int, str] | None:
        """A FollowJointTrajectory goal: None when it runs (an active goal it replaces ends
        aborted, in JTC's words), else (error_code, reason): refused for the reasons
        ~/joint_trajectory gives, or for its tolerances; then nothing changed and an active
        goal goes on. path, goal: JointTolerance entries (name, position, velocity,
        acceleration); goal_time: goal_time_tolerance (s, 0: the parameter's)."""
        try:
            tol = goal_tolerances(default_tolerances(self._follow, self.model.joint_names),
                                  self.model.joint_names, path, goal, goal_time)
        except MotionControlError as exc:
            return refusal_code(exc, False), self.reject_trajectory(str(exc))
        self.refusal = None
        reason = self.on_trajectory(joint_names, points, stamp)
        if reason is not None:
            return refusal_code(self.refusal, stamp != 0.0), reason
        if self.goal is not None:
            self._end_goal(Outcome("aborted", INVALID_GOAL, PREEMPTED))
        self.goal = GoalMonitor(tol, self.model.joint_names, self.reference.end_time)
        return None

    def cancel_goal(self) -> None:
        """Cancel the active goal: the arm holds the position it has, as JTC's does."""
        if self.goal is None:
            return
        self.log.info(CANCELED)
        self.reference.hold_at(self.q)  # a goal runs only once states have come
        self._end_goal(Outcome("canceled", SUCCESSFUL, ""))

    def _judge_goal(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """The active goal at this state: ended when it succeeds or aborts (an abort holds
        the position the arm has)."""
        if self.tripped is not None:
            return  # _trip ended it
        outcome = self.goal.step(t, self.q_d, q, self.v_d, v)
        if outcome is None:
            return
        if outcome.status == "aborted":
            self.reference.hold_at(q)
            self.log.warning(outcome.text)
        else:
            self.log.info(outcome.text)
        self._end_goal(outcome)

    def _end_goal(self, outcome: Outcome) -> None:
        self.goal = None
        self.stats[f"goals_{outcome.status}"] += 1
        if self.on_goal_end is not None:
            self.on_goal_end(outcome)

    @property
    def method1(self) -> bool:
        """Task inputs go through inverse kinematics (Method 1): a joint law runs."""
        return self.loop.law.space != "task"

    def on_task_trajectory(self, frame_id: str, joint_names: Sequence[str],
                           points: Sequence[TaskPoint], stamp: float = 0.0) -> str | None:
        """A task trajectory of the task frame: None when it runs (a task law follows it, a
        joint law through Method 1), else the reason it was refused."""
        try:
            if self.reference is None:
                raise MotionControlError("no /joint_states received yet")
            check_frame_id(frame_id, self.model.base_frame)
            if list(joint_names) not in ([], [self.task_frame]):  # []: the task_frame
                raise TrajectoryError(f"joint_names {list(joint_names)} must be exactly "
                                      f"[{self.task_frame!r}], the task_frame (or empty)")
            now = self.t_last
            start = now if stamp == 0.0 else stamp
            # Method 1's conversion solves the path itself (and refuses it with the time and
            # the joint): only the reach bound here; Method 2 gets the IK check per pose
            self.check_reachable(poses(points), solve=not self.method1)
            if self.method1:
                if self.tripped is not None:
                    self.reference.hold_at(self.q)
                traj, k = self._start_method1(points, start, now)
                how = (f"Method 1 under {self.loop.law.name}: {k} joint samples, "
                       f"{self._built.method1_rates} rates")
            else:
                if self.tripped is not None:
                    self.task_reference.hold_at(self.pose(self.q))
                traj = self.task_reference.start(points, start, now)
                how = f"Method 2: {self.loop.law.name}"
        except MotionControlError as exc:
            return self.reject_trajectory(str(exc))
        return self._accepted("task trajectory", f"{len(points)} poses ({traj.fields}) until "
                              f"t = {traj.end_time:.3f} s ({how})")

    def _start_method1(self, points: Sequence[TaskPoint], start: float, now: float):
        """Method 1: the task trajectory through inverse kinematics into the joint reference.
        It starts where the joint reference will be at max(now, start), converted whole (or
        refused whole) before anything moves."""
        t0 = max(now, start)
        q, v, a = self.reference.sample(t0)
        task = self._built.task
        conv = Method1(self.model, task.frame, METHOD1_POSTURE_RATE, task.posture,
                       task.damping, task.manipulability_threshold)
        J = conv.jacobian(q)
        pin.forwardKinematics(conv.model, conv.data, q, v, np.zeros(self.model.n))
        drift = pin.getFrameClassicalAcceleration(conv.model, conv.data, conv.fid,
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

    def on_target(self, frame_id: str, T: pin.SE3) -> str | None:
        """Regulate to the pose T of the task frame (a joint law: to its IK solution, Method
        1): None when taken, else the reason it was refused."""
        try:
            if self.reference is None:
                raise MotionControlError("no /joint_states received yet")
            check_frame_id(frame_id, self.model.base_frame)
            q_target = self.check_reachable([T])
        except MotionControlError as exc:
            return self.reject_target(str(exc))
        if self.tripped is not None:
            self._clear_trip("a new target")
        how = f" ({self.loop.law.name})"
        if self.method1:  # to the IK solution in joint space (Method 1), rest to rest
            q_now = self.reference.sample(self.t_last)[0]
            T_move = target_move_time(q_now, q_target, self.model.velocity_limit)
            zero = np.zeros(self.model.n)
            self.reference.start(self.model.joint_names,
                                 [Point(q_target, zero, zero, T_move)], self.t_last, self.t_last)
            how = (f" (Method 1: to q_d = {np.round(q_target[self.out], 4).tolist()} in "
                   f"{T_move:.2f} s)")
        else:  # rest to rest in task space, as long as the joint-space move would take
            T_move = target_move_time(self.q, q_target, self.model.velocity_limit)
            zero = np.zeros(6)
            self.task_reference.start(
                [TaskPoint(T.translation, pin.Quaternion(T.rotation).coeffs(), zero, zero,
                           T_move)], self.t_last, self.t_last)
            how = f" ({self.loop.law.name}, in {T_move:.2f} s)"
        self.stats["targets"] += 1
        self.outcome = f"target pose accepted: p = {np.round(T.translation, 4).tolist()}{how}"
        self.log.info(self.outcome)
        return None

    def check_reachable(self, targets: Sequence[pin.SE3], solve: bool = True) -> np.ndarray:
        """MotionControlError unless every pose is within the arm's reach and (with ``solve``)
        has an inverse-kinematics solution inside the joint limits, warm-started pose to pose;
        the solution for the last pose (n,), or the measured q without ``solve``."""
        fid = self.model.frame_id(self._built.task.frame)
        if fid not in self._reach:  # per task frame (task_frame may change)
            self._reach[fid] = ik.reach(self.model.model, fid)
        center, radius = self._reach[fid]
        q = self.q
        for i, T in enumerate(targets):
            where = "target" if len(targets) == 1 else f"pose {i}"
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

    def reject_trajectory(self, why: str) -> str:
        """Count and log (throttled) a refused trajectory; returns ``why``."""
        self.stats["trajectories_rejected"] += 1
        self.outcome = f"trajectory rejected, current motion continues: {why}"
        self._bad_input.warn(self.outcome)
        return why

    def reject_target(self, why: str) -> str:
        """Count and log (throttled) a refused target; returns ``why``."""
        self.stats["targets_rejected"] += 1
        self.outcome = f"target pose rejected, current motion continues: {why}"
        self._bad_input.warn(self.outcome)
        return why

    # ------------------------------------------------------------------ watchdog, diagnostics
    def watchdog(self) -> np.ndarray | None:
        """One watchdog tick: the safe command (command order) to publish, or None."""
        now = self.clock()
        late = (self._watchdog_tick is not None
                and now - self._watchdog_tick > 3 * WATCHDOG_PERIOD)
        self._watchdog_tick = now
        if self._last_valid_wall is None or late:
            # a late tick means this process itself was stalled: states may be waiting in the
            # queue, so the age proves nothing yet (measured: whole-process stalls of ~0.5 s on
            # a 2-core machine while another ROS process starts)
            return None
        age = now - self._last_valid_wall
        if age <= self.state_timeout:
            return None
        if not self.stale:
            self.stale = True
            self._stale_logged = False
        if not self._stale_logged and (not self.lockstep or age > LOCKSTEP_DEAD):
            self._stale_logged = True
            self.log.warning(f"/joint_states stale for {age:.3f} s > state_timeout: "
                             f"commanding {self._built.stale_command} torque")
        self.stats["safe_commands"] += 1
        return self.safe_command()

    def safe_command(self) -> np.ndarray:
        """The command while stale, in ``joints`` order: zero, or g(q_last) clamped."""
        if self._built.stale_command == "gravity":
            g = self.model.gravity(self.q)
            return np.clip(g, self.loop.lower, self.loop.upper)[self.out]
        return np.zeros(self.model.n)

    def diagnostics(self) -> tuple[int, str, dict[str, str]]:
        """(level OK/WARN/ERROR, message, key → value) of the control loop's health."""
        waiting = self._last_valid_wall is None
        paused = self.stale and self.lockstep and not self._stale_logged
        level = (ERROR if self.tripped else OK if paused else
                 WARN if (self.stale or waiting) else OK)
        message = (f"safe hold: {self.tripped}" if self.tripped else
                   "waiting for /joint_states" if waiting else
                   "lockstep sim paused" if paused else
                   "stale /joint_states: safe command" if self.stale else "running")
        kv = {"law": self.loop.law.name, "gains": self.describe(),
              "guard": "tripped" if self.tripped else "armed",
              "plant": "lockstep" if self.lockstep else "unknown",
              "watchdog": "stale" if self.stale else "ok",
              "saturations": str(self.loop.saturations),
              "effort_limit": ",".join(f"{x:g}" for x in self.loop.upper[self.out]),
              "joints": ",".join(self.joint_names),
              **self.timing.summary(), **{k: str(v) for k, v in self.stats.items()}}
        law = self.loop.law
        if law.space == "task" and not waiting and not self.tripped:
            sigma = np.linalg.svd(law.jacobian, compute_uv=False)
            kv.update({"task_frame": law.task.frame,
                       "manipulability": f"{law.manipulability:.4g}",
                       "sigma_min": f"{sigma[-1]:.4g}", "damping_sq": f"{law.damping_sq:.3g}"})
            if law.damping_sq > 0 and not self.stale:
                level = WARN
                message = (f"near a singularity: manipulability {law.manipulability:.3g} < "
                           f"{law.task.manipulability_threshold:g}, damped least squares")
        return level, message, kv


def target_move_time(q0: np.ndarray, q1: np.ndarray, velocity_limit: np.ndarray) -> float:
    """Duration T (s) of the rest-to-rest quintic from q0 to q1 (n,) whose peak speed
    15/8 |Δq_i| / T is TARGET_SPEED_FRACTION of each joint's velocity limit (at least
    TARGET_MIN_TIME; joints without a limit do not bound it)."""
    vmax = np.where(np.asarray(velocity_limit) > 0, velocity_limit, np.inf)
    return float(max(TARGET_MIN_TIME, np.max(
        1.875 * np.abs(np.asarray(q1) - q0) / (TARGET_SPEED_FRACTION * vmax))))


def _check_stamp(t: float) -> None:
    if not math.isfinite(t):
        raise StateError(f"state stamp {t} is not finite")
