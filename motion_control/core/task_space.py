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

import eigenpy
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


def euler_zyx_rates(phi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """φ̇ = E(φ)⁻¹ ω (3,): ψ̇ = ω_z + tanθ (cψ ω_x + sψ ω_y), θ̇ = −sψ ω_x + cψ ω_y,
    ϕ̇ = (cψ ω_x + sψ ω_y) / cosθ. Singular at cosθ = 0 (the representation singularity)."""
    psi, theta = float(phi[0]), float(phi[1])
    cp, sp = math.cos(psi), math.sin(psi)
    wx, wy, wz = float(omega[0]), float(omega[1]), float(omega[2])
    u = (cp * wx + sp * wy) / math.cos(theta)
    return np.array([wz + math.sin(theta) * u, -sp * wx + cp * wy, u])


def euler_zyx_rate_matrix_dot(phi: np.ndarray, phidot: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Ė(φ, φ̇) x (3,) = (ψ̇ ∂E/∂ψ + θ̇ ∂E/∂θ) x, the time derivative of E applied to x."""
    psi, theta = float(phi[0]), float(phi[1])
    dpsi, dtheta = float(phidot[0]), float(phidot[1])
    cp, sp, ct, st = math.cos(psi), math.sin(psi), math.cos(theta), math.sin(theta)
    x1, x2 = float(x[1]), float(x[2])
    return np.array([dpsi * (-cp * x1 - sp * ct * x2) - dtheta * cp * st * x2,
                     dpsi * (-sp * x1 + cp * ct * x2) - dtheta * sp * st * x2,
                     -dtheta * ct * x2])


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
    rxd = cross(r, rdot)
    return -da * rxd + db * cross(r, rxd) + b * cross(rdot, rxd)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b (3,); np.cross costs ~50 µs per call here, this ~1 µs."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def motion_cross(V: np.ndarray, W: np.ndarray) -> np.ndarray:
    """ad_V W = [ω × u + v × η; ω × η] (6,) for twists V = [v; ω], W = [u; η] (Pinocchio's
    Motion.cross, without building Motion objects: ~5 µs each here)."""
    v0, v1, v2, w0, w1, w2 = V.tolist()
    u0, u1, u2, n0, n1, n2 = W.tolist()
    return np.array([w1 * u2 - w2 * u1 + v1 * n2 - v2 * n1,
                     w2 * u0 - w0 * u2 + v2 * n0 - v0 * n2,
                     w0 * u1 - w1 * u0 + v0 * n1 - v1 * n0,
                     w1 * n2 - w2 * n1, w2 * n0 - w0 * n2, w0 * n1 - w1 * n0])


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
    e = pin.log3(R.T.dot(R_d))
    return e if frame == "ee" else R.dot(e)


def quaternion_vector(R_e: np.ndarray) -> np.ndarray:
    """sin(θ/2) ω̂ (3,), the vector part of the unit quaternion of R_e on the hemisphere w ≥ 0."""
    quat = pin.Quaternion(R_e)
    if quat.w < 0:  # q and −q are one rotation: take the shorter way round
        return np.array([-quat.x, -quat.y, -quat.z])
    return np.array([quat.x, quat.y, quat.z])


def error_quaternion(R: np.ndarray, R_d: np.ndarray, frame: str = "ee") -> np.ndarray:
    """e_R = sin(θ/2) ω̂, the vector part of quat(Rᵀ R_d) with w ≥ 0, (EE frame) or R times it."""
    v = quaternion_vector(R.T.dot(R_d))
    return v if frame == "ee" else R.dot(v)


_LLT_OK = eigenpy.ComputationInfo.Success


def manipulability_damping(w: float, threshold: float, damping: float) -> float:
    """λ² = λ_max² (1 − w/w₀)² below the manipulability threshold w₀, else 0 (Nakamura and
    Hanafusa's rule): the exact inverse away from singularities, bounded near them."""
    if w >= threshold:
        return 0.0
    return damping**2 * (1.0 - w / threshold) ** 2


def manipulability(A: np.ndarray) -> tuple[float, eigenpy.LLT]:
    """w = sqrt(det A) for A = J Jᵀ (m, m) (Yoshikawa's manipulability), as the product of the
    Cholesky diagonal; a factorisation that fails (A singular to rounding) counts as w = 0.
    Returns w and the factorisation."""
    llt = eigenpy.LLT(A)
    w = math.prod(llt.matrixL().diagonal().tolist()) if llt.info() == _LLT_OK else 0.0
    return w, llt


def damped_solve(A: np.ndarray, b: np.ndarray, threshold: float,
                 damping: float) -> tuple[np.ndarray, float, float]:
    """x = (A + λ² I)⁻¹ b for A = J Jᵀ (m, m) symmetric positive semi-definite, with λ² from
    ``manipulability_damping``; returns (x (m,), w = sqrt(det A), λ²)."""
    w, llt = manipulability(A)
    lam2 = manipulability_damping(w, threshold, damping)
    if lam2 > 0.0:
        llt = eigenpy.LLT(A + lam2 * np.eye(A.shape[0]))
    return llt.solve(b), w, lam2


def spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x = A⁻¹ b for A (m, m) symmetric positive definite (Cholesky; ~4x faster than numpy's
    solve at m = 6)."""
    return eigenpy.LLT(A).solve(b)


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (n, m): the damped least-squares inverse, bounded near
    singularities; λ = 0 gives the Moore–Penrose inverse of a full-row-rank J."""
    m = J.shape[0]
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(m), np.eye(m))
