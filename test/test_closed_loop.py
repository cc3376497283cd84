"""The seed's claims for the eight joint-space laws, in closed loop with pybullet at 1 kHz (iiwa).

Each test asserts the physics the seed states (an equilibrium condition, a closed-form error,
a Lyapunov function, a convergence order), not numbers copied from an earlier run.
"""

from __future__ import annotations

import numpy as np
import pytest

from motion_control.core.gains import make_gains
from motion_control.core.model import Mismatch
from motion_control.core.trajectory import Point, Reference
from sim_bridge import closed_loop
from sim_bridge.closed_loop import constant, inertia_scaled_gains, sinusoid

from conftest import IIWA_Q0

AMPLITUDE = np.array([0.3, 0.2, 0.3, 0.25, 0.4, 0.4, 0.5])
MOVING = sinusoid(IIWA_Q0, AMPLITUDE, 0.5)  # 0.5 Hz, up to 0.5 rad: a brisk, smooth motion


def simulate(iiwa, name, reference, duration, q=IIWA_Q0, **kw):
    return closed_loop.simulate(iiwa, name, reference, duration, q, **kw)


def joint_pd_gains(iiwa, omega, **kw):
    return inertia_scaled_gains(iiwa, IIWA_Q0, omega, **kw)


# ----------------------------------------------------------------------------- pd, pid
def test_pd_leaves_the_gravity_error_which_shrinks_as_kp_grows(iiwa):
    finals = []
    for omega in (20.0, 40.0):
        g = joint_pd_gains(iiwa, omega)
        r = simulate(iiwa, "pd", constant(IIWA_Q0), 3.0, gains=g)
        e, q = r.e[-1], r.q[-1]
        assert np.abs(r.v[-1]).max() < 1e-4  # at rest
        # the equilibrium of M q̈ + g(q) = K_p e: K_p e = g(q) at the final q
        np.testing.assert_allclose(g.kp * e, iiwa.gravity(q), atol=1e-3)
        assert np.abs(e).max() > 0.01  # a real, visible gravity error
        finals.append(np.abs(e).max())
    # K_p four times larger: the error is about four times smaller
    assert finals[1] < 0.3 * finals[0]


def test_pid_removes_the_gravity_error(iiwa):
    omega = 20.0
    m = np.diag(iiwa.mass_matrix(IIWA_Q0))
    pd = simulate(iiwa, "pd", constant(IIWA_Q0), 5.0, gains=joint_pd_gains(iiwa, omega))
    pid = simulate(iiwa, "pid", constant(IIWA_Q0), 5.0,
                   gains=joint_pd_gains(iiwa, omega, ki=0.3 * omega**3 * m))
    assert np.abs(pd.e[-1]).max() > 0.01
    assert np.abs(pid.e[-1]).max() < 1e-6
    assert np.abs(pid.e).max() < 0.1  # and bounded on the way


# ----------------------------------------------------------------------------- pd_gravity
def test_pd_gravity_regulates_exactly(iiwa):
    r = simulate(iiwa, "pd_gravity", constant(IIWA_Q0), 3.0, q=IIWA_Q0 + 0.1,
                 gains=joint_pd_gains(iiwa, 20.0))
    assert np.abs(r.e[0]).max() == pytest.approx(0.1)
    assert np.abs(r.e[-1]).max() < 1e-8 and np.abs(r.v[-1]).max() < 1e-7


def test_pd_gravity_tracking_error_is_bounded_not_zero(iiwa):
    r = simulate(iiwa, "pd_gravity", MOVING, 4.0, gains=joint_pd_gains(iiwa, 20.0))
    last = np.abs(r.e[-2000:]).max()  # the last full period
    assert 1e-3 < last < 0.1


# ----------------------------------------------------------------------------- pd_ff, pd+
@pytest.mark.parametrize("name", ["pd_feedforward", "pd_plus"])
def test_asymptotic_tracking(iiwa, name):
    """e → 0 on a moving reference. In discrete time the residual is the integrator's O(dt)
    floor: halving dt halves it, which is what continuous-time asymptotic tracking means here."""
    g = joint_pd_gains(iiwa, 20.0)
    residual = {}
    for dt in (1e-3, 5e-4):
        r = simulate(iiwa, name, MOVING, 4.0, q=IIWA_Q0 + 0.05, dt=dt, gains=g)
        residual[dt] = np.abs(r.e[-int(1 / dt):]).max()
    bounded = simulate(iiwa, "pd_gravity", MOVING, 4.0, q=IIWA_Q0 + 0.05, gains=g)
    assert residual[1e-3] < 0.05 * np.abs(bounded.e[-1000:]).max()
    assert residual[5e-4] == pytest.approx(residual[1e-3] / 2, rel=0.1)


def test_pd_plus_lyapunov_function_never_increases(iiwa):
    """V = ½ ėᵀM(q)ė + ½ eᵀK_p e has V̇ = −ėᵀK_v ė ≤ 0 (uses Ṁ − 2C skew)."""
    g = joint_pd_gains(iiwa, 20.0)
    r = simulate(iiwa, "pd_plus", MOVING, 3.0, q=IIWA_Q0 + 0.05, v=np.full(7, 0.2), gains=g)
    V = np.array([0.5 * ed @ iiwa.mass_matrix(q) @ ed + 0.5 * e @ (g.kp * e)
                  for e, ed, q in zip(r.e, r.e_dot, r.q, strict=True)])
    # Per step V may rise only by discretisation (ZOH torque, semi-implicit Euler): O(dt²).
    assert np.diff(V).max() < 1e-6 * V[0]
    assert V[-1] < 1e-4 * V[0]


# ----------------------------------------------------------------------------- inverse dynamics
def test_inverse_dynamics_error_follows_the_analytic_solution(iiwa):
    """ë + K_v ė + K_p e = 0 with ζ = 1: e(t) = (e₀ + (ė₀ + ω e₀) t) e^{−ωt}, per joint.

    Against the continuous solution the sim differs by the 1 ms zero-order hold and the
    semi-implicit Euler step, an O(ω dt) = 1 % effect: 2 % of |e₀| is asserted. Against the
    exact discrete recursion of that scheme (v += dt y; q += dt v) the sim must agree to
    rounding, which shows the plant is the model and the law is exact.
    """
    omega, dt = 10.0, 0.001
    e0 = np.array([0.1, -0.08, 0.1, 0.12, -0.1, 0.1, 0.15])
    ed0 = np.array([0.0, 0.2, -0.1, 0.0, 0.3, 0.0, -0.2])
    q_d0, v_d0, _ = MOVING(0.0)
    g = make_gains(7, natural_frequency=omega)
    r = simulate(iiwa, "inverse_dynamics", MOVING, 2.0, q=q_d0 - e0, v=v_d0 - ed0, gains=g)
    t = r.t[:, None]
    analytic = (e0 + (ed0 + omega * e0) * t) * np.exp(-omega * t)
    assert np.abs(r.e - analytic).max() < 0.02 * np.abs(e0).max()
    q, v = q_d0 - e0, v_d0 - ed0
    for k, tk in enumerate(r.t):
        qd, vd, ad = MOVING(tk)
        assert np.abs((qd - q) - r.e[k]).max() < 1e-12
        y = ad + g.kv * (vd - v) + g.kp * (qd - q)
        v = v + dt * y
        q = q + dt * v


def test_approximate_inverse_dynamics_with_unknown_payload(iiwa):
    """A 1 kg payload on the last link (itself 0.3 kg) the model lacks, and M̂ = 0.8 M with
    Coriolis dropped: the error is bounded and shrinks as the gains grow (~1/ω²)."""
    mismatch = Mismatch(mass_scale=0.8, drop_coriolis=True)
    errors = []
    for omega in (10.0, 20.0, 40.0):
        r = simulate(iiwa, "approximate_inverse_dynamics", MOVING, 4.0,
                     gains=make_gains(7, natural_frequency=omega), mismatch=mismatch,
                     payload_mass=1.0, payload_link="lbr_iiwa_link_7")
        errors.append(np.abs(r.e[-2000:]).max())
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 0.25 * errors[0] and errors[2] < 0.2 * AMPLITUDE.max()


def test_pid_inverse_dynamics_rejects_a_constant_disturbance(iiwa):
    """Under τ_dist, inverse dynamics settles at e = −K_p⁻¹ M(q)⁻¹ τ_dist (from q̈ = y + M⁻¹τ_d);
    the integrator drives that error to zero."""
    tau_d = np.array([2.0, 2.0, 1.0, 1.0, 0.1, 0.1, 0.01])
    g_id = make_gains(7, natural_frequency=10.0)
    r = simulate(iiwa, "inverse_dynamics", constant(IIWA_Q0), 5.0, gains=g_id, disturbance=tau_d)
    q_end = r.q[-1]
    expected = -np.linalg.solve(iiwa.mass_matrix(q_end), tau_d) / g_id.kp
    np.testing.assert_allclose(r.e[-1], expected, atol=1e-5)
    assert np.abs(r.e[-1]).max() > 0.05
    g_pid = make_gains(7, natural_frequency=10.0, ki=300.0)  # K_i = 300 < K_p K_v = 2000
    r = simulate(iiwa, "pid_inverse_dynamics", constant(IIWA_Q0), 5.0, gains=g_pid,
                 disturbance=tau_d)
    assert np.abs(r.e[-1]).max() < 1e-5


def test_inverse_dynamics_follows_a_sampled_joint_trajectory(iiwa):
    """A positions-only trajectory through the Reference: the arm ends at the last point."""
    names = iiwa.joint_names
    ref = Reference(names, IIWA_Q0)
    goal = IIWA_Q0 + np.array([0.4, -0.3, 0.2, 0.3, -0.5, 0.4, 0.6])
    ref.start(names, [Point((IIWA_Q0 + goal) / 2 + 0.1, (), (), 1.0), Point(goal, (), (), 2.0)],
              0.0, 0.0)
    r = simulate(iiwa, "inverse_dynamics", ref.sample, 3.0,
                 gains=make_gains(7, natural_frequency=20.0))
    np.testing.assert_allclose(r.q[-1], goal, atol=1e-6)
    assert np.abs(r.e).max() < 0.01
