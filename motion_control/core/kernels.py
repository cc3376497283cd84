"""The per-step arithmetic of the control loop, compiled with numba: the only implementation.

Every step's check (the effort clamp, the saturation, finiteness and the guard's speed test:
``clamp_check``), inverse dynamics' acceleration (``joint_acceleration``), and the task laws'
glue. In NumPy a step of ``inverse_dynamics`` was ~3.7 µs of small-array operations and
checks around a 1.1 µs RNEA; here it is two compiled calls (~1.2 µs together). A task law's
step is a few Pinocchio calls (kinematics, Jacobian, RNEA, M or M⁻¹) and, between them,
about sixty small-array operations (orientation error, gains, damped solve, null-space
posture). In NumPy each of those costs a fixed ~0.3 µs, so that glue was 5 to 8 times the
Pinocchio calls. Here it is one compiled call per step (bench/bench_laws.py).

Vectors are float64 arrays: rotations R (3, 3), positions p (3,), 6-D twists [linear; angular],
Jacobians J (6, n). Orientation representations are chosen by an integer ``code`` (the
OrientationRep's, motion_control.core.orientation): the formulas are in that module's
docstrings and in each function's here.

Compiled at the first call of any of them, when numba is imported: the controller node does it
at start (motion_control.core.warm.load), so does any process that steps a law; the sim and
the bag tools never load numba. Cached on disk
beside this file (numba ``cache=True``); the environment script compiles them once at set-up
(``python -m motion_control.core.warm``): a cold compile of all of them takes 11–18 s here,
loading them from the cache ~0.4 s (README, "Benchmarks"). Linear algebra is written out:
numba's own needs SciPy's LAPACK, and at these sizes loops are as fast.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

EULER1, EULER2, AXIS_EE, AXIS_BASE, QUAT_EE, QUAT_BASE = range(6)
_TAYLOR3 = np.finfo(float).eps ** (1.0 / 3.0)  # where θ/sin θ is 1 to rounding

_SOURCES: dict[str, Callable] = {}  # every kernel's Python source function, by name
_compiled = False


class _Kernel:
    """A kernel before numba is loaded: its first call compiles (or loads from the cache) every
    kernel, replacing these placeholders in this module by numba's dispatchers, and calls it.
    Processes that never step a law never import numba (0.2–0.4 s and ~60 MB)."""

    def __init__(self, f: Callable) -> None:
        self.__name__, self.__doc__, self.__wrapped__ = f.__name__, f.__doc__, f

    def __repr__(self) -> str:
        return f"<kernel {self.__name__} (not compiled yet)>"

    def __call__(self, *args):
        compile_all()
        return globals()[self.__name__](*args)


_SIGNATURES: dict[str, str] = {}  # kernels compiled for one signature (any array layout)


def jit(f: Callable) -> _Kernel:
    """Declare ``f`` a kernel (compiled by ``compile_all`` for the types of its calls)."""
    _SOURCES[f.__name__] = f
    return _Kernel(f)


def jit_signature(signature: str) -> Callable[[Callable], _Kernel]:
    """Declare a kernel compiled for ``signature`` only, its arrays in any layout (``f8[:]``):
    whatever arrays a caller passes, the call never compiles a new specialization."""
    def declare(f: Callable) -> _Kernel:
        _SIGNATURES[f.__name__] = signature
        return jit(f)
    return declare


def compile_all() -> None:
    """Import numba and make every kernel a compiled function (cached on disk beside this
    file). error_model="numpy": 1/0 is inf, as in NumPy (the control loop refuses a
    non-finite torque)."""
    global _compiled
    if _compiled:
        return
    from numba import njit

    g = globals()
    for name, f in _SOURCES.items():
        options = dict(cache=True, nogil=True, error_model="numpy")
        if name in _SIGNATURES:
            g[name] = njit(_SIGNATURES[name], **options)(f)
        else:
            g[name] = njit(**options)(f)
    _compiled = True


def compiled(name: str) -> Callable:
    """The compiled kernel ``name`` (compiling every kernel first if needed): bind it once, and
    each call skips this module's attribute lookup and the placeholder."""
    compile_all()
    return globals()[name]


# ---------------------------------------------------------------- the joint step
@jit_signature("void(f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:])")
def joint_acceleration(q, v, q_d, v_d, a_d, kp, kv, out):
    """out = q̈_d + K_v (q̇_d − q̇) + K_p (q_d − q) (n,), K_p and K_v diagonal (n,): the
    acceleration y of inverse dynamics (NumPy's order of operations, so the same bits)."""
    for i in range(q.shape[0]):
        out[i] = a_d[i] + kv[i] * (v_d[i] - v[i]) + kp[i] * (q_d[i] - q[i])


CLAMPED, NOT_FINITE, FAST = 1, 2, 4  # clamp_check's result bits


@jit_signature("i8(f8[:], f8[:], f8[:], f8, f8[:])")
def clamp_check(tau, v, limit, v_free, out):
    """out = clamp(τ, −τ_max, τ_max) (n,) for τ_max = ``limit`` (n,, inf: none); the result's
    bits: CLAMPED some |τ_i| > τ_max,i; NOT_FINITE some τ_i is NaN or ±inf (out is then not
    written through); FAST some |q̇_i| > v_free (the guard checks the joints' own limits)."""
    code = 0
    for i in range(tau.shape[0]):
        t = tau[i]
        if not math.isfinite(t):
            return NOT_FINITE
        u = limit[i]
        if t > u:
            t = u
            code |= CLAMPED
        elif t < -u:
            t = -u
            code |= CLAMPED
        out[i] = t
        s = v[i]
        if s > v_free or s < -v_free:
            code |= FAST
    return code


# ---------------------------------------------------------------- small linear algebra
@jit
def matvec(A, x):
    """A x (m,) for A (m, n), x (n,)."""
    m, n = A.shape
    out = np.zeros(m)
    for i in range(m):
        t = 0.0
        for j in range(n):
            t += A[i, j] * x[j]
        out[i] = t
    return out


@jit
def tmatvec(A, x):
    """Aᵀ x (n,) for A (m, n), x (m,)."""
    m, n = A.shape
    out = np.zeros(n)
    for i in range(m):
        xi = x[i]
        for j in range(n):
            out[j] += A[i, j] * xi
    return out


@jit
def a_at(A):
    """A Aᵀ (m, m) for A (m, n)."""
    m, n = A.shape
    out = np.empty((m, m))
    for i in range(m):
        for k in range(i, m):
            t = 0.0
            for j in range(n):
                t += A[i, j] * A[k, j]
            out[i, k] = t
            out[k, i] = t
    return out


@jit
def a_b_at(A, B):
    """A B Aᵀ (m, m) for A (m, n), B (n, n)."""
    m, n = A.shape
    AB = np.zeros((m, n))
    for i in range(m):
        for k in range(n):
            a = A[i, k]
            for j in range(n):
                AB[i, j] += a * B[k, j]
    out = np.empty((m, m))
    for i in range(m):
        for k in range(m):
            t = 0.0
            for j in range(n):
                t += AB[i, j] * A[k, j]
            out[i, k] = t
    return out


@jit
def cholesky(A, shift):
    """(L, ok): A + shift I = L Lᵀ, L lower triangular (m, m); ok False when A + shift I is
    not positive definite to rounding (L is then incomplete)."""
    m = A.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        s = A[j, j] + shift
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return L, False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return L, True


@jit
def cholesky_solve(L, b):
    """x = (L Lᵀ)⁻¹ b (m,)."""
    m = L.shape[0]
    x = b.copy()
    for i in range(m):
        t = x[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]
    for i in range(m - 1, -1, -1):
        t = x[i]
        for k in range(i + 1, m):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]
    return x


@jit
def manipulability_damping(w, threshold, damping):
    """λ² = λ_max² (1 − w/w₀)² below the manipulability threshold w₀, else 0 (Nakamura and
    Hanafusa's rule): the exact inverse away from singularities, bounded near them."""
    if w >= threshold:
        return 0.0
    return damping * damping * (1.0 - w / threshold) ** 2


@jit
def manipulability(A):
    """(w, L, ok): w = sqrt(det A) for A = J Jᵀ (m, m) (Yoshikawa's manipulability) as the
    product of the Cholesky diagonal, 0 when A is singular to rounding; L, ok as ``cholesky``."""
    L, ok = cholesky(A, 0.0)
    w = 0.0
    if ok:
        w = 1.0
        for i in range(A.shape[0]):
            w *= L[i, i]
    return w, L, ok


@jit
def damped_solve(A, b, threshold, damping):
    """(x, w, λ²): x = (A + λ² I)⁻¹ b (m,) for A = J Jᵀ (m, m) positive semi-definite, with
    w from ``manipulability`` and λ² from ``manipulability_damping``."""
    w, L, _ = manipulability(A)
    lam2 = manipulability_damping(w, threshold, damping)
    if lam2 > 0.0:
        L, _ = cholesky(A, lam2)
    return cholesky_solve(L, b), w, lam2


# ---------------------------------------------------------------- rotations
@jit
def cross(a, b):
    """a × b (3,)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@jit
def motion_cross(V, W):
    """ad_V W = [ω × u + v × η; ω × η] (6,) for twists V = [v; ω], W = [u; η] (Pinocchio's
    Motion.cross)."""
    v0, v1, v2, w0, w1, w2 = V[0], V[1], V[2], V[3], V[4], V[5]
    u0, u1, u2, n0, n1, n2 = W[0], W[1], W[2], W[3], W[4], W[5]
    return np.array([w1 * u2 - w2 * u1 + v1 * n2 - v2 * n1,
                     w2 * u0 - w0 * u2 + v2 * n0 - v0 * n2,
                     w0 * u1 - w1 * u0 + v0 * n1 - v1 * n0,
                     w1 * n2 - w2 * n1, w2 * n0 - w0 * n2, w0 * n1 - w1 * n0])


@jit
def rt_mul(R, S):
    """Rᵀ S (3, 3)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = R[0, i] * S[0, j] + R[1, i] * S[1, j] + R[2, i] * S[2, j]
    return out


@jit
def log3_theta(R):
    """(log(R) = θ ω̂ (3,), θ ∈ [0, π]) as Pinocchio's log3 computes them: θ/(2 sin θ) vee(R − Rᵀ),
    and within 0.01 of π the diagonal form θ² (R_ii + c)/(1 + c), c = −cos θ, signed as vee."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr >= 3.0:
        tr, theta = 3.0, 0.0
    elif tr <= -1.0:
        tr, theta = -1.0, math.pi
    else:
        theta = math.acos((tr - 1.0) / 2.0)
    out = np.empty(3)
    if theta >= math.pi - 1e-2:
        c = -(tr - 1.0) / 2.0
        beta = theta * theta / (1.0 + c)
        signs = (R[2, 1] > R[1, 2], R[0, 2] > R[2, 0], R[1, 0] > R[0, 1])
        for i in range(3):
            t = (R[i, i] + c) * beta
            out[i] = (1.0 if signs[i] else -1.0) * (math.sqrt(t) if t > 0.0 else 0.0)
        return out, theta
    f = (theta / math.sin(theta) if theta > _TAYLOR3 else 1.0) / 2.0
    out[0] = f * (R[2, 1] - R[1, 2])
    out[1] = f * (R[0, 2] - R[2, 0])
    out[2] = f * (R[1, 0] - R[0, 1])
    return out, theta


@jit
def log3(R):
    """log(R) = θ ω̂ (3,) (``log3_theta``)."""
    return log3_theta(R)[0]


@jit
def quaternion_vector(R):
    """sin(θ/2) ω̂ (3,), the vector part of the unit quaternion of R on the hemisphere w ≥ 0
    (Eigen's conversion: from the trace, else from the largest diagonal entry)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    xyz = np.empty(3)
    if t > 0.0:
        s = math.sqrt(t + 1.0)
        w = 0.5 * s
        s = 0.5 / s
        xyz[0] = (R[2, 1] - R[1, 2]) * s
        xyz[1] = (R[0, 2] - R[2, 0]) * s
        xyz[2] = (R[1, 0] - R[0, 1]) * s
    else:
        i = 0
        if R[1, 1] > R[0, 0]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        s = math.sqrt(R[i, i] - R[j, j] - R[k, k] + 1.0)
        xyz[i] = 0.5 * s
        s = 0.5 / s
        w = (R[k, j] - R[j, k]) * s
        xyz[j] = (R[j, i] + R[i, j]) * s
        xyz[k] = (R[k, i] + R[i, k]) * s
    if w < 0.0:  # q and −q are one rotation: the shorter way round
        return -xyz
    return xyz


@jit
def euler_zyx(R):
    """φ = (ψ, θ, ϕ) (3,) with R = R_z(ψ) R_y(θ) R_x(ϕ); singular at θ = ±π/2."""
    return np.array([math.atan2(R[1, 0], R[0, 0]),
                     math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2])),
                     math.atan2(R[2, 1], R[2, 2])])


@jit
def euler_zyx_rate_matrix(phi):
    """E(φ) (3, 3) with ω = E(φ) φ̇, ω the angular velocity in the base frame."""
    cp, sp = math.cos(phi[0]), math.sin(phi[0])
    ct, st = math.cos(phi[1]), math.sin(phi[1])
    return np.array([[0.0, -sp, cp * ct],
                     [0.0, cp, sp * ct],
                     [1.0, 0.0, -st]])


@jit
def euler_zyx_rate_matrix_inverse(phi):
    """E(φ)⁻¹ (3, 3) = [[tθ cψ, tθ sψ, 1], [−sψ, cψ, 0], [cψ/cθ, sψ/cθ, 0]] (φ̇ = E⁻¹ ω);
    singular at cos θ = 0."""
    cp, sp = math.cos(phi[0]), math.sin(phi[0])
    ct, st = math.cos(phi[1]), math.sin(phi[1])
    return np.array([[st / ct * cp, st / ct * sp, 1.0],
                     [-sp, cp, 0.0],
                     [cp / ct, sp / ct, 0.0]])


@jit
def euler_zyx_rates(phi, omega):
    """φ̇ = E(φ)⁻¹ ω (3,): ψ̇ = ω_z + tanθ (cψ ω_x + sψ ω_y), θ̇ = −sψ ω_x + cψ ω_y,
    ϕ̇ = (cψ ω_x + sψ ω_y) / cosθ. Singular at cosθ = 0 (the representation singularity)."""
    cp, sp = math.cos(phi[0]), math.sin(phi[0])
    u = (cp * omega[0] + sp * omega[1]) / math.cos(phi[1])
    return np.array([omega[2] + math.sin(phi[1]) * u, -sp * omega[0] + cp * omega[1], u])


@jit
def euler_zyx_rate_matrix_dot(phi, phidot, x):
    """Ė(φ, φ̇) x (3,) = (ψ̇ ∂E/∂ψ + θ̇ ∂E/∂θ) x, the time derivative of E applied to x."""
    cp, sp = math.cos(phi[0]), math.sin(phi[0])
    ct, st = math.cos(phi[1]), math.sin(phi[1])
    dpsi, dtheta, x1, x2 = phidot[0], phidot[1], x[1], x[2]
    return np.array([dpsi * (-cp * x1 - sp * ct * x2) - dtheta * cp * st * x2,
                     dpsi * (-sp * x1 + cp * ct * x2) - dtheta * sp * st * x2,
                     -dtheta * ct * x2])


@jit
def wrap_angle(a):
    """Angles (3,) wrapped to (−π, π]."""
    out = np.empty(3)
    for i in range(3):
        out[i] = -((-a[i] + math.pi) % (2.0 * math.pi) - math.pi)
    return out


# ---------------------------------------------------------------- orientation errors
@jit
def orientation_error(code, R, w, R_d, w_d, dw_d, kp, kv):
    """(e_R, ė_R, ω̇*) (3,) each for the representation ``code``, from the measured (R, ω) and
    desired (R_d, ω_d, ω̇_d) orientation (base frame), kp, kv (3,). The formulas are the
    representations' docstrings in motion_control.core.orientation."""
    if code == EULER1:
        phi, phi_d = euler_zyx(R), euler_zyx(R_d)
        dphi, dphi_d = euler_zyx_rates(phi, w), euler_zyx_rates(phi_d, w_d)
        ddphi_d = euler_zyx_rates(phi_d, dw_d - euler_zyx_rate_matrix_dot(phi_d, dphi_d, dphi_d))
        e = wrap_angle(phi_d - phi)
        de = dphi_d - dphi
        dw = matvec(euler_zyx_rate_matrix(phi), ddphi_d + kv * de + kp * e)
        dw += euler_zyx_rate_matrix_dot(phi, dphi, dphi)
        return e, de, dw
    if code == EULER2:
        e = euler_zyx(rt_mul(R, R_d))
        de = euler_zyx_rates(e, tmatvec(R, w_d - w))
        inner = matvec(euler_zyx_rate_matrix(e), kv * de + kp * e)
        inner -= euler_zyx_rate_matrix_dot(e, de, de)
        dw = dw_d - cross(w, w_d)
        dw += matvec(R, inner)
        return e, de, dw
    R_e = rt_mul(R, R_d)
    v = log3(R_e) if code in (AXIS_EE, AXIS_BASE) else quaternion_vector(R_e)
    if code in (AXIS_BASE, QUAT_BASE):
        # e = R v, ė = ω_d − ω, B = I: ω̇* = ω̇_d + K_v ė + K_p e
        e = matvec(R, v)
        de = w_d - w
        return e, de, dw_d + kv * de + kp * e
    # e = v, ė = Rᵀ(ω_d − ω), B = Rᵀ: ω̇* = ω̇_d − ω × ω_d + R(K_v ė + K_p e)
    de = tmatvec(R, w_d - w)
    dw = dw_d - cross(w, w_d)
    dw += matvec(R, kv * de + kp * v)
    return v, de, dw


@jit
def rate_matrix(code, R, R_d):
    """B (3, 3) of the representation ``code``: ∂ė_R/∂(−ω), so J_a's rotational rows are
    B J_ω: E(φ)⁻¹, E(φ(RᵀR_d))⁻¹ Rᵀ, Rᵀ (EE-frame vectors) or I (base-frame ones)."""
    if code == EULER1:
        return euler_zyx_rate_matrix_inverse(euler_zyx(R))
    if code == EULER2:
        Einv = euler_zyx_rate_matrix_inverse(euler_zyx(rt_mul(R, R_d)))
        out = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                out[i, j] = Einv[i, 0] * R[j, 0] + Einv[i, 1] * R[j, 1] + Einv[i, 2] * R[j, 2]
        return out
    if code in (AXIS_EE, QUAT_EE):
        return R.T.copy()
    return np.eye(3)


@jit
def task_error(code, R, p, V, R_d, p_d, V_d, A_d, kp, kv):
    """The 6-D (e, ė, ẍ*) (6,) each: [e_p; e_R], [ė_p; ė_R], [p̈*; ω̇*] for poses (R, p),
    (R_d, p_d) and base-frame twists [ṗ; ω], accelerations [p̈; ω̇]; kp, kv (6,).
    e_p = p_d − p, ė_p = ṗ_d − ṗ, p̈* = p̈_d + K_v ė_p + K_p e_p."""
    e_R, de_R, a_R = orientation_error(code, R, V[3:], R_d, V_d[3:], A_d[3:], kp[3:], kv[3:])
    e, de, a = np.empty(6), np.empty(6), np.empty(6)
    for i in range(3):
        e[i] = p_d[i] - p[i]
        de[i] = V_d[i] - V[i]
        a[i] = A_d[i] + kv[i] * de[i] + kp[i] * e[i]
        e[3 + i], de[3 + i], a[3 + i] = e_R[i], de_R[i], a_R[i]
    return e, de, a


@jit
def posture_acceleration(q, v, posture, nkp, nkv):
    """q̈₀ = K_p,n (q₀ − q) − K_v,n q̇ (n,)."""
    return nkp * (posture - q) - nkv * v


# ---------------------------------------------------------------- the task laws' steps
# A law's constants travel in one array P (few arguments: numba's call costs per argument):
# P = [code, w₀, λ_max, K_p (6), K_v (6), K_p,n (n), K_v,n (n), q₀ (n)]; and its results in
# one array out = [e (6), ė (6), w, λ², τ or y (n), q̈₀ (n)] (TaskLaw views its parts).
def params(code: int, threshold: float, damping: float, kp, kv, nkp, nkv, posture) -> np.ndarray:
    """P (15 + 3n,) for the kernels below."""
    return np.concatenate(([float(code), threshold, damping], kp, kv, nkp, nkv, posture))


@jit
def _unpack(P, n):
    """(code, w₀, λ_max, K_p, K_v, K_p,n, K_v,n, q₀) from P (views)."""
    return (int(P[0]), P[1], P[2], P[3:9], P[9:15], P[15:15 + n], P[15 + n:15 + 2 * n],
            P[15 + 2 * n:15 + 3 * n])


@jit
def _store(out, e, de, w, lam2):
    out[:6] = e
    out[6:12] = de
    out[12] = w
    out[13] = lam2


@jit
def task_inverse_dynamics_acceleration(P, H, H_d, J, drift, q, v, V_d, A_d, out):
    """Task inverse dynamics' joint acceleration into out's y: y = J⁻¹(ẍ* − J̇q̇) for the pose
    H, H_d (4, 4 homogeneous), J (6, n) in LOCAL_WORLD_ALIGNED, drift = J̇q̇ (the classical
    acceleration at q̈ = 0); on a redundant arm y = q̈₀ + J⁺(ẍ* − J̇q̇ − J q̈₀). J⁻¹ and J⁺ are
    Jᵀ(J Jᵀ + λ² I)⁻¹."""
    n = q.shape[0]
    code, threshold, damping, kp, kv, nkp, nkv, posture = _unpack(P, n)
    e, de, b = task_error(code, H[:3, :3], H[:3, 3], matvec(J, v), H_d[:3, :3], H_d[:3, 3],
                          V_d, A_d, kp, kv)
    b -= drift
    qdd0 = np.zeros(n)
    if n > 6:
        qdd0 = posture_acceleration(q, v, posture, nkp, nkv)
        b -= matvec(J, qdd0)
    x, w, lam2 = damped_solve(a_at(J), b, threshold, damping)
    _store(out, e, de, w, lam2)
    out[14:14 + n] = tmatvec(J, x) + qdd0


@jit
def task_pd_gravity_torque(P, H, H_d, J, V, q, v, g, M, out):
    """Task PD + gravity's torque into out's τ: τ = J_aᵀ(K_p e − K_v ẋ) + g, computed as
    J_gᵀ [f_p; Bᵀ f_R] with f = K_p e + K_v ė (ė = −ẋ for a constant target); on a redundant
    arm τ += N M q̈₀, N = I − Jᵀ(J Jᵀ + λ²I)⁻¹ J. M (n, n) is used only then."""
    n = q.shape[0]
    code, threshold, damping, kp, kv, nkp, nkv, posture = _unpack(P, n)
    R, R_d = H[:3, :3], H_d[:3, :3]
    zero = np.zeros(6)
    e, de, _ = task_error(code, R, H[:3, 3], V, R_d, H_d[:3, 3], zero, zero, kp, kv)
    f = kp * e + kv * de
    B = rate_matrix(code, R, R_d)
    fR = f[3:].copy()
    for i in range(3):
        f[3 + i] = B[0, i] * fR[0] + B[1, i] * fR[1] + B[2, i] * fR[2]
    tau = tmatvec(J, f) + g
    if n > 6:
        tau0 = matvec(M, posture_acceleration(q, v, posture, nkp, nkv))
        x, w, lam2 = damped_solve(a_at(J), matvec(J, tau0), threshold, damping)
        tau += tau0 - tmatvec(J, x)
    else:
        lam2 = 0.0
        w, _, _ = manipulability(a_at(J))  # sqrt(det J Jᵀ) = |det J|
    _store(out, e, de, w, lam2)
    out[14:14 + n] = tau


@jit
def se3_inverse_dynamics_torque(P, Ad, X_e, J, drift, R_d, q, v, V_d, A_d, ki_term, Minv, out):
    """SE(3) inverse dynamics in the EE frame, into out's τ (Jᵀ Λ (y − J̇q̇ − J q̈₀)) and q̈₀
    (the law adds RNEA(q, q̇, q̈₀) = M q̈₀ + h):
    y = [Ad] 𝒱̇_d − ad_𝒱([Ad] 𝒱_d) + K_p X_e + K_v 𝒱_e + K_i ∫X_e, 𝒱_e = [Ad] 𝒱_d − 𝒱,
    𝒱 = J q̇ (body), Ad = [Ad_{T⁻¹T_d}] (6, 6), ki_term = K_i ∫X_e, drift = J̇q̇ (body, at
    q̈ = 0), Λ = (J M⁻¹ Jᵀ + λ² I)⁻¹ with λ² from the manipulability w = sqrt(det J Jᵀ);
    q̈₀ the null-space posture acceleration on a redundant arm, else 0."""
    n = q.shape[0]
    _, threshold, damping, kp, kv, nkp, nkv, posture = _unpack(P, n)
    V = matvec(J, v)
    Vd_b, dVd_b = body_twist(R_d, V_d, A_d)
    adv = matvec(Ad, Vd_b)
    V_e = adv - V
    y = matvec(Ad, dVd_b) - motion_cross(V, adv) + kp * X_e + kv * V_e + ki_term - drift
    qdd0 = np.zeros(n)
    if n > 6:
        qdd0 = posture_acceleration(q, v, posture, nkp, nkv)
        y -= matvec(J, qdd0)
    w, _, _ = manipulability(a_at(J))
    lam2 = manipulability_damping(w, threshold, damping)
    L, _ = cholesky(a_b_at(J, Minv), lam2)
    _store(out, X_e, V_e, w, lam2)
    out[14:14 + n] = tmatvec(J, cholesky_solve(L, y))
    out[14 + n:] = qdd0


@jit
def body_twist(R_d, V_d, A_d):
    """The desired body twist 𝒱_d = [R_dᵀ ṗ_d; R_dᵀ ω_d] and its derivative
    𝒱̇_d = [R_dᵀ p̈_d − ω_b × v_b; R_dᵀ ω̇_d] (6,) each, from base-frame [ṗ; ω], [p̈; ω̇]."""
    Vb, dVb = np.empty(6), np.empty(6)
    for k in range(2):
        for i in range(3):
            Vb[3 * k + i] = (R_d[0, i] * V_d[3 * k] + R_d[1, i] * V_d[3 * k + 1]
                             + R_d[2, i] * V_d[3 * k + 2])
            dVb[3 * k + i] = (R_d[0, i] * A_d[3 * k] + R_d[1, i] * A_d[3 * k + 1]
                              + R_d[2, i] * A_d[3 * k + 2])
    wxv = cross(Vb[3:], Vb[:3])
    for i in range(3):
        dVb[i] -= wxv[i]
    return Vb, dVb
