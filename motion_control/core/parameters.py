"""Every parameter of the controller, declared once: name, type, default, description, unit,
range or choices, read-only, and whether a change applies live. No rclpy.

This table is the one source. ``motion_control.ros.parameters`` declares the node's
ParameterDescriptors from it (what ``ros2 param describe`` shows), ``Param.check`` validates a
value with the same facts (``settings.build`` calls it before anything else), and the README's
tables are printed from it (``python -m motion_control.core.parameters``; a test compares).
It plays the part of generate_parameter_library's YAML in a Python package.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from motion_control.core.errors import SettingsError

#: kinds: "double"; "doubles" (one number, or one per joint / task axis: ``-p kp:=100`` and
#: ``kp:=[...]`` both work, so the ROS type is dynamic); "int"; "bool"; "string"; "strings"
KINDS = ("double", "doubles", "int", "bool", "string", "strings")


@dataclass(frozen=True)
class Param:
    """One parameter. ``low``/``high`` bound every number (inclusive; ``low_open``: > low),
    ``choices`` the strings; ``constraint`` is what the range cannot say (one sentence);
    ``live``: a change applies at the next state (else read-only, set at start)."""

    name: str
    kind: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    constraint: str = ""
    read_only: bool = False
    allow_inf: bool = False  # +inf is a value (no limit)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind {self.kind!r} is not one of {KINDS}")

    @property
    def live(self) -> bool:
        return not self.read_only

    def __repr__(self) -> str:
        return f"Param({self.name!r}, {self.kind}, default={self.default!r})"

    def range_text(self) -> str:
        """The range or the choices, as a reader wants them: '> 0', '[0, 1]', 'a | b'."""
        if self.choices:
            return " \\| ".join(f"`{c}`" for c in self.choices)
        if self.low is None and self.high is None:
            return ""
        if self.high is None:
            return f"{'>' if self.low_open else '≥'} {self.low:g}"
        return f"[{self.low:g}, {self.high:g}]"

    def check(self, value: Any) -> Any:
        """``value`` if it has this parameter's type and lies in its range or choices; else
        SettingsError naming the parameter and what it must be."""
        k = self.kind
        if k in ("double", "doubles"):
            # rclpy gives a double array as array.array: any sequence of numbers will do
            listed = k == "doubles" and not isinstance(value, str | bytes) and \
                hasattr(value, "__len__")
            for i, x in enumerate(value if listed else [value]):
                if isinstance(x, bool) or not isinstance(x, int | float):
                    what = "a number or a list of numbers" if k == "doubles" else "a number"
                    raise SettingsError(f"{self.name} must be {what}, got {value!r}")
                self._in_range(float(x), x, f"{self.name}[{i}]" if listed else self.name)
        elif k == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise SettingsError(f"{self.name} must be an integer, got {value!r}")
            self._in_range(float(value), value, self.name)
        elif k == "bool":
            if not isinstance(value, bool):
                raise SettingsError(f"{self.name} must be true or false, got {value!r}")
        elif k == "string":
            if not isinstance(value, str):
                raise SettingsError(f"{self.name} must be a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise SettingsError(f"{self.name} must be one of "
                                    f"{', '.join(repr(c) for c in self.choices)}, got {value!r}")
        elif isinstance(value, str) or not all(isinstance(x, str) for x in value):
            raise SettingsError(f"{self.name} must be a list of strings, got {value!r}")
        return value

    def _in_range(self, x: float, value: Any, where: str) -> None:
        if math.isnan(x) or (math.isinf(x) and not (self.allow_inf and x > 0)):
            raise SettingsError(f"{where} must be finite, got {value!r}")
        below = self.low is not None and (x <= self.low if self.low_open else x < self.low)
        above = self.high is not None and x > self.high
        if below or above:
            raise SettingsError(f"{where} must be {self.range_text()}"
                                f"{' (' + self.unit + ')' if self.unit else ''}, got {value!r}")


_GAIN = "one value for all joints or one per joint; 0 (an entry or all) is derived from " \
        "natural_frequency, damping_ratio and the model at the configuration the law starts"
_TASK_GAIN = "one value or six, [x, y, z, rx, ry, rz]; 0 (an entry or all) is derived from " \
             "task.natural_frequency and task.damping_ratio"

#: the model and the command order: read at start, like ros2_control's
MODEL: tuple[Param, ...] = (
    Param("robot_description", "string", "",
          "URDF text of the arm (the ROS convention); first in precedence", read_only=True),
    Param("urdf_path", "string", "",
          "a URDF file or package:// URI, used when robot_description is empty", read_only=True),
    Param("robot", "string", "iiwa",
          "a built-in arm (iiwa, panda, xarm6, pendulum), used when no URDF is given",
          read_only=True),
    Param("joints", "strings", [],
          "controlled joints, in command order; empty: the robot's arm joints (the "
          "URDF's movable ones); others are locked", read_only=True),
)

#: the law and its settings (settings.build validates them as one configuration)
LAW: tuple[Param, ...] = (
    Param("controller", "string", "inverse_dynamics", "the control law, by the lecture's name",
          choices=("pd", "pid", "pd_feedforward", "pd_gravity", "pd_plus", "inverse_dynamics",
                   "approximate_inverse_dynamics", "pid_inverse_dynamics", "task_pd_gravity",
                   "task_inverse_dynamics", "se3_inverse_dynamics")),
    Param("kp", "doubles", 0.0, f"K_p: {_GAIN}", "N·m/rad or 1/s²", low=0.0),
    Param("kv", "doubles", 0.0, f"K_v: {_GAIN}", "N·m·s/rad or 1/s", low=0.0),
    Param("ki", "doubles", 0.0, f"K_i (pid, pid_inverse_dynamics): {_GAIN}",
          "N·m/(rad·s) or 1/s³", low=0.0),
    Param("natural_frequency", "doubles", 20.0,
          "ω, the bandwidth derived gains come from; the inverse-dynamics family takes "
          "K_p = ω², K_v = 2ζω from it (0 on every joint: use kp, kv)", "rad/s", low=0.0),
    Param("damping_ratio", "doubles", 1.0, "ζ of the derived gains", low=0.0, low_open=True),
    Param("integral_limit", "doubles", 1.0, "bound on |∫e| per joint (anti-windup)", "rad·s",
          low=0.0, low_open=True, allow_inf=True),
    Param("effort_limit", "doubles", 0.0,
          "the torque clamp, one value or one per joint; 0 alone: the URDF limits", "N·m",
          low=0.0, constraint="0 alone, or every entry > 0"),
    Param("approximate.mass_scale", "double", 1.0,
          "approximate_inverse_dynamics: every link mass and inertia of its model × this",
          low=0.0, low_open=True),
    Param("approximate.payload_mass", "double", 0.0,
          "approximate_inverse_dynamics: a mass its model adds at approximate.payload_link",
          "kg", low=0.0),
    Param("approximate.payload_link", "string", "",
          "the link of approximate.payload_mass; empty: the last link"),
    Param("approximate.drop_coriolis", "bool", False,
          "approximate_inverse_dynamics: its model leaves out C(q, q̇) q̇"),
    Param("stale_command", "string", "zero",
          "the command when /joint_states is stale: zero torque or gravity g(q_last)",
          choices=("zero", "gravity")),
    Param("task_frame", "string", "",
          "the controlled frame; empty: the built-in robot's end effector, else the model's "
          "last body"),
    Param("orientation_error", "string", "axis_angle",
          "orientation error of the analytic task laws",
          choices=("axis_angle", "euler_zyx", "quaternion")),
    Param("task.euler_method", "int", 1, "euler_zyx: 1 is φ_d − φ, 2 is φ(Rᵀ R_d)",
          low=1, high=2),
    Param("task.error_frame", "string", "base",
          "the frame of the axis_angle and quaternion errors", choices=("base", "ee")),
    Param("task.kp", "doubles", 0.0, f"task K_p: {_TASK_GAIN}", "N/m or 1/s²", low=0.0),
    Param("task.kv", "doubles", 0.0, f"task K_v: {_TASK_GAIN}", "N·s/m or 1/s", low=0.0),
    Param("task.ki", "doubles", 0.0,
          "task K_i of se3_inverse_dynamics, one value or six; 0: no integral", "1/s³",
          low=0.0),
    Param("task.natural_frequency", "doubles", 10.0,
          "ω_t: task inverse-dynamics laws K_p = ω², K_v = 2ζω; task_pd_gravity ω² Λ̄, 2ζω Λ̄ "
          "(0: use task.kp, task.kv)", "rad/s", low=0.0),
    Param("task.damping_ratio", "doubles", 1.0, "ζ of the derived task gains", low=0.0,
          low_open=True),
    Param("task.integral_limit", "doubles", 1.0, "bound on |∫X_e| per axis", "m·s or rad·s",
          low=0.0, low_open=True, allow_inf=True),
    Param("task.nullspace_kp", "doubles", 25.0,
          "redundant arms: K_p,n of the posture q̈₀ = K_p,n (q₀ − q) − K_v,n q̇ in the null "
          "space", "1/s²", low=0.0),
    Param("task.nullspace_kv", "doubles", 10.0, "redundant arms: K_v,n of the posture", "1/s",
          low=0.0),
    Param("task.posture", "doubles", [],
          "q₀ (one per joint); empty: the configuration the task law starts from", "rad"),
    Param("task.damping", "double", 0.05,
          "λ_max of the damped inverse below task.manipulability_threshold", low=0.0),
    Param("task.manipulability_threshold", "double", 0.01,
          "w₀: below w = √det(J Jᵀ) < w₀ the inverse is damped, λ² = λ_max² (1 − w/w₀)²",
          low=0.0),
    Param("task.method1_rates", "string", "analytic",
          "Method 1 (a task input under a joint law): q̇_d, q̈_d from J⁺ or by differences of "
          "the q_d samples", choices=("analytic", "numerical")),
    Param("stability_margin", "double", 2.0,
          "the sampled-loop check: the gains times this must still be stable; 0: no check",
          low=0.0, constraint="0 (no check) or ≥ 1"),
    Param("loop_period", "double", 0.001,
          "the period the check assumes until states flow; then the measured one if larger",
          "s", low=0.0, low_open=True),
)

#: the process's scheduling, opt-in (ros2_control_node's thread_priority and cpu_affinity; the
#: defaults leave the scheduler alone, and every figure in the README holds without them)
SCHEDULING: tuple[Param, ...] = (
    Param("realtime_priority", "int", 0,
          "SCHED_FIFO priority for every thread of the process (0: the normal scheduler); "
          "refused by the system (no CAP_SYS_NICE or rtprio limit): a warning, and the node "
          "runs on", low=0, high=99, read_only=True),
    Param("cpu_affinity", "int", -1,
          "pin every thread of the process to this CPU (-1: any CPU); an index the machine "
          "lacks: a warning, and the node runs on", low=-1, read_only=True),
)

#: the node's own settings, outside the law
NODE: tuple[Param, ...] = (
    Param("state_timeout", "double", 0.1,
          "watchdog: no valid state for this long (wall clock) → the safe command", "s",
          low=0.0, low_open=True),
    Param("monitor_every", "int", 10,
          "publish ~/reference and ~/error (task laws: ~/task_reference, ~/task_error) on "
          "every N-th command (10: 100 Hz at 1 kHz; 1 publishes every command and costs "
          "each of the two topics' readers one DDS write per step). Published in the "
          "period's slack after the command, each sample the data of the state it answers; "
          "a sample the loop had no slack for before the next one was due is dropped, never "
          "queued", low=1),
    Param("executor", "string", "events",
          "the rclpy executor, read from the command line before the node exists",
          choices=("events", "single"), read_only=True),
    Param("record_bag", "string", "",
          "record the package's default topics (those of `record`) into this new folder, a "
          "bag in rosbag2's MCAP layout, from inside this process: the states taken and the "
          "commands and monitor samples published go in as the step path holds them, so no "
          "middleware reader is added to the 1 kHz topics; '' records nothing. Live: a new "
          "folder starts a new bag (the one before is finished), '' finishes it; a folder "
          "that exists or cannot be made is refused"),
    *SCHEDULING,
)

#: FollowJointTrajectory's defaults, named and read as joint_trajectory_controller's (with the
#: per-joint ``constraints.<joint>.trajectory`` and ``.goal`` of ``joint_constraints``)
FOLLOW: tuple[Param, ...] = (
    Param("constraints.stopped_velocity_tolerance", "double", 0.01,
          "FollowJointTrajectory: at the trajectory's end, every joint's velocity error must "
          "be below this for the goal to succeed (0: not checked)", "rad/s", low=0.0),
    Param("constraints.goal_time", "double", 0.0,
          "FollowJointTrajectory: how long after the trajectory's end the goal tolerances may "
          "take before the goal aborts (GOAL_TOLERANCE_VIOLATED); 0: no limit, as JTC's",
          "s", low=0.0),
    Param("action_monitor_rate", "double", 20.0,
          "FollowJointTrajectory: feedback messages per second of an active goal (JTC's "
          "action_monitor_rate)", "Hz", low=0.0, low_open=True, read_only=True),
)


def joint_constraints(joint_names: Iterable[str]) -> tuple[Param, ...]:
    """``constraints.<joint>.trajectory`` and ``constraints.<joint>.goal`` for each joint, as
    joint_trajectory_controller declares them: position tolerances of a FollowJointTrajectory
    goal while it runs and at its end (0: not checked)."""
    out: list[Param] = []
    for j in joint_names:
        out.append(Param(f"constraints.{j}.trajectory", "double", 0.0,
                         f"FollowJointTrajectory: |position error| of {j} allowed while the "
                         f"trajectory runs (beyond: PATH_TOLERANCE_VIOLATED, the arm holds); "
                         f"0: not checked", "rad", low=0.0))
        out.append(Param(f"constraints.{j}.goal", "double", 0.0,
                         f"FollowJointTrajectory: |position error| of {j} allowed at the "
                         f"trajectory's end for the goal to succeed; 0: not checked", "rad",
                         low=0.0))
    return tuple(out)


CONTROLLER: tuple[Param, ...] = MODEL + LAW + NODE + FOLLOW
BY_NAME: dict[str, Param] = {p.name: p for p in CONTROLLER}


def defaults(params: Iterable[Param]) -> dict[str, Any]:
    """name → default of ``params``."""
    return {p.name: p.default for p in params}


def check_all(params: Iterable[Param], values: Mapping[str, Any]) -> None:
    """Param.check of every parameter of ``params`` that ``values`` holds."""
    for p in params:
        if p.name in values:
            p.check(values[p.name])


def markdown(params: Iterable[Param]) -> str:
    """The README's table of ``params``: parameter, type, default, unit, range, live, meaning."""
    rows = ["| parameter | type | default | unit | range | live | meaning |",
            "|---|---|---|---|---|---|---|"]
    for p in params:
        default = f"`{p.default!r}`" if not isinstance(p.default, bool) else \
            f"`{str(p.default).lower()}`"
        rng = p.range_text() + (f"; {p.constraint}" if p.constraint else "")
        text = p.description.replace("|", "\\|")  # a table cell: |∫e| must not split it
        rows.append(f"| `{p.name}` | {p.kind} | {default} | {p.unit} | {rng} | "
                    f"{'yes' if p.live else 'read-only'} | {text} |")
    return "\n".join(rows)


if __name__ == "__main__":  # python -m motion_control.core.parameters [sim]
    import sys

    if sys.argv[1:] == ["sim"]:
        from sim_bridge.parameters import SIM

        print(markdown(SIM))
    else:
        print(markdown(CONTROLLER))
