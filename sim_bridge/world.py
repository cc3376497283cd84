"""The pybullet world that stands in for the hardware (no rclpy).

Configured so that the plant equals the Pinocchio model (each setting measured to matter):
gravity set (pybullet's default is 0), inertia from the URDF, the default velocity motors off,
and joint and link damping zeroed. Friction, disturbances, payloads, effort limits and sensor
noise are then added explicitly, only when asked for, and are known.
"""

from __future__ import annotations

import array
import contextlib
import math
import os
import re
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np


@contextlib.contextmanager
def native_output(lines: list[str]) -> Iterator[None]:
    """Capture what C code prints on file descriptors 1 and 2 (pybullet's b3Warning and
    build-time lines, which bypass Python) into ``lines``, instead of the terminal."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            lines += [x for x in tmp.read().decode(errors="replace").splitlines() if x.strip()]


_IMPORT_OUTPUT: list[str] = []
with native_output(_IMPORT_OUTPUT):  # "pybullet build time: ...": not the user's concern
    import pybullet as p

BAD_INERTIA = re.compile(r"Bad inertia tensor properties, setting inertia to zero for link: "
                         r"(\S+)")


def native_warnings(lines: Sequence[str]) -> list[str]:
    """pybullet's native messages in words, each once: the links whose URDF inertia it
    zeroed (one sentence for all of them), and any other line as it is (b3Warning location
    lines dropped)."""
    bad = list(dict.fromkeys(m.group(1) for x in lines if (m := BAD_INERTIA.search(x))))
    other = list(dict.fromkeys(x.strip() for x in lines if not BAD_INERTIA.search(x)
                               and not x.startswith(("b3Warning[", "b3Printf"))
                               and "pybullet build time" not in x))
    out = []
    if bad:
        out.append(f"the URDF gives link(s) {', '.join(bad)} an inertia tensor no rigid body "
                   f"can have (principal moments break the triangle inequality): pybullet "
                   f"simulates them with zero rotational inertia (mass and centre of mass "
                   f"kept), and the controller's model does the same to match")
    return out + [f"pybullet: {x}" for x in other]

GRAVITY = 9.81


class CommandError(ValueError):
    """A torque command of the wrong length or with a non-finite value; never applied."""


@dataclass
class WorldConfig:
    """What the world loads and what it injects. Per-joint values accept one number or n."""

    urdf_path: str
    joints: Sequence[str] = ()  # torque-controlled joints, in command order; () = all movable
    time_step: float = 0.001
    initial_positions: Sequence[float] = ()  # of ``joints``; () = zeros
    held_positions: Mapping[str, float] = field(default_factory=dict)  # other joints' targets
    viscous_friction: float | Sequence[float] = 0.0  # τ_f = −b q̇  (N·m·s/rad)
    coulomb_friction: float | Sequence[float] = 0.0  # τ_f = −f_c sign(q̇)  (N·m)
    disturbance: float | Sequence[float] = 0.0  # constant τ_dist added to every command
    payload_mass: float = 0.0  # kg added at the centre of mass of payload_link
    payload_link: str = ""
    # actuator limit; None = no limit, "urdf" = each joint's URDF effort (0 there: none)
    effort_limit: float | Sequence[float] | str | None = None
    position_noise: float = 0.0  # std of Gaussian noise on measured q (rad)
    velocity_noise: float = 0.0  # std of Gaussian noise on measured q̇ (rad/s)
    seed: int = 0


def _per_joint(name: str, value, n: int) -> np.ndarray:
    arr = np.array(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, arr[0])
    if arr.size != n or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be 1 or {n} finite values, got {arr.tolist()}")
    return arr


class World:
    """A fixed-base arm in a pybullet DIRECT client, torque-controlled at ``time_step``."""

    def __init__(self, config: WorldConfig) -> None:
        self.config = config
        self.native: list[str] = []  # what pybullet printed natively while loading
        try:
            with native_output(self.native):
                self.client = p.connect(p.DIRECT)
                try:
                    self._build(config)
                except Exception:
                    p.disconnect(self.client)
                    raise
        except p.error as exc:  # what pybullet printed says why (e.g. the URDF's parse error)
            said = [x.strip() for x in self.native if "pybullet build time" not in x]
            raise p.error(f"{exc}; pybullet printed: {' / '.join(said[-5:])}" if said
                          else str(exc)) from None

    def warnings(self) -> list[str]:
        """pybullet's native warnings from loading this world, in words, each once."""
        return native_warnings(self.native)

    def _build(self, cfg: WorldConfig) -> None:
        c = self.client
        p.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        p.setTimeStep(cfg.time_step, physicsClientId=c)
        self.body = p.loadURDF(cfg.urdf_path, useFixedBase=True,
                               flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        index, movable = {}, []
        for j in range(p.getNumJoints(self.body, physicsClientId=c)):
            info = p.getJointInfo(self.body, j, physicsClientId=c)
            name = info[1].decode()
            index[name] = j
            index[info[12].decode()] = j  # link name -> the joint that moves it
            if info[2] in (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC):
                movable.append(name)
        self.link_index = index
        if not movable:
            raise ValueError(f"{cfg.urdf_path} has no movable (revolute or prismatic) joint")
        self.joint_names = list(cfg.joints) or movable
        unknown = [j for j in self.joint_names if j not in movable]
        if unknown:
            raise ValueError(f"joint(s) {unknown} not movable in {cfg.urdf_path}; "
                             f"movable joints are {movable}")
        self.n = n = len(self.joint_names)
        self.indices = [index[j] for j in self.joint_names]
        self.held = {j: float(cfg.held_positions.get(j, 0.0)) for j in movable
                     if j not in self.joint_names}
        for link in range(-1, p.getNumJoints(self.body, physicsClientId=c)):
            p.changeDynamics(self.body, link, linearDamping=0.0, angularDamping=0.0,
                             jointDamping=0.0, physicsClientId=c)
        for j in self.indices:  # the default velocity motors act as strong brakes: off
            p.setJointMotorControl2(self.body, j, p.VELOCITY_CONTROL, force=0.0,
                                    physicsClientId=c)
        for name, target in self.held.items():
            p.resetJointState(self.body, index[name], target, 0.0, physicsClientId=c)
            p.setJointMotorControl2(self.body, index[name], p.POSITION_CONTROL,
                                    targetPosition=target, force=500.0, physicsClientId=c)
        if cfg.payload_mass:
            if cfg.payload_link not in index:
                raise ValueError(f"payload_link {cfg.payload_link!r} is not a link of the robot")
            li = index[cfg.payload_link]
            info = p.getDynamicsInfo(self.body, li, physicsClientId=c)
            # A point mass at the link's centre of mass: the rotational inertia about the CoM is
            # unchanged (pybullet would otherwise recompute it from the collision shape).
            p.changeDynamics(self.body, li, mass=info[0] + cfg.payload_mass,
                             localInertiaDiagonal=info[2], physicsClientId=c)
        self.viscous = _per_joint("viscous_friction", cfg.viscous_friction, n)
        self.coulomb = _per_joint("coulomb_friction", cfg.coulomb_friction, n)
        self.disturbance = _per_joint("disturbance", cfg.disturbance, n)
        if cfg.effort_limit is None:
            self.effort_limit = np.full(n, np.inf)
        elif isinstance(cfg.effort_limit, str):
            if cfg.effort_limit != "urdf":
                raise ValueError(f"effort_limit must be numbers, None or 'urdf', got "
                                 f"{cfg.effort_limit!r}")
            urdf = [p.getJointInfo(self.body, j, physicsClientId=c)[10] for j in self.indices]
            self.effort_limit = np.array([f if f > 0 else np.inf for f in urdf])
        else:
            self.effort_limit = _per_joint("effort_limit", cfg.effort_limit, n)
        self._limited = bool(np.isfinite(self.effort_limit).any())
        self._limit = self.effort_limit.tolist()  # step_checked's clamp, on plain floats
        self._friction = bool(self.viscous.any() or self.coulomb.any())
        self._disturbed = bool(self.disturbance.any())
        self._dt_ns = int(round(cfg.time_step * 1e9))
        self.rng = np.random.default_rng(cfg.seed)
        self.time = 0.0
        self.steps = 0
        self.applied = [0.0] * n  # τ_applied: the clamped command of the last step (n,)
        q0 = cfg.initial_positions if len(cfg.initial_positions) else np.zeros(n)
        self.reset(_per_joint("initial_positions", q0, n))

    def reset(self, q: Sequence[float], v: Sequence[float] | None = None) -> None:
        """Put the controlled joints at q (n,) with velocity v (n,) (zero if None)."""
        v = np.zeros(self.n) if v is None else v
        for j, qi, vi in zip(self.indices, q, v, strict=True):
            p.resetJointState(self.body, j, float(qi), float(vi), physicsClientId=self.client)

    def true_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) (n,) each, exactly, without sensor noise."""
        states = p.getJointStates(self.body, self.indices, physicsClientId=self.client)
        return (np.array([s[0] for s in states]), np.array([s[1] for s in states]))

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured (q, q̇, τ_applied) (n,) each; noise added if configured."""
        q, v = self.true_state()
        if self.config.position_noise:
            q = q + self.rng.normal(0.0, self.config.position_noise, self.n)
        if self.config.velocity_noise:
            v = v + self.rng.normal(0.0, self.config.velocity_noise, self.n)
        return q, v, np.array(self.applied)

    @property
    def time_ns(self) -> int:
        """Sim time in integer nanoseconds (exact: steps × time_step)."""
        return self.steps * self._dt_ns

    def state_lists(self) -> tuple[list[float], list[float], list[float]]:
        """``state()`` as plain lists (for messages), without numpy when there is no noise."""
        if self.config.position_noise or self.config.velocity_noise:
            q, v, tau = self.state()
            return q.tolist(), v.tolist(), tau.tolist()
        states = p.getJointStates(self.body, self.indices, physicsClientId=self.client)
        return [s[0] for s in states], [s[1] for s in states], list(self.applied)

    def check_command(self, tau: Sequence[float]) -> list[float]:
        """The command as n plain floats, or CommandError naming what is wrong.

        A message's float64[] (an array('d')) is read without NumPy: at 1 kHz, in the loop,
        NumPy's conversions took 9 µs of the sim's command callback (1.8 µs warm), the
        callback the answer's latency waits on in one process."""
        if isinstance(tau, array.array):
            values = tau.tolist()
        else:
            values = np.asarray(tau, dtype=float).reshape(-1).tolist()
        if len(values) != self.n:
            raise CommandError(f"command has {len(values)} values; expected {self.n} "
                               f"(one per joint: {self.joint_names})")
        if not math.isfinite(sum(values)):  # NaN/inf propagate into the sum
            bad = [i for i, x in enumerate(values) if not math.isfinite(x)]
            where = f"at index {bad[0]}" if bad else "(values overflow)"
            raise CommandError(f"command has a non-finite value {where}; not applied")
        return values

    def step(self, tau: Sequence[float]) -> None:
        """Apply τ for one time step: saturate, add disturbance and friction, integrate.

        τ_joint = clamp(τ, ±τ_max) + τ_dist − b q̇ − f_c sign(q̇).
        """
        self.step_checked(self.check_command(tau))

    def step_checked(self, tau: list[float]) -> None:
        """``step`` for a command that ``check_command`` already returned (n floats)."""
        actuator = tau
        if self._limited:
            actuator = [u if t > u else -u if t < -u else t
                        for t, u in zip(tau, self._limit, strict=True)]
        total = actuator
        if self._disturbed or self._friction:
            total = np.array(actuator) + self.disturbance
            if self._friction:
                _, v = self.true_state()
                total = total - self.viscous * v - self.coulomb * np.sign(v)
            total = total.tolist()
        p.setJointMotorControlArray(self.body, self.indices, p.TORQUE_CONTROL,
                                    forces=total, physicsClientId=self.client)
        p.stepSimulation(physicsClientId=self.client)
        self.applied = actuator
        self.steps += 1
        self.time = self.steps * self.config.time_step

    def idle_step(self) -> None:
        """Let one time step pass with the joints held still (brakes engaged)."""
        self.steps += 1
        self.time = self.steps * self.config.time_step

    def close(self) -> None:
        """Disconnect the pybullet client."""
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def loadable_urdf(text: str) -> tuple[str, list[str]]:
    """A URDF text pybullet can load from any folder, and the mesh files it had to leave out.

    ``package://pkg/path`` meshes are resolved through the ament index where ``pkg`` is
    installed; a mesh that cannot be found (no such package here, a relative path with no folder
    to be relative to) has its ``<visual>`` or ``<collision>`` element removed. The dynamics are
    unaffected: the world reads masses and inertias from the URDF (URDF_USE_INERTIA_FROM_FILE)
    and collides with nothing.
    """
    import xml.etree.ElementTree as ET

    root = ET.fromstring(text)
    missing: list[str] = []
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in list(link.findall(tag)):
                for mesh in element.iter("mesh"):
                    name = mesh.get("filename", "")
                    path = _resolve_mesh(name)
                    if path is None:
                        missing.append(name)
                        link.remove(element)
                        break
                    mesh.set("filename", path)
    return ET.tostring(root, encoding="unicode"), missing


def _resolve_mesh(name: str) -> str | None:
    """An absolute path for a mesh URI, or None when there is none on this machine."""
    from pathlib import Path

    if name.startswith("package://"):
        pkg, _, rest = name[len("package://"):].partition("/")
        try:
            from ament_index_python.packages import get_package_share_directory

            path = Path(get_package_share_directory(pkg)) / rest
        except Exception:  # noqa: BLE001 - not installed here
            return None
    elif name.startswith("file://"):
        path = Path(name[len("file://"):])
    else:
        path = Path(name)
    return str(path) if path.is_absolute() and path.is_file() else None
