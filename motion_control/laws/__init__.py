"""Control laws, selectable by name (the ``controller`` parameter)."""

from __future__ import annotations

from motion_control.errors import UnknownLawError
from motion_control.gains import Gains
from motion_control.laws import compensated, inverse_dynamics, pd  # noqa: F401 (registers)
from motion_control.laws.base import REGISTRY, ControlLaw
from motion_control.laws.task import TaskConfig  # also registers the task laws
from motion_control.model import Mismatch, RobotModel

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
