"""A closed loop without ROS: a ControlLoop commanding a World step by step, recorded."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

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


def simulate(model, name: str, reference: RefFn, duration: float, q, v=None,
             dt: float = 0.001, gains=None, mismatch=None, robot: str = "iiwa",
             **inject) -> Run:
    """Law ``name`` of ``model`` (a RobotModel) in closed loop with the pybullet ``robot``
    started at (q, v), for ``duration`` s at ``dt``; ``inject``: WorldConfig faults."""
    from motion_control.core.laws import make_law
    from motion_control.core.loop import ControlLoop
    from motion_control.core.robots import builtin_urdf_path
    from sim_bridge.world import WorldConfig

    law = make_law(name, model, gains, mismatch=mismatch)
    with World(WorldConfig(str(builtin_urdf_path(robot)), initial_positions=list(q),
                           time_step=dt, **inject)) as w:
        if v is not None:
            w.reset(q, v)
        return run(w, ControlLoop(law), reference, duration)


def inertia_scaled_gains(model, q, omega: float, **kw):
    """Model-free gains scaled by the diagonal inertia at q: K_p = ω² M_ii, K_v = 2ω M_ii.

    The iiwa wrist's inertia is ~1e-3 kg m², so one K_v for all joints would be either useless
    at the base or unstable at 1 kHz at the wrist (dt K_v / M_ii must stay well below 2).
    """
    from motion_control.core.gains import make_gains

    m = np.diag(model.mass_matrix(q))
    return make_gains(model.n, kp=omega**2 * m, kv=2 * omega * m, **kw)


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


TaskRefFn = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def task_circle(T0: pin.SE3, radius: float = 0.05, duration: float = 2.0,
                tilt: float = 0.0) -> TaskRefFn:
    """One lap of a circle in the base x-y plane from T0, at rest at both ends (quintic time
    scaling s(t) from 0 to 2π), the orientation rocking ±tilt about the frame's own z axis:
    p = p₀ + r (cos s − 1, sin s, 0), R = R₀ Exp(tilt sin s e_z); (T_d, 𝒱_d, 𝒱̇_d) exact by
    the chain rule (base frame, [linear; angular])."""
    R0, p0 = T0.rotation, T0.translation
    ez = R0[:, 2]

    def sample(t: float):
        x = min(max(t / duration, 0.0), 1.0)
        s = 2 * np.pi * (10 * x**3 - 15 * x**4 + 6 * x**5)
        sd = 2 * np.pi * (30 * x**2 - 60 * x**3 + 30 * x**4) / duration
        sdd = 2 * np.pi * (60 * x - 180 * x**2 + 120 * x**3) / duration**2
        p = p0 + radius * np.array([np.cos(s) - 1, np.sin(s), 0.0])
        v = radius * np.array([-np.sin(s), np.cos(s), 0.0]) * sd
        a = radius * np.array([-np.cos(s) * sd**2 - np.sin(s) * sdd,
                               -np.sin(s) * sd**2 + np.cos(s) * sdd, 0.0])
        phi, phid = tilt * np.sin(s), tilt * np.cos(s) * sd
        phidd = tilt * (-np.sin(s) * sd**2 + np.cos(s) * sdd)
        T = pin.SE3(R0 @ pin.exp3(np.array([0.0, 0.0, phi])), p)
        return T, np.concatenate((v, ez * phid)), np.concatenate((a, ez * phidd))

    return sample


@dataclass
class TaskRun:
    """A recorded task-space run: t (K,); q, v, tau (K, n); T_d, T (K, 4, 4) desired and
    measured poses; V_d (K, 6); error, error_rate (K, 6) as the law computed them;
    manipulability (K,)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    T_d: np.ndarray
    T: np.ndarray
    V_d: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    manipulability: np.ndarray

    @property
    def position_error(self) -> np.ndarray:
        """|p_d − p| (K,), metres."""
        return np.linalg.norm(self.T_d[:, :3, 3] - self.T[:, :3, 3], axis=1)

    @property
    def rotation_error(self) -> np.ndarray:
        """Angle of Rᵀ R_d (K,), radians."""
        Re = np.einsum("kji,kjl->kil", self.T[:, :3, :3], self.T_d[:, :3, :3])
        return np.array([np.linalg.norm(pin.log3(r)) for r in Re])


def run_task(world: World, loop, reference: TaskRefFn, duration: float) -> TaskRun:
    """Step a task-law ``loop`` against ``world`` for ``duration`` s; reference(t) gives
    (T_d (pin.SE3), V_d (6,), A_d (6,)) in the base frame."""
    dt = world.config.time_step
    steps = int(round(duration / dt))
    n = world.n
    law = loop.law
    rec = {"q": np.empty((steps, n)), "v": np.empty((steps, n)), "tau": np.empty((steps, n)),
           "T_d": np.empty((steps, 4, 4)), "T": np.empty((steps, 4, 4)),
           "V_d": np.empty((steps, 6)), "error": np.empty((steps, 6)),
           "error_rate": np.empty((steps, 6)), "manipulability": np.empty(steps)}
    t = np.empty(steps)
    for k in range(steps):
        tk = world.time
        q, v, _ = world.state()
        T_d, V_d, A_d = reference(tk)
        tau = loop.step(q, v, T_d, V_d, A_d, dt)
        rec["T"][k] = law.pose(q).homogeneous
        world.step(tau)
        t[k] = tk
        rec["q"][k], rec["v"][k], rec["tau"][k] = q, v, tau
        rec["T_d"][k], rec["V_d"][k] = T_d.homogeneous, V_d
        rec["error"][k], rec["error_rate"][k] = law.error, law.error_rate
        rec["manipulability"][k] = law.manipulability
    return TaskRun(t=t, **rec)
