"""Task-space building blocks (no rclpy): orientation errors, Euler rates, damped inverses.

Conventions: rotations are (3, 3) arrays, R the end-effector's and R_d the desired one, both in
the base frame. The seed's three orientation errors (its "Remark on Computation of Error"):
- Euler angles ZYX, method 1: e_R = φ(R_d) − φ(R); method 2: e_R = φ(Rᵀ R_d).
- Axis–angle: e_R = log(Rᵀ R_d) in the EE frame, R log(Rᵀ R_d) in the base frame.
- Quaternion: e_R = vector part of the unit quaternion of Rᵀ R_d (EE frame), or R times it
  (base frame), on the hemisphere w ≥ 0 (the shortest rotation).
For a small error all agree to first order, the quaternion one at half scale (sin(θ/2) ≈ θ/2).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """φ = (ψ, θ, ϕ) (3,) with R = R_z(ψ) R_y(θ) R_x(ϕ); singular at θ = ±π/2."""
    return np.array([np.arctan2(R[1, 0], R[0, 0]),
                     np.arctan2(-R[2, 0], np.hypot(R[2, 1], R[2, 2])),
                     np.arctan2(R[2, 1], R[2, 2])])


def rotation_zyx(phi: np.ndarray) -> np.ndarray:
    """R = R_z(ψ) R_y(θ) R_x(ϕ) (3, 3) for φ = (ψ, θ, ϕ)."""
    psi, theta, roll = phi
    return (pin.AngleAxis(psi, np.array([0.0, 0.0, 1.0])).matrix()
            @ pin.AngleAxis(theta, np.array([0.0, 1.0, 0.0])).matrix()
            @ pin.AngleAxis(roll, np.array([1.0, 0.0, 0.0])).matrix())


def euler_zyx_rate_matrix(phi: np.ndarray) -> np.ndarray:
    """E(φ) (3, 3) with ω = E(φ) φ̇, ω the angular velocity in the base frame."""
    psi, theta, _ = phi
    cp, sp, ct, st = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta)
    return np.array([[0.0, -sp, cp * ct],
                     [0.0, cp, sp * ct],
                     [1.0, 0.0, -st]])


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (−π, π]."""
    return -((-np.asarray(a) + np.pi) % (2 * np.pi) - np.pi)


def error_euler_zyx(R: np.ndarray, R_d: np.ndarray, method: int = 1) -> np.ndarray:
    """Method 1: e_R = φ(R_d) − φ(R) (wrapped); method 2: e_R = φ(Rᵀ R_d)."""
    if method == 1:
        return wrap_angle(euler_zyx(R_d) - euler_zyx(R))
    return euler_zyx(R.T @ R_d)


def error_axis_angle(R: np.ndarray, R_d: np.ndarray, frame: str = "ee") -> np.ndarray:
    """e_R = log(Rᵀ R_d) = θ ω̂ in the EE frame, or R θ ω̂ in the base frame."""
    e = pin.log3(R.T @ R_d)
    return e if frame == "ee" else R @ e


def error_quaternion(R: np.ndarray, R_d: np.ndarray, frame: str = "ee") -> np.ndarray:
    """e_R = sin(θ/2) ω̂, the vector part of quat(Rᵀ R_d) with w ≥ 0, (EE frame) or R times it."""
    quat = pin.Quaternion(R.T @ R_d)
    v = np.array([quat.x, quat.y, quat.z])
    if quat.w < 0:  # q and −q are one rotation: take the shorter way round
        v = -v
    return v if frame == "ee" else R @ v


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (n, m): the damped least-squares inverse, bounded near
    singularities; λ = 0 gives the Moore–Penrose inverse of a full-row-rank J."""
    m = J.shape[0]
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(m), np.eye(m))
