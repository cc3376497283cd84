"""Inverse kinematics for one pose: damped least squares on SE(3), inside the joint limits, as
Pinocchio's examples do it. No rclpy. Used to refuse targets the arm cannot reach."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

POSITION_TOL = 1e-6  # m
ROTATION_TOL = 1e-6  # rad


@dataclass(frozen=True)
class IKResult:
    """q (n,) the solution (or the closest found), and its residual error ‖log6(T(q)⁻¹ T_d)‖
    split into position (m) and rotation (rad)."""

    q: np.ndarray
    position_error: float
    rotation_error: float

    @property
    def success(self) -> bool:
        return self.position_error < POSITION_TOL and self.rotation_error < ROTATION_TOL

    def __repr__(self) -> str:
        return (f"IKResult({'ok' if self.success else 'failed'}, position error "
                f"{self.position_error:.3g} m, rotation error {self.rotation_error:.3g} rad)")


def solve(model, frame_id: int, T_d: pin.SE3, q0: np.ndarray, lower: np.ndarray,
          upper: np.ndarray, iterations: int = 200, damping: float = 1e-6,
          restarts: int = 8, seed: int = 0) -> IKResult:
    """q with T(q) = T_d and lower ≤ q ≤ upper, from q0 (n,) then from ``restarts`` random
    configurations: q ← clip(q + J⁺ log6(T(q)⁻¹ T_d)), J⁺ = Jᵀ(J Jᵀ + λI)⁻¹ with J the body
    Jacobian times Jlog6 (Pinocchio's inverse-kinematics example, clipped to the limits)."""
    data = model.createData()
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(lower), lower, -np.pi)
    hi = np.where(np.isfinite(upper), upper, np.pi)
    best = None
    starts = [np.clip(q0, lower, upper)] + [rng.uniform(lo, hi) for _ in range(restarts)]
    for q in starts:
        q = q.copy()
        for _ in range(iterations):
            pin.framesForwardKinematics(model, data, q)
            err = pin.log6(data.oMf[frame_id].actInv(T_d)).vector
            if np.linalg.norm(err[:3]) < POSITION_TOL and np.linalg.norm(err[3:]) < ROTATION_TOL:
                break
            J = pin.Jlog6(data.oMf[frame_id].actInv(T_d)) @ pin.computeFrameJacobian(
                model, data, q, frame_id, pin.LOCAL)
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)
            q = np.clip(q + dq, lower, upper)
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(data.oMf[frame_id].actInv(T_d)).vector
        res = IKResult(q, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:])))
        if res.success:
            return res
        if best is None or res.position_error + res.rotation_error < (
                best.position_error + best.rotation_error):
            best = res
    return best


def reach(model, frame_id: int) -> tuple[np.ndarray, float]:
    """(p₀ (3,), r): no configuration puts the frame farther than r from p₀, the first
    joint's origin — the sum of the distances between successive joint origins and from the
    last joint to the frame, at the neutral configuration."""
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    chain, j = [], model.frames[frame_id].parentJoint
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    chain.reverse()
    points = [data.oMi[j].translation for j in chain] + [data.oMf[frame_id].translation]
    r = sum(float(np.linalg.norm(b - a)) for a, b in zip(points, points[1:], strict=False))
    return points[0].copy(), r
