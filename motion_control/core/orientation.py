"""The seed's orientation errors for the analytic-Jacobian task laws, each with its rate (no rclpy).

Each representation gives, from the measured (R, ω) and desired (R_d, ω_d, ω̇_d) orientation
(rotations (3, 3) and angular velocities (3,) in the base frame):
- e_R (3,), the orientation error, and ė_R (3,) = B (ω_d − ω) + (desired-only terms), its rate;
- B (3, 3), the map from the base-frame angular velocity to the rate: J_a's rotational rows are
  B J_ω, with J_ω the geometric (base-frame) angular Jacobian;
- ω̇* (3,), the angular acceleration (base frame) for which ë_R + K_v ė_R + K_p e_R = 0.
Applying J_g⁻¹ to [p̈*; ω̇*] − J̇_g q̇ is the seed's y = J_a⁻¹(ẍ_d + K_v ė + K_p e − J̇_a q̇) with
J_a = diag(I, B) J_g: the same vector, without forming J_a or its derivative.

For ``euler_zyx`` ė_R is the exact time derivative of e_R, so the error dynamics are exactly
linear. For ``axis_angle`` and ``quaternion`` ė_R is the seed's angular-velocity error
(ω_d − ω in the base frame, Rᵀ(ω_d − ω) in the EE frame): to first order d/dt e_R, so the
closed loop is linear for small errors and converges for large ones.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pinocchio as pin

from motion_control.core import kernels
from motion_control.core.errors import MotionControlError

Result = tuple[np.ndarray, np.ndarray, np.ndarray]


class OrientationRep:
    """One orientation-error representation (see the module docstring). The arithmetic is
    compiled (motion_control.core.kernels), selected by ``code``."""

    name: ClassVar[str] = ""
    code: int = -1

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

    def evaluate(self, R: np.ndarray, w: np.ndarray, R_d: np.ndarray, w_d: np.ndarray,
                 dw_d: np.ndarray, kp: np.ndarray, kv: np.ndarray) -> Result:
        """(e_R, ė_R, ω̇*), each (3,); kp, kv (3,) the diagonal orientation gains."""
        return kernels.orientation_error(self.code, R, w, R_d, w_d, dw_d, kp, kv)

    def rate_matrix(self, R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
        """B (3, 3): ∂ė_R/∂(−ω), so J_a's rotational rows are B J_ω."""
        return kernels.rate_matrix(self.code, R, R_d)

    def evaluate6(self, T: pin.SE3, V: np.ndarray, T_d: pin.SE3, V_d: np.ndarray,
                  A_d: np.ndarray, kp: np.ndarray, kv: np.ndarray) -> Result:
        """The 6-D (e, ė, ẍ*) = ([e_p; e_R], [ė_p; ė_R], [p̈*; ω̇*]) for poses T, T_d and
        base-frame [ṗ; ω], [p̈; ω̇]; kp, kv (6,). e_p = p_d − p, ė_p = ṗ_d − ṗ,
        p̈* = p̈_d + K_v ė_p + K_p e_p."""
        return kernels.task_error(self.code, T.rotation, T.translation, V, T_d.rotation,
                                  T_d.translation, V_d, A_d, kp, kv)


class EulerZYX1(OrientationRep):
    """Method 1: e_R = φ_d − φ (wrapped), ė_R = φ̇_d − φ̇, φ̇ = E(φ)⁻¹ω, B = E(φ)⁻¹.

    φ̈ = E⁻¹(ω̇ − Ė φ̇), so ω̇* = E(φ)(φ̈_d + K_v ė + K_p e) + Ė(φ, φ̇) φ̇, with
    φ̇_d = E(φ_d)⁻¹ ω_d and φ̈_d = E(φ_d)⁻¹ (ω̇_d − Ė(φ_d, φ̇_d) φ̇_d).
    """

    name = "euler_zyx"
    code = kernels.EULER1


class EulerZYX2(OrientationRep):
    """Method 2: e_R = φ(Rᵀ R_d), ė_R = E(e_R)⁻¹ ω_e, ω_e = Rᵀ(ω_d − ω), B = E(e_R)⁻¹ Rᵀ.

    ω_e is the angular velocity of R_e = Rᵀ R_d in the EE frame; ω̇_e = Rᵀ(ω̇_d − ω̇) − ω_b × ω_e
    (ω_b = Rᵀω) and ë_R = E⁻¹(ω̇_e − Ė ė_R), so ω̇* = ω̇_d − ω × ω_d + R(E(K_v ė + K_p e) − Ė ė).
    """

    name = "euler_zyx"
    code = kernels.EULER2


class AxisAngle(OrientationRep):
    """e_R = log(Rᵀ R_d) = θ ω̂ (EE frame) or R θ ω̂ (base frame); the seed's rate.

    Base frame: ė = ω_d − ω, B = I, ω̇* = ω̇_d + K_v ė + K_p e. EE frame: ė = Rᵀ(ω_d − ω),
    B = Rᵀ, ω̇* = ω̇_d − ω × ω_d + R(K_v ė + K_p e).
    """

    name = "axis_angle"
    _codes: ClassVar[dict[str, int]] = {"base": kernels.AXIS_BASE, "ee": kernels.AXIS_EE}

    def __init__(self, frame: str = "base") -> None:
        self.frame = frame
        self.code = self._codes[frame]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.frame!r})"


class Quaternion(AxisAngle):
    """e_R = vector part of quat(Rᵀ R_d), w ≥ 0 (EE frame) or R times it (base frame); the
    rates as for axis-angle."""

    name = "quaternion"
    _codes: ClassVar[dict[str, int]] = {"base": kernels.QUAT_BASE, "ee": kernels.QUAT_EE}


def make_orientation_error(name: str, euler_method: int = 1,
                           frame: str = "base") -> OrientationRep:
    """The representation ``name`` (euler_zyx, axis_angle, quaternion); frame "ee" or "base"
    applies to axis_angle and quaternion, euler_method 1 or 2 to euler_zyx."""
    if frame not in ("ee", "base"):
        raise MotionControlError(f"task.error_frame must be 'ee' or 'base', got {frame!r}")
    if euler_method not in (1, 2):  # checked whatever the representation
        raise MotionControlError(f"task.euler_method must be 1 (φ_d − φ) or 2 (φ(Rᵀ R_d)), "
                                 f"got {euler_method!r}")
    if name == "euler_zyx":
        return EulerZYX1() if euler_method == 1 else EulerZYX2()
    if name == "axis_angle":
        return AxisAngle(frame)
    if name == "quaternion":
        return Quaternion(frame)
    raise MotionControlError(f"orientation_error must be euler_zyx, axis_angle or quaternion, "
                             f"got {name!r}")
