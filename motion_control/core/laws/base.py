"""The control-law interface and the registry that maps parameter names to law classes."""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from motion_control.core.gains import Gains, require_integral
from motion_control.core.model import RobotModel

REGISTRY: dict[str, type[ControlLaw]] = {}


def register(cls: type[ControlLaw]) -> type[ControlLaw]:
    """Class decorator: make ``cls`` selectable by its ``name``."""
    REGISTRY[cls.name] = cls
    return cls


class ControlLaw:
    """τ = law(q, q̇, q_d, q̇_d, q̈_d); all vectors (n,) in model joint order.

    ``torque`` may return a buffer owned by Pinocchio's data: callers copy it (ControlLoop
    does). Laws never validate or clamp: ControlLoop does that once for all of them.
    ``robot`` is the RobotModel; ``model, data`` are its Pinocchio model and data.
    """

    name: ClassVar[str] = ""
    integrates: ClassVar[bool] = False  # keeps ∫e: reset() restarts it
    space: ClassVar[str] = "joint"  # "task": the reference is a pose (T_d, V_d, A_d)

    def __init__(self, robot: RobotModel, gains: Gains) -> None:
        self.check(gains)
        self.robot = robot
        self.model, self.data = robot.model, robot.data  # Pinocchio's, as in its examples
        self.kp, self.kv, self.ki = gains.kp, gains.kv, gains.ki
        self.gains = gains

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.robot.name}, {self.gains!r})"

    @classmethod
    def check(cls, gains: Gains) -> None:
        """Refuse gains this law cannot run with (GainError). make_gains checked the rest."""

    def reset(self) -> None:
        """Forget internal state (integrators)."""

    def hold_posture(self, q: np.ndarray) -> None:
        """Task laws: make q the null-space posture (joint laws ignore it)."""

    def torque(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray,
               a_d: np.ndarray, dt: float) -> np.ndarray:
        raise NotImplementedError

    def distance(self, q: np.ndarray, q_d: np.ndarray) -> float:
        """‖q_d − q‖: how far the configuration q is from the reference (the guard's
        measure of progress)."""
        return float(np.linalg.norm(q_d - q))

    @staticmethod
    def non_finite_reference(q_d: np.ndarray, v_d: np.ndarray, a_d: np.ndarray) -> str:
        """The name of the first non-finite part of the reference, or ""."""
        for name, x in (("position", q_d), ("velocity", v_d), ("acceleration", a_d)):
            if not np.isfinite(x).all():
                return name
        return ""


class Integrator:
    """∫e dt by forward Euler, each entry clamped to ±limit (anti-windup)."""

    def __repr__(self) -> str:
        return f"Integrator(value={self.value.tolist()}, limit={self.limit.tolist()})"

    def __init__(self, limit: np.ndarray) -> None:
        self.limit = limit
        self._lower = -limit
        self.value = np.zeros_like(limit)

    def reset(self) -> None:
        self.value = np.zeros_like(self.limit)

    def add(self, e: np.ndarray, dt: float) -> np.ndarray:
        """∫e ← clamp(∫e + e dt, −limit, limit); returns ∫e (n,).

        A non-finite e or dt is returned into the torque (so the step is refused) but never
        stored: one bad state cannot poison the integrator.
        """
        v = e * dt
        v += self.value
        if not math.isfinite(sum(v.tolist())):
            return v
        np.minimum(v, self.limit, out=v)
        np.maximum(v, self._lower, out=v)
        self.value = v
        return v


class IntegratingLaw(ControlLaw):
    """A law that keeps ∫e (clamped): K_i must be positive definite; reset() zeroes ∫e."""

    integrates = True

    def __init__(self, robot: RobotModel, gains: Gains) -> None:
        super().__init__(robot, gains)
        self.integral = Integrator(gains.integral_limit)

    @classmethod
    def check(cls, gains: Gains) -> None:
        require_integral(gains, cls.name)

    def reset(self) -> None:
        self.integral.reset()
