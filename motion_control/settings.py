"""Controller settings (the ROS parameters of motion_controller) → a validated law. No rclpy.

``build`` takes the whole set of values, so a parameter change is checked as the complete
configuration it would produce: either every value is applied or none is.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from motion_control.errors import MotionControlError
from motion_control.gains import make_gains, per_joint
from motion_control.laws import ControlLaw, law_class, make_law
from motion_control.laws.task import TaskConfig, make_nullspace_gains, make_task_gains
from motion_control.model import Mismatch, RobotModel
from motion_control.orientation import make_orientation_error

#: Defaults of the law parameters. Acceleration-level gains (ω = 10 rad/s, critically damped)
#: are safe on any arm; model-free laws need per-robot kp/kv (config/<robot>.yaml gives them).
DEFAULTS: dict[str, Any] = {
    "controller": "inverse_dynamics",
    "kp": 100.0,
    "kv": 20.0,
    "ki": 0.0,
    "natural_frequency": 10.0,
    "damping_ratio": 1.0,
    "integral_limit": 1.0,
    "effort_limit": 0.0,  # 0: the URDF limits
    "approximate.mass_scale": 1.0,
    "approximate.payload_mass": 0.0,
    "approximate.payload_link": "",
    "approximate.drop_coriolis": False,
    "stale_command": "zero",
    # task-space laws
    "task_frame": "",  # "": the built-in robot's end effector, else the model's last frame
    "orientation_error": "axis_angle",
    "task.euler_method": 1,
    "task.error_frame": "base",
    "task.kp": 100.0,
    "task.kv": 20.0,
    "task.ki": 0.0,
    "task.natural_frequency": 10.0,
    "task.damping_ratio": 1.0,
    "task.integral_limit": 1.0,
    "task.nullspace_kp": 25.0,
    "task.nullspace_kv": 10.0,
    "task.posture": [],  # []: the configuration the task law starts from
    "task.damping": 0.05,
    "task.manipulability_threshold": 0.01,
}

#: The inverse-dynamics family takes ω, ζ when natural_frequency > 0; the others use kp, kv.
USES_NATURAL_FREQUENCY = {"inverse_dynamics", "approximate_inverse_dynamics",
                          "pid_inverse_dynamics", "task_inverse_dynamics",
                          "se3_inverse_dynamics"}


class SettingsError(MotionControlError):
    """A parameter value of the wrong type or meaning."""


@dataclass
class Built:
    """What a validated configuration yields: the law and the effort limit vector."""

    law: ControlLaw
    effort_limit: np.ndarray
    stale_command: str


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SettingsError(f"{name} must be a number, got {value!r}")
    if not np.isfinite(value):
        raise SettingsError(f"{name} must be finite, got {value!r}")
    return float(value)


def _numbers(name: str, value: Any) -> Any:
    """A number or a list of numbers (ints accepted: ``-p kp:=100`` is an integer)."""
    if isinstance(value, bool | str) or (
            isinstance(value, list | tuple) and any(isinstance(v, bool | str) for v in value)):
        raise SettingsError(f"{name} must be a number or a list of numbers, got {value!r}")
    return value


def build(model: RobotModel, values: Mapping[str, Any]) -> Built:
    """Validate ``values`` (DEFAULTS overridden) as a whole and build the law they describe."""
    v = {**DEFAULTS, **values}
    name = v["controller"]
    if not isinstance(name, str):
        raise SettingsError(f"controller must be a string, got {name!r}")
    law_class(name)  # UnknownLawError with the list of names
    n = model.n
    omega = _numbers("natural_frequency", v["natural_frequency"])
    # checked whatever the law, so a later switch to the inverse-dynamics family cannot fail
    make_gains(n, natural_frequency=omega, damping_ratio=_numbers("damping_ratio",
                                                                  v["damping_ratio"]))
    use_omega = name in USES_NATURAL_FREQUENCY and np.any(np.asarray(omega, dtype=float) != 0)
    gains = make_gains(
        n,
        kp=_numbers("kp", v["kp"]),
        kv=_numbers("kv", v["kv"]),
        ki=_numbers("ki", v["ki"]),
        natural_frequency=omega if use_omega else None,
        damping_ratio=_numbers("damping_ratio", v["damping_ratio"]),
        integral_limit=_numbers("integral_limit", v["integral_limit"]),
    )
    limit_value = _numbers("effort_limit", v["effort_limit"])
    if np.size(limit_value) == 1 and float(np.ravel(limit_value)[0]) == 0:
        limit = model.effort_limit.copy()
    else:
        limit = per_joint("effort_limit", limit_value, n)
        if (limit <= 0).any():
            raise SettingsError(f"effort_limit must be positive (0 alone: the URDF's), got "
                                f"{limit.tolist()}")
    if not isinstance(v["approximate.payload_link"], str):
        raise SettingsError("approximate.payload_link must be a string")
    if not isinstance(v["approximate.drop_coriolis"], bool):
        raise SettingsError("approximate.drop_coriolis must be true or false")
    mismatch = Mismatch(
        mass_scale=_number("approximate.mass_scale", v["approximate.mass_scale"]),
        payload_mass=_number("approximate.payload_mass", v["approximate.payload_mass"]),
        payload_link=v["approximate.payload_link"],
        drop_coriolis=v["approximate.drop_coriolis"],
    )
    if v["stale_command"] not in ("zero", "gravity"):
        raise SettingsError(f"stale_command must be 'zero' or 'gravity', got "
                            f"{v['stale_command']!r}")
    task = task_config(model, v, name)
    law = make_law(name, model, gains, mismatch=mismatch, task=task)
    return Built(law, limit, v["stale_command"])


def task_config(model: RobotModel, v: Mapping[str, Any], name: str) -> TaskConfig:
    """The task-space settings, validated whatever the law (a later switch cannot fail)."""
    frame = v["task_frame"]
    if not isinstance(frame, str):
        raise SettingsError(f"task_frame must be a string, got {frame!r}")
    frame = frame or model.default_task_frame
    model.frame_id(frame)  # ModelError naming the frames
    for key in ("orientation_error", "task.error_frame"):
        if not isinstance(v[key], str):
            raise SettingsError(f"{key} must be a string, got {v[key]!r}")
    method = v["task.euler_method"]
    if isinstance(method, bool) or not isinstance(method, int):
        raise SettingsError(f"task.euler_method must be 1 or 2, got {method!r}")
    orientation = make_orientation_error(v["orientation_error"], method, v["task.error_frame"])
    omega = _numbers("task.natural_frequency", v["task.natural_frequency"])
    zeta = _numbers("task.damping_ratio", v["task.damping_ratio"])
    make_task_gains(natural_frequency=omega, damping_ratio=zeta)
    use_omega = name in USES_NATURAL_FREQUENCY and np.any(np.asarray(omega, dtype=float) != 0)
    gains = make_task_gains(
        kp=_numbers("task.kp", v["task.kp"]), kv=_numbers("task.kv", v["task.kv"]),
        ki=_numbers("task.ki", v["task.ki"]),
        natural_frequency=omega if use_omega else None, damping_ratio=zeta,
        integral_limit=_numbers("task.integral_limit", v["task.integral_limit"]))
    n = model.n
    nkp, nkv = make_nullspace_gains(_numbers("task.nullspace_kp", v["task.nullspace_kp"]),
                                    _numbers("task.nullspace_kv", v["task.nullspace_kv"]), n)
    posture_value = _numbers("task.posture", v["task.posture"])
    posture = None
    if np.size(posture_value):
        posture = per_joint("task.posture", posture_value, n)
        if np.size(posture_value) != n:
            raise SettingsError(f"task.posture needs {n} joint positions, got {posture_value!r}")
    damping = _number("task.damping", v["task.damping"])
    threshold = _number("task.manipulability_threshold", v["task.manipulability_threshold"])
    if damping < 0 or threshold < 0:
        raise SettingsError(f"task.damping and task.manipulability_threshold must be >= 0, got "
                            f"{damping} and {threshold}")
    return TaskConfig(frame, gains, orientation, nkp, nkv, posture, damping, threshold)
