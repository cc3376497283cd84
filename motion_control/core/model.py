"""The robot model: Pinocchio from a URDF, reduced to the controlled joints.

Everything is in the model's joint order (Pinocchio's kinematic-tree order); ``joint_names``
lists it. Callers that receive another order (``/joint_states``) map by name.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from motion_control.core.errors import ModelError
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path, resolve_urdf_path

GRAVITY = 9.81


@dataclass(frozen=True)
class Mismatch:
    """How an approximate model differs from the nominal one.

    mass_scale scales every link's inertia (mass and rotational inertia); payload_mass adds a
    point mass at the centre of mass of the body moved by the joint that carries
    ``payload_link``; drop_coriolis makes ĥ(q, q̇) = ĝ(q).
    """

    mass_scale: float = 1.0
    payload_mass: float = 0.0
    payload_link: str = ""
    drop_coriolis: bool = False


def physically_valid(inertia: np.ndarray) -> bool:
    """True when the principal moments λ (of the (3, 3) inertia about the CoM) are ≥ 0 and
    satisfy the triangle inequalities λ_i + λ_j ≥ λ_k, as every rigid body's do."""
    lam = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    return bool(lam[0] >= 0 and lam[0] + lam[1] >= lam[2] * (1 - 1e-12))


def zero_invalid_inertias(model: pin.Model) -> list[str]:
    """Zero the rotational inertia of bodies whose URDF inertia no rigid body can have (mass and
    centre of mass kept), as pybullet's URDF importer does ("Bad inertia tensor properties"), so
    the model equals the simulated plant. Returns the names of the joints whose body changed."""
    changed = []
    for i in range(1, model.njoints):
        body = model.inertias[i]
        if not physically_valid(body.inertia):
            model.inertias[i] = pin.Inertia(body.mass, body.lever, np.zeros((3, 3)))
            changed.append(model.names[i])
    return changed


class RobotModel:
    """A Pinocchio model of the controlled joints of an arm, with its limits.

    Attributes:
        model, data: the (reduced) ``pin.Model`` and its ``pin.Data``.
        joint_names: controlled joints in model order, length n.
        effort_limit, velocity_limit, lower, upper: URDF limits, shape (n,).
        urdf: the URDF text the model was built from.
        zeroed_inertias: joints whose body's URDF inertia was physically impossible and was
            zeroed as pybullet does (xarm6: joint2, joint3).
    """

    def __init__(
        self,
        urdf: str,
        joints: Sequence[str] | None = None,
        locked_positions: Mapping[str, float] | None = None,
        name: str = "",
    ) -> None:
        try:
            full = pin.buildModelFromXML(urdf)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"cannot parse the URDF: {exc}") from exc
        movable = [n for n in list(full.names)[1:]
                   if full.joints[full.getJointId(n)].nv > 0]
        if not movable:
            raise ModelError(f"the URDF (robot {full.name!r}) has no movable joint to control")
        joints = list(joints) if joints else movable
        if len(set(joints)) != len(joints):
            raise ModelError(f"joints lists a name twice: {joints}")
        unknown = [j for j in joints if j not in movable]
        if unknown:
            raise ModelError(
                f"joint(s) {unknown} not in the URDF; its movable joints are {movable}")
        for j in joints:
            jm = full.joints[full.getJointId(j)]
            if jm.nq != 1 or jm.nv != 1:
                raise ModelError(f"joint {j!r} has nq={jm.nq}, nv={jm.nv}; only 1-DoF joints")
        locked_positions = dict(locked_positions or {})
        q_lock = pin.neutral(full)
        lock_ids = []
        for jname in movable:
            if jname in joints:
                continue
            jid = full.getJointId(jname)
            lock_ids.append(jid)
            idx = full.joints[jid].idx_q
            lo, hi = full.lowerPositionLimit[idx], full.upperPositionLimit[idx]
            q_lock[idx] = np.clip(locked_positions.get(jname, 0.0), lo, hi)
        self.locked_positions = {
            n: float(q_lock[full.joints[full.getJointId(n)].idx_q])
            for n in movable if n not in joints
        }
        self.model = pin.buildReducedModel(full, lock_ids, q_lock) if lock_ids else full
        self.model.gravity.linear = np.array([0.0, 0.0, -GRAVITY])
        self.zeroed_inertias = zero_invalid_inertias(self.model)
        self.data = self.model.createData()
        self.urdf = urdf
        self.name = name or self.model.name
        self.joint_names = list(self.model.names)[1:]
        self.n = self.model.nv
        # The caller's order, for mapping commands: order[i] = model index of joints[i].
        self.user_order = np.array([self.joint_names.index(j) for j in joints])
        self.effort_limit = self.model.effortLimit.copy()
        self.velocity_limit = self.model.velocityLimit.copy()
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_urdf_path(cls, path: str | Path, joints: Sequence[str] | None = None,
                       **kw) -> RobotModel:
        """Build from a URDF file."""
        p = resolve_urdf_path(str(path))
        if not p.is_file():
            raise ModelError(f"URDF file {str(p)!r} does not exist")
        return cls(p.read_text(), joints, name=kw.pop("name", p.stem), **kw)

    @classmethod
    def from_builtin(cls, robot: str, joints: Sequence[str] | None = None, **kw) -> RobotModel:
        """Build a built-in robot (``iiwa``, ``panda``, ``xarm6``, ``pendulum``)."""
        if robot not in BUILTIN_ROBOTS:
            raise ModelError(
                f"unknown robot {robot!r}; built-in robots are {sorted(BUILTIN_ROBOTS)}")
        joints = joints or BUILTIN_ROBOTS[robot].joints
        return cls.from_urdf_path(builtin_urdf_path(robot), joints, name=robot, **kw)

    @classmethod
    def load(cls, robot_description: str = "", urdf_path: str = "", robot: str = "",
             joints: Sequence[str] | None = None) -> RobotModel:
        """ROS precedence: ``robot_description`` (URDF text), else ``urdf_path``, else ``robot``."""
        if robot_description.strip():
            return cls(robot_description, joints)
        if urdf_path:
            return cls.from_urdf_path(urdf_path, joints)
        if robot:
            return cls.from_builtin(robot, joints)
        raise ModelError("no model given: set robot_description, urdf_path or robot")

    def with_own_data(self) -> RobotModel:
        """The same model with a ``pin.Data`` of its own: what is computed with it never
        overwrites this one's data (a law built in steps between the steps of the law in force,
        each law stepping on its own)."""
        other = object.__new__(RobotModel)
        other.__dict__.update(self.__dict__)
        other.data = self.model.createData()
        return other

    def with_mismatch(self, mismatch: Mismatch) -> RobotModel:
        """A copy whose inertias differ as ``mismatch`` says (for approximate inverse dynamics)."""
        if not (np.isfinite(mismatch.mass_scale) and mismatch.mass_scale > 0):
            raise ModelError(f"mass_scale must be a positive number, got {mismatch.mass_scale}")
        if not (np.isfinite(mismatch.payload_mass) and mismatch.payload_mass >= 0):
            raise ModelError(f"payload_mass must be >= 0, got {mismatch.payload_mass}")
        other = object.__new__(RobotModel)
        other.__dict__.update(self.__dict__)
        other.model = pin.Model(self.model)
        for i in range(1, other.model.njoints):
            body = other.model.inertias[i]
            other.model.inertias[i] = pin.Inertia(
                body.mass * mismatch.mass_scale, body.lever, body.inertia * mismatch.mass_scale)
        if mismatch.payload_mass > 0:
            jid = self.parent_joint_of(mismatch.payload_link)
            body = other.model.inertias[jid]
            other.model.inertias[jid] = body + pin.Inertia(
                mismatch.payload_mass, body.lever, np.zeros((3, 3)))
        other.data = other.model.createData()
        return other

    def parent_joint_of(self, link: str) -> int:
        """Pinocchio joint id that moves ``link`` (a body frame of the model)."""
        if not self.model.existFrame(link):
            raise ModelError(f"link {link!r} is not a frame of the model")
        jid = self.model.frames[self.model.getFrameId(link)].parentJoint
        if jid == 0:
            raise ModelError(f"link {link!r} is fixed to the base; it moves with no joint")
        return jid

    @property
    def base_frame(self) -> str:
        """The URDF root link: the frame poses are given in (``header.frame_id``)."""
        return self.model.frames[1].name if len(self.model.frames) > 1 else "universe"

    @property
    def default_task_frame(self) -> str:
        """The built-in robot's end-effector frame, else the model's last body frame."""
        if self.name in BUILTIN_ROBOTS:
            return BUILTIN_ROBOTS[self.name].task_frame
        bodies = [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]
        return bodies[-1] if bodies else self.model.frames[-1].name

    def frame_id(self, frame: str) -> int:
        """Id of a frame; a clear error when the model has none of that name."""
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise ModelError(f"frame {frame!r} is not in the model; frames are {names}")
        return self.model.getFrameId(frame)

    # ----------------------------------------------------------------- dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) (n, n), the joint-space inertia matrix (CRBA), symmetric."""
        return pin.crba(self.model, self.data, q).copy()

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, q̇) (n, n), the Christoffel factorisation: Ṁ − 2C is skew-symmetric."""
        return pin.computeCoriolisMatrix(self.model, self.data, q, v).copy()

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) (n,), the generalized gravity torque."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """h(q, q̇) = C(q, q̇) q̇ + g(q) (n,)."""
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (n,), by RNEA."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q)) (n,), by ABA."""
        return pin.aba(self.model, self.data, q, v, tau).copy()

    # ----------------------------------------------------------------- kinematics
    def frame_placement(self, q: np.ndarray, frame: str) -> pin.SE3:
        """T_0f(q): the pose of ``frame`` in the base (world) frame."""
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMf[fid])

    def frame_jacobian(self, q: np.ndarray, frame: str,
                       reference: pin.ReferenceFrame = pin.LOCAL_WORLD_ALIGNED) -> np.ndarray:
        """J(q) (6, n), the frame Jacobian [v; ω] in the given reference frame."""
        fid = self.frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, q, fid, reference).copy()
