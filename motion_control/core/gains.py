"""Joint gains: K_p, K_v, K_i as diagonal matrices, held as (n,) vectors, validated."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from motion_control.core.errors import GainError

Scalars = float | int | Sequence[float] | np.ndarray


def per_joint(name: str, value: Scalars, n: int, allow_inf: bool = False) -> np.ndarray:
    """A gain given as one value or one per joint, as an (n,) float vector (NaN refused;
    inf refused unless ``allow_inf``)."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise GainError(f"{name} must be a number or a list of numbers, got {value!r}") from exc
    if arr.size == 1:
        arr = np.full(n, arr[0])
    if arr.size != n:
        raise GainError(f"{name} has {arr.size} values; give 1 or {n} (one per joint)")
    if np.isnan(arr).any() or (not allow_inf and np.isinf(arr).any()):
        raise GainError(f"{name} has a non-finite value: {arr.tolist()}")
    return arr


def positive(name: str, arr: np.ndarray, symbol: str) -> np.ndarray:
    """Refuse a diagonal gain that is not positive definite (some entry ≤ 0)."""
    bad = np.flatnonzero(arr <= 0)
    if bad.size:
        i = int(bad[0])
        raise GainError(
            f"{name}[{i}] = {arr[i]:g} is not positive: {symbol} must be positive definite")
    return arr


def from_natural_frequency(omega: np.ndarray, zeta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """K_p = ω², K_v = 2ζω: n decoupled ë + 2ζω ė + ω² e = 0 under inverse dynamics."""
    return omega**2, 2.0 * zeta * omega


def routh_hurwitz(kp: np.ndarray, kv: np.ndarray, ki: np.ndarray) -> None:
    """Refuse PID-ID gains unless s³ + K_v s² + K_p s + K_i is Hurwitz: K_i < K_p K_v."""
    bad = np.flatnonzero(ki >= kp * kv)
    if bad.size:
        i = int(bad[0])
        raise GainError(
            f"pid_inverse_dynamics needs K_i < K_p K_v on every joint (Routh-Hurwitz); joint {i}: "
            f"K_i = {ki[i]:g} >= K_p K_v = {kp[i] * kv[i]:g}")


@dataclass(frozen=True)
class Gains:
    """Diagonal gains, each an (n,) vector; integral_limit bounds |∫e| per joint (anti-windup)."""

    kp: np.ndarray
    kv: np.ndarray
    ki: np.ndarray
    integral_limit: np.ndarray

    @property
    def n(self) -> int:
        return self.kp.size

    def __repr__(self) -> str:
        return (f"Gains(kp={format_vector(self.kp)}, kv={format_vector(self.kv)}, "
                f"ki={format_vector(self.ki)}, integral_limit="
                f"{format_vector(self.integral_limit)})")


def format_vector(x) -> str:
    """One value when every entry is equal, else the list; 4 significant digits."""
    x = np.asarray(x, dtype=float).ravel()
    if x.size and np.all(x == x[0]):
        return f"{x[0]:.4g}"
    return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"


def make_gains(
    n: int,
    kp: Scalars = 100.0,
    kv: Scalars = 20.0,
    ki: Scalars = 0.0,
    natural_frequency: Scalars | None = None,
    damping_ratio: Scalars = 1.0,
    integral_limit: Scalars = math.inf,
) -> Gains:
    """Validated gains for n joints.

    With ``natural_frequency`` ω given (not None, not empty, not 0), K_p = ω² and K_v = 2ζω
    replace ``kp`` and ``kv``. K_p and K_v must be positive definite; K_i ≥ 0 (the laws that
    integrate require it positive, see ``require_integral``); integral_limit > 0 (inf: none).
    """
    # Every gain given is checked, also those the ω, ζ form replaces: nothing invalid is kept.
    kp_v = positive("kp", per_joint("kp", kp, n), "K_p")
    kv_v = positive("kv", per_joint("kv", kv, n), "K_v")
    zeta = positive("damping_ratio", per_joint("damping_ratio", damping_ratio, n), "ζ")
    if natural_frequency is not None and np.size(natural_frequency) and np.any(
            np.asarray(natural_frequency, dtype=float) != 0):
        omega = positive("natural_frequency", per_joint("natural_frequency", natural_frequency, n),
                         "ω")
        kp_v, kv_v = from_natural_frequency(omega, zeta)
    ki_v = per_joint("ki", ki, n)
    bad = np.flatnonzero(ki_v < 0)
    if bad.size:
        raise GainError(f"ki[{int(bad[0])}] = {ki_v[bad[0]]:g} is negative: K_i must be >= 0")
    lim = per_joint("integral_limit", integral_limit, n, allow_inf=True)
    if (lim <= 0).any():
        raise GainError(f"integral_limit must be positive (inf: no limit), got {lim.tolist()}")
    return Gains(kp_v, kv_v, ki_v, lim)


def require_integral(gains: Gains, law: str) -> None:
    """Refuse a law that integrates the error when K_i is not positive definite."""
    positive("ki", gains.ki, f"K_i of {law}")
