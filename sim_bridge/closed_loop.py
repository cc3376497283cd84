"""A closed loop without ROS: a ControlLoop commanding a World step by step, recorded."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim_bridge.world import World

RefFn = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class Run:
    """A recorded run: t (K,), and (K, n) arrays of state, reference and torque."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    tau: np.ndarray

    @property
    def e(self) -> np.ndarray:
        """Position error e = q_d − q (K, n)."""
        return self.q_d - self.q

    @property
    def e_dot(self) -> np.ndarray:
        """Velocity error ė = q̇_d − q̇ (K, n)."""
        return self.v_d - self.v


def run(world: World, loop, reference: RefFn, duration: float) -> Run:
    """Step ``loop`` against ``world`` for ``duration`` seconds of sim time (1 command/step)."""
    dt = world.config.time_step
    steps = int(round(duration / dt))
    n = world.n
    rec = {k: np.empty((steps, n)) for k in ("q", "v", "q_d", "v_d", "a_d", "tau")}
    t = np.empty(steps)
    for k in range(steps):
        tk = world.time
        q, v, _ = world.state()
        q_d, v_d, a_d = reference(tk)
        tau = loop.step(q, v, q_d, v_d, a_d, dt)
        world.step(tau)
        t[k] = tk
        for name, val in (("q", q), ("v", v), ("q_d", q_d), ("v_d", v_d), ("a_d", a_d),
                          ("tau", tau)):
            rec[name][k] = val
    return Run(t=t, **rec)


def constant(q_d: np.ndarray) -> RefFn:
    """A constant reference q_d (regulation)."""
    z = np.zeros_like(q_d)
    return lambda t: (q_d, z, z)


def sinusoid(center: np.ndarray, amplitude: np.ndarray, frequency: float) -> RefFn:
    """q_d = c + A sin(2π f t), with its exact derivatives."""
    w = 2 * np.pi * frequency

    def ref(t: float):
        s, c = np.sin(w * t), np.cos(w * t)
        return center + amplitude * s, amplitude * w * c, -amplitude * w**2 * s

    return ref
