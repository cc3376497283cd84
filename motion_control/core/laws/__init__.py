"""Control laws, selectable by name (the ``controller`` parameter)."""

from __future__ import annotations

from motion_control.core.errors import UnknownLawError
from motion_control.core.gains import Gains

# one module per law, named as the lecture names it; importing registers it
from motion_control.core.laws import (  # noqa: F401
    approximate_inverse_dynamics,
    inverse_dynamics,
    pd,
    pd_feedforward,
    pd_gravity,
    pd_plus,
    pid,
    pid_inverse_dynamics,
    se3_inverse_dynamics,
    task_inverse_dynamics,
    task_pd_gravity,
)
from motion_control.core.laws.base import REGISTRY, ControlLaw
from motion_control.core.laws.task_base import TaskConfig
from motion_control.core.model import Mismatch, RobotModel

JOINT_LAWS = (
    "pd", "pid", "pd_feedforward", "pd_gravity", "pd_plus",
    "inverse_dynamics", "approximate_inverse_dynamics", "pid_inverse_dynamics",
)
TASK_LAWS = ("task_pd_gravity", "task_inverse_dynamics", "se3_inverse_dynamics")


def law_class(name: str) -> type[ControlLaw]:
    """The class registered as ``name``; UnknownLawError lists the valid names."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise UnknownLawError(
            f"unknown controller {name!r}; choose one of {', '.join(sorted(REGISTRY))}") from None


def make_law(name: str, model: RobotModel, gains: Gains, mismatch: Mismatch | None = None,
             task: TaskConfig | None = None) -> ControlLaw:
    """Build the law ``name`` (validating gains for it); nothing is kept on error. Task laws
    need ``task`` (frame, 6-D gains, orientation error, redundancy settings)."""
    cls = law_class(name)
    if name == "approximate_inverse_dynamics":
        return cls(model, gains, mismatch=mismatch)
    if getattr(cls, "space", "joint") == "task":
        if task is None:
            raise ValueError(f"{name} needs a TaskConfig")
        return cls(model, gains, task)
    return cls(model, gains)


__all__ = ["JOINT_LAWS", "TASK_LAWS", "REGISTRY", "ControlLaw", "law_class", "make_law"]
