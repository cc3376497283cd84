"""Is a law's sampled closed loop stable? The loop linearised at a configuration, sampled as the
plant integrates it, checked before any gain is applied. No rclpy.

Every law, linearised about a held reference at rest (q̇ = 0), gives error dynamics

    ë = −A_p e − A_v ė − A_i z,   ż = e   (e, ė, z (m,); A_p, A_v, A_i (m, m))

in some coordinates (joints, or task axes). The plant (pybullet, and most robot drivers)
integrates it by semi-implicit Euler with the command held over the period h (zero-order hold):
ė_{k+1} = ė_k + h u_k, e_{k+1} = e_k + h ė_{k+1}, where u_k is the acceleration commanded from
state k (delay 0: lockstep, or a realtime loop that answers within the period) or from state
k − 1 (delay 1: the answer missed its period and the previous command was held). The integral
is the controller's forward Euler, z_k = z_{k−1} + h e_k. The loop is stable iff the spectral
radius ρ of the one-period transition matrix Φ is below 1.

This is exact for the inverse-dynamics family (the loop is linear: A = diag(K)) and for the task
inverse-dynamics laws along each task axis; for the PD family it is the linearisation at the
configuration given (M(q) and ∂g/∂q vary with q), so a margin is kept: the gains are accepted
only if ``margin`` times them is still stable at both delays.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass, field

import numpy as np

from motion_control.core.errors import GainError

DELAYS = (0, 1)  # periods between the state and the command that answers it
#: ρ at most this is not divergent: a mode with ρ = 1 exactly is a direction the law leaves
#: free (task_pd_gravity at a singularity, a 7-DoF arm's null space without posture gains)
MARGINAL = 1.0 + 1e-9


def transition_matrix(A_p: np.ndarray, A_v: np.ndarray, A_i: np.ndarray | None, h: float,
                      delay: int) -> np.ndarray:
    """Φ of ë = −A_p e − A_v ė − A_i z sampled as above, state [e, ė, (z), (u_{k−1})].

    Shapes: A_* (m, m); Φ (2m, 2m), + m with an integral, + m with a delay.

    Example: one joint under inverse dynamics, K_p = 400, K_v = 40, h = 1 ms:
    ``max(abs(np.linalg.eigvals(transition_matrix([[400.]], [[40.]], None, 1e-3, 0))))``
    is 0.98 (stable); K_v = 2000 gives 1.0 + (unstable: h K_v ≥ 2).
    """
    A_p, A_v = np.atleast_2d(A_p), np.atleast_2d(A_v)
    m = A_p.shape[0]
    I, Z = np.eye(m), np.zeros((m, m))  # noqa: E741 - the identity
    integral = A_i is not None and np.any(A_i)
    # the command u_k = F x_k with x_k = [e_k, ė_k, z_{k−1}]
    if integral:
        A_i = np.atleast_2d(A_i)
        F = np.hstack([-(A_p + h * A_i), -A_v, -A_i])
        zrow = np.hstack([h * I, Z, I])
    else:
        F = np.hstack([-A_p, -A_v])
    nx = F.shape[1]
    # x_{k+1} = P x_k + G u_applied
    P = np.zeros((nx, nx))
    P[:m, :m], P[:m, m:2 * m] = I, h * I
    P[m:2 * m, m:2 * m] = I
    if integral:
        P[2 * m:, :] = zrow
    G = np.zeros((nx, m))
    G[:m], G[m:2 * m] = h * h * I, h * I
    if delay == 0:
        return P + G @ F
    # state [x_k, u_{k−1}]: x_{k+1} = P x_k + G u_{k−1}, u_k = F x_k
    return np.block([[P, G], [F, np.zeros((m, m))]])


def spectral_radius(A_p, A_v, A_i, h: float, delay: int) -> float:
    """ρ(Φ): the sampled loop is stable iff ρ < 1."""
    return float(np.max(np.abs(np.linalg.eigvals(transition_matrix(A_p, A_v, A_i, h, delay)))))


@dataclass
class LoopModel:
    """One closed loop to check: its coordinates and diagonal gains, and how the gains make
    (A_p, A_v, A_i).

    coords: names of the m coordinates (joint names or task axes); gains: parameter name →
    (m,) values as the user sets them (e.g. ``{"kp": ..., "kv": ...}``); matrices: gains →
    (A_p, A_v, A_i or None); inertia: (m,) the inertia each coordinate moves (for the
    message), with its unit; derived: the gain entries derived rather than given (``"kp[3]"``:
    settings.mark_derived).
    """

    coords: Sequence[str]
    gains: dict[str, np.ndarray]
    matrices: Callable[[dict[str, np.ndarray]], tuple[np.ndarray, np.ndarray, np.ndarray | None]]
    inertia: np.ndarray | None = None
    inertia_unit: str | Sequence[str] = ""
    derived: set[str] = field(default_factory=set)
    project: Callable[[np.ndarray], np.ndarray] | None = None  # state mode -> coords

    def radius(self, gains: dict[str, np.ndarray], h: float, delay: int) -> float:
        A_p, A_v, A_i = self.matrices(gains)
        return spectral_radius(A_p, A_v, A_i, h, delay)


def _scaled(gains: dict[str, np.ndarray], s: float) -> dict[str, np.ndarray]:
    return {k: s * v for k, v in gains.items()}


def worst(loop: LoopModel, h: float, margin: float) -> tuple[float, int]:
    """(ρ, delay) of the least stable of the delays, with the gains times ``margin``."""
    scaled = _scaled(loop.gains, margin)
    return max((loop.radius(scaled, h, d), d) for d in DELAYS)


def check_loop(loop: LoopModel, h: float, margin: float, what: str) -> None:
    """GainError naming the coordinate, the gain and its bound unless ``margin`` times the
    gains is stable at both delays (h the period in s; margin ≥ 1)."""
    for _ in check_loop_steps(loop, h, margin, what):
        pass


def check_loop_steps(loop: LoopModel, h: float, margin: float, what: str
                     ) -> Generator[None, None, None]:
    """check_loop in steps, a yield before each spectral radius (one eigenvalue problem of
    2m–4m, ~0.1–0.3 ms for 7 joints) and before the search for the culprit of a refusal."""
    scaled = _scaled(loop.gains, margin)
    radii = []
    for d in DELAYS:
        yield
        radii.append((loop.radius(scaled, h, d), d))
    rho, delay = max(radii)
    if rho <= MARGINAL:
        return
    yield
    yield from _refuse_steps(loop, h, margin, what, rho, delay)


#: s of work of a refusal's search for its culprit between two yields: the search is many
#: small eigenvalue problems (72–199 ms in all for 7 joints in-process), and the controller
#: runs one slice per period in the slack after a command
SEARCH_SLICE = 1e-4


class _Slices:
    """Yield points for a long search: ``pause()`` yields once SEARCH_SLICE s of work have
    passed since the search last resumed."""

    def __init__(self) -> None:
        self.resumed = time.perf_counter()

    def __repr__(self) -> str:
        return f"_Slices(resumed={self.resumed:.6f})"

    def pause(self) -> Generator[None, None, None]:
        if time.perf_counter() - self.resumed >= SEARCH_SLICE:
            yield
            self.resumed = time.perf_counter()


def _refuse_steps(loop: LoopModel, h: float, margin: float, what: str, rho: float,
                  delay: int) -> Generator[None, None, None]:
    """Raise the GainError of an unstable loop (ρ at ``delay``): what to change, and to what;
    in slices of SEARCH_SLICE s of work."""
    slices = _Slices()
    coord, name, value, bound = yield from _culprit_steps(loop, h, margin, delay, slices)
    at = (f"at a {h * 1e3:g} ms period"
          + (" with the command held one period" if delay else ""))
    where = f"{name}[{coord}] = {value:.4g} on {loop.coords[coord]}"
    if loop.inertia is not None:
        unit = (loop.inertia_unit if isinstance(loop.inertia_unit, str)
                else loop.inertia_unit[coord])
        where += f" (inertia {loop.inertia[coord]:.3g} {unit})"
    derived = (f" ({name} was derived from the bandwidth: lower the natural frequency or set "
               f"{name})" if f"{name}[{coord}]" in loop.derived else "")
    if bound is None:
        scale = yield from _joint_scale_steps(loop, h, margin, coord, slices)
        given = ", ".join(f"{k}[{coord}] = {v[coord]:.4g}" for k, v in loop.gains.items())
        fix = (f"scale them by less than {scale:.3g} ("
               + ", ".join(f"{k}[{coord}] < {v[coord] * scale:.3g}"
                           for k, v in loop.gains.items()) + ")"
               if scale else "lower the gains")
        raise GainError(f"{what}: {given} on {loop.coords[coord]} make the sampled loop "
                        f"unstable {at} (spectral radius {rho:.3g} with the gains times the "
                        f"margin {margin:g}): {fix}{derived}")
    raise GainError(f"{what}: {where} makes the sampled loop unstable {at} (margin "
                    f"{margin:g}): {name}[{coord}] must be below {bound:.3g}{derived}")


def _one_dof_stable(loop: LoopModel, coord: int, gains: dict[str, float], h: float,
                    margin: float) -> bool:
    """Coordinate ``coord`` alone, as a 1-DoF loop of its own inertia (acceleration gains where
    the loop has none), with the gains times ``margin``."""
    inertia = 1.0 if loop.inertia is None else float(loop.inertia[coord])
    k = {n.rsplit(".", 1)[-1].replace("nullspace_", ""): margin * v / inertia
         for n, v in gains.items()}
    A_i = [[k["ki"]]] if k.get("ki") else None
    return max(spectral_radius([[k.get("kp", 0.0)]], [[k.get("kv", 0.0)]], A_i, h, d)
               for d in DELAYS) <= MARGINAL


def _bound_steps(stable: Callable[[float], bool], value: float, slices: _Slices
                 ) -> Generator[None, None, float | None]:
    """The largest x ≤ value with stable(x) (the stable set may be a window: an undamped loop
    with a delay is unstable)."""
    return (yield from _largest_stable_steps(
        stable, [value * f for f in (0.9, 0.7, 0.5, 0.3, 0.1, 0.03, 0.01, 1e-3, 1e-4, 0.0)],
        value, slices))


def _largest_stable_steps(stable: Callable[[float], bool], grid: Sequence[float], top: float,
                          slices: _Slices) -> Generator[None, None, float | None]:
    """The largest x ≤ top with stable(x): the first stable point of ``grid`` (descending,
    below ``top``), bisected towards the grid point before it (``top`` for the first); None
    when no grid point is stable."""
    above = top
    for x in grid:
        ok = stable(x)
        yield from slices.pause()
        if ok:
            break
        above = x
    else:
        return None
    lo, hi = x, above
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
        yield from slices.pause()
    return lo


#: halvings of a bound's bracket (at most 10× wide): 2⁻²⁴ of it (~5e-7 of the bound), far
#: below the 3 digits shown
BISECTIONS = 24


def _culprit_steps(loop: LoopModel, h: float, margin: float, delay: int, slices: _Slices):
    """(coordinate, gain name, value, bound or None) that a user can change (a generator).

    First each coordinate alone (its own inertia, exact for the decoupled loops): the gain that
    most exceeds its bound. If every coordinate is stable alone, the coupling is at fault: the
    coordinate that moves most in the unstable mode, and the first of its gains whose reduction
    alone stabilises the coupled loop."""
    m = len(loop.coords)
    found = []
    for c in range(m):
        g = {k: float(v[c]) for k, v in loop.gains.items()}
        alone = _one_dof_stable(loop, c, g, h, margin)
        yield from slices.pause()
        if alone:
            continue
        for name, value in g.items():
            if value <= 0:
                continue
            b = yield from _bound_steps(lambda x, c=c, g=g, name=name: _one_dof_stable(
                loop, c, {**g, name: x}, h, margin), value, slices)
            if b is not None:
                found.append((value / max(b, 1e-300), c, name, value, b))
                break
    if found:
        _, c, name, value, b = max(found)
        return c, name, value, b
    A_p, A_v, A_i = loop.matrices(_scaled(loop.gains, margin))
    w, V = np.linalg.eig(transition_matrix(A_p, A_v, A_i, h, delay))
    mode = V[:, int(np.argmax(np.abs(w)))]
    n = A_p.shape[0]
    e, de = mode[:n], mode[n:2 * n]
    if loop.project is not None:
        e, de = loop.project(e), loop.project(de)
    coord = int(np.argmax(np.abs(e) + np.abs(de)))
    for name, values in loop.gains.items():
        def stable(x, name=name):
            g = {k: v.copy() for k, v in loop.gains.items()}
            g[name][coord] = x
            return worst(LoopModel(loop.coords, g, loop.matrices), h, margin)[0] <= MARGINAL

        b = (yield from _bound_steps(stable, float(values[coord]), slices)
             if values[coord] > 0 else None)
        if b is not None:
            return coord, name, float(values[coord]), b
    name = next(iter(loop.gains))
    return coord, name, float(loop.gains[name][coord]), None


def _joint_scale_steps(loop: LoopModel, h: float, margin: float, coord: int, slices: _Slices
                       ) -> Generator[None, None, float | None]:
    """The largest factor by which all gains of one coordinate can be scaled, together, and the
    loop is stable (None if none below 1 is)."""
    def stable(f):
        g = {k: v.copy() for k, v in loop.gains.items()}
        for v in g.values():
            v[coord] *= f
        return worst(LoopModel(loop.coords, g, loop.matrices), h, margin)[0] <= MARGINAL

    return (yield from _largest_stable_steps(stable, [10.0**-k for k in range(1, 8)], 1.0,
                                             slices))


# ----------------------------------------------------------------- each law's linearised loop
ID_FAMILY = ("inverse_dynamics", "pid_inverse_dynamics")
TASK_AXES = ("x", "y", "z", "rx", "ry", "rz")


def analytic_jacobian(model, frame: str, orientation, q: np.ndarray) -> np.ndarray:
    """J_a = diag(I, B) J_g (6, n) at q, with the target at the current pose (e = 0)."""
    import pinocchio as pin

    T = model.frame_placement(q, frame)
    J = model.frame_jacobian(q, frame, pin.LOCAL_WORLD_ALIGNED)
    J[3:] = orientation.rate_matrix(T.rotation, T.rotation).dot(J[3:])
    return J


def task_inertia_diagonal(model, frame: str, orientation, q: np.ndarray) -> np.ndarray:
    """Λ̄ (6,), Λ̄_i = 1/(J_a M⁻¹ J_aᵀ)_ii at q: the inertia task axis i moves when the other
    axes are free (kg for the position axes, kg m² for the orientation axes). Finite at a
    singularity (it is ≤ the diagonal of Λ = (J_a M⁻¹ J_aᵀ)⁻¹ where that exists)."""
    J = analytic_jacobian(model, frame, orientation, q)
    lam_inv = J @ np.linalg.solve(model.mass_matrix(q), J.T)
    d = np.diag(lam_inv)
    return 1.0 / np.maximum(d, 1e-6 * d.max())  # an axis the arm cannot move: kept finite


def _diag_loop(coords, gains: dict[str, np.ndarray], kp: str, kv: str, ki: str | None,
               derived: set[str], inertia=None, unit="") -> LoopModel:
    """A loop that is n decoupled ë + K_v ė + K_p e (+ K_i z) = 0 (acceleration gains)."""
    def matrices(g):
        return np.diag(g[kp]), np.diag(g[kv]), (np.diag(g[ki]) if ki else None)

    return LoopModel(list(coords), gains, matrices, inertia, unit, derived)


def law_loops(law, q: np.ndarray, derived: set[str] | None = None) -> list[LoopModel]:
    """The closed loops of ``law`` linearised at q (n,), about a reference held there at rest.

    - inverse_dynamics, pid_inverse_dynamics: ë = −K_p e − K_v ė (− K_i z) per joint, exact.
    - approximate_inverse_dynamics: M ë = −M̂ (K_p e + K_v ė) − ∂(g − ĝ)/∂q e.
    - pd, pid, pd_feedforward (gravity not cancelled at q): M ë = −(K_p + ∂g/∂q) e − K_v ė
      (− K_i z); pd_gravity, pd_plus (g(q) cancelled): M ë = −K_p e − K_v ė.
    - task_inverse_dynamics, se3_inverse_dynamics: ë = −K_p e − K_v ė (− K_i z) per task axis,
      exact, and on a redundant arm the posture q̈₀ per joint.
    - task_pd_gravity: M q̈ = −(J_aᵀ K_p J_a + N M K_p,n) δq − (J_aᵀ K_v J_a + N M K_v,n) q̇,
      N = I − J⁺J (the null-space projector the law uses).
    """
    import pinocchio as pin

    derived = set() if derived is None else derived
    model = law.robot
    M = model.mass_matrix(q)
    Minv = np.linalg.inv(M)
    names = model.joint_names
    inertia = 1.0 / np.diag(Minv)  # what each joint moves with the others free
    if law.space == "joint":
        gains = {"kp": law.kp, "kv": law.kv}
        ki = "ki" if law.integrates else None
        if ki:
            gains["ki"] = law.ki
        if law.name in ID_FAMILY:
            return [_diag_loop(names, gains, "kp", "kv", ki, derived)]
        if law.name == "approximate_inverse_dynamics":
            approx = law.model
            Mhat = pin.crba(approx, approx.createData(), q)
            Mhat = np.triu(Mhat) + np.triu(Mhat, 1).T
            dg = (pin.computeGeneralizedGravityDerivatives(model.model, model.data, q)
                  - pin.computeGeneralizedGravityDerivatives(approx, approx.createData(), q))
            B = Minv @ Mhat

            def matrices(g):
                return B * g["kp"] + Minv @ dg, B * g["kv"], None
        else:
            G = (np.zeros((model.n, model.n)) if law.name in ("pd_gravity", "pd_plus") else
                 pin.computeGeneralizedGravityDerivatives(model.model, model.data, q).copy())

            def matrices(g):
                return (Minv @ (np.diag(g["kp"]) + G), Minv * g["kv"],
                        (Minv * g["ki"]) if "ki" in g else None)
        return [LoopModel(names, gains, matrices, inertia, "kg m²", derived)]
    # task space
    task = law.task
    tg = {"task.kp": law.tkp, "task.kv": law.tkv}
    loops = []
    posture = {"task.nullspace_kp": law.nkp, "task.nullspace_kv": law.nkv}
    if law.name == "task_pd_gravity":
        J_a = analytic_jacobian(model, task.frame, task.orientation, q)
        J = model.frame_jacobian(q, task.frame, pin.LOCAL_WORLD_ALIGNED)
        N = (np.eye(model.n) - J.T @ np.linalg.solve(J @ J.T + 1e-12 * np.eye(6), J)
             if law.redundant else np.zeros((model.n, model.n)))
        NM = N @ M

        def matrices(g):
            return (Minv @ (J_a.T @ (g["task.kp"][:, None] * J_a) + NM * law.nkp),
                    Minv @ (J_a.T @ (g["task.kv"][:, None] * J_a) + NM * law.nkv), None)

        lam = task_inertia_diagonal(model, task.frame, task.orientation, q)
        loop = LoopModel(list(TASK_AXES), tg, matrices, lam, ["kg"] * 3 + ["kg m²"] * 3, derived)
        loop.project = lambda mode: J_a @ mode
        return [loop]
    ki = None
    if getattr(law, "integrates", False):
        tg["task.ki"] = law.tki
        ki = "task.ki"
    loops.append(_diag_loop(TASK_AXES, tg, "task.kp", "task.kv", ki, derived))
    if law.redundant and np.any(law.nkp):
        loops.append(_diag_loop(names, posture, "task.nullspace_kp", "task.nullspace_kv", None,
                                derived))
    return loops
