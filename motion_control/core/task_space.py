"""Task-space building blocks (no rclpy): orientation errors, Euler rates, SO(3) Jacobians,
damped inverses.

Conventions: rotations are (3, 3) arrays, R the end-effector's and R_d the desired one, both in
the base frame. The seed's three orientation errors (its "Remark on Computation of Error"):
- Euler angles ZYX, method 1: e_R = φ(R_d) − φ(R); method 2: e_R = φ(Rᵀ R_d).
- Axis–angle: e_R = log(Rᵀ R_d) in the EE frame, R log(Rᵀ R_d) in the base frame.
- Quaternion: e_R = vector part of the unit quaternion of Rᵀ R_d (EE frame), or R times it
  (base frame), on the hemisphere w ≥ 0 (the shortest rotation).
For a small error all agree to first order, the quaternion one at half scale (sin(θ/2) ≈ θ/2).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from motion_control.core import kernels

#: compiled (motion_control.core.kernels), and importable from here
COMPILED = ("cross", "euler_zyx", "euler_zyx_rate_matrix", "euler_zyx_rate_matrix_dot",
            "euler_zyx_rates", "log3", "manipulability_damping", "motion_cross",
            "quaternion_vector", "wrap_angle")


def __getattr__(name: str):
    if name in COMPILED:  # looked up at each import: the compiled function once it exists
        return getattr(kernels, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def rotation_zyx(phi: np.ndarray) -> np.ndarray:
    """R = R_z(ψ) R_y(θ) R_x(ϕ) (3, 3) for φ = (ψ, θ, ϕ)."""
    psi, theta, roll = phi
    return (pin.AngleAxis(psi, np.array([0.0, 0.0, 1.0])).matrix()
            @ pin.AngleAxis(theta, np.array([0.0, 1.0, 0.0])).matrix()
            @ pin.AngleAxis(roll, np.array([1.0, 0.0, 0.0])).matrix())


def so3_right_jacobian_dot(r: np.ndarray, rdot: np.ndarray) -> np.ndarray:
    """d/dt(J_r(r)) ṙ (3,) for J_r(r) = I − a(θ)[r] + b(θ)[r]² (pin.Jexp3), θ = |r|,
    a = (1 − cosθ)/θ², b = (θ − sinθ)/θ³; so that ω̇_b = J_r r̈ + this, for R = Exp(r).

    d/dt(J_r) ṙ = −ȧ [r] ṙ + ḃ [r]² ṙ + b [ṙ][r] ṙ   ([ṙ]ṙ = 0), ȧ = a'θ̇, ḃ = b'θ̇,
    a' = (θ sinθ − 2(1 − cosθ))/θ³, b' = (θ(1 − cosθ) − 3(θ − sinθ))/θ⁴; series below 1e-3.
    """
    theta = float(np.sqrt(r @ r))
    rr = r @ rdot
    if theta < 1e-3:  # a ≈ 1/2 − θ²/24, b ≈ 1/6 − θ²/120: a'θ̇ ≈ −rr/12, b'θ̇ ≈ −rr/60
        da, db, b = -rr / 12.0, -rr / 60.0, 1.0 / 6.0 - theta**2 / 120.0
    else:
        c, s = math.cos(theta), math.sin(theta)
        dtheta = rr / theta
        da = (theta * s - 2.0 * (1.0 - c)) / theta**3 * dtheta
        db = (theta * (1.0 - c) - 3.0 * (theta - s)) / theta**4 * dtheta
        b = (theta - s) / theta**3
    cross = kernels.cross
    rxd = cross(r, rdot)
    return -da * rxd + db * cross(r, rxd) + b * cross(rdot, rxd)


def error_euler_zyx(R: np.ndarray, R_d: np.ndarray, method: int = 1) -> np.ndarray:
    """Method 1: e_R = φ(R_d) − φ(R) (wrapped); method 2: e_R = φ(Rᵀ R_d)."""
    if method == 1:
        return kernels.wrap_angle(kernels.euler_zyx(R_d) - kernels.euler_zyx(R))
    return kernels.euler_zyx(R.T @ R_d)


def error_axis_angle(R: np.ndarray, R_d: np.ndarray, frame: str = "ee") -> np.ndarray:
    """e_R = log(Rᵀ R_d) = θ ω̂ in the EE frame, or R θ ω̂ in the base frame."""
    e = kernels.log3(R.T.dot(R_d))
    return e if frame == "ee" else R.dot(e)


def error_quaternion(R: np.ndarray, R_d: np.ndarray, frame: str = "ee") -> np.ndarray:
    """e_R = sin(θ/2) ω̂, the vector part of quat(Rᵀ R_d) with w ≥ 0, (EE frame) or R times it."""
    v = kernels.quaternion_vector(R.T.dot(R_d))
    return v if frame == "ee" else R.dot(v)


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (n, m): the damped least-squares inverse, bounded near
    singularities; λ = 0 gives the Moore–Penrose inverse of a full-row-rank J."""
    m = J.shape[0]
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(m), np.eye(m))
