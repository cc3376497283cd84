"""The seed's pendulum, m l² θ̈ + m g l sin θ = τ: each model-based law equals its closed form."""

from __future__ import annotations

import numpy as np
import pytest

from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.model import GRAVITY, Mismatch

M_BOB, L = 1.0, 1.0  # config/pendulum.urdf


def inertia():
    return M_BOB * L**2


def gravity(theta):
    return M_BOB * GRAVITY * L * np.sin(theta)


CASES = [(0.3, -0.4, 0.1, 0.5, -2.0), (2.5, 1.0, 3.0, -1.5, 0.7), (-1.2, 0.2, -1.0, 0.0, 4.0)]


@pytest.mark.parametrize(("q", "v", "qd", "vd", "ad"), CASES)
def test_model_terms(pendulum, q, v, qd, vd, ad):
    assert pendulum.mass_matrix(np.array([q]))[0, 0] == pytest.approx(inertia(), abs=1e-12)
    assert pendulum.gravity(np.array([q]))[0] == pytest.approx(gravity(q), abs=1e-12)
    assert pendulum.coriolis_matrix(np.array([q]), np.array([v]))[0, 0] == pytest.approx(0.0)


@pytest.mark.parametrize(("q", "v", "qd", "vd", "ad"), CASES)
def test_each_model_based_law_is_the_closed_form(pendulum, q, v, qd, vd, ad):
    kp, kv, ki, dt = 49.0, 14.0, 30.0, 0.01
    g = make_gains(1, kp=kp, kv=kv, ki=ki)
    e, ed = qd - q, vd - v
    y = ad + kv * ed + kp * e
    expected = {
        "pd": kp * e + kv * ed,
        "pid": kp * e + kv * ed + ki * e * dt,
        "pd_gravity": kp * e + kv * ed + gravity(q),
        "pd_feedforward": kp * e + kv * ed + inertia() * ad + gravity(qd),
        "pd_plus": kp * e + kv * ed + inertia() * ad + gravity(q),
        "inverse_dynamics": inertia() * y + gravity(q),
        "pid_inverse_dynamics": inertia() * (y + ki * e * dt) + gravity(q),
    }
    args = [np.array([x]) for x in (q, v, qd, vd, ad)]
    for name, tau in expected.items():
        law = make_law(name, pendulum, g)
        assert law.torque(*args, dt)[0] == pytest.approx(tau, abs=1e-10), name


def test_approximate_inverse_dynamics_closed_form(pendulum):
    """M̂ = s m l², ĥ = s m g l sin θ for a mass scale s (no Coriolis on one joint)."""
    s = 0.7
    law = make_law("approximate_inverse_dynamics", pendulum, make_gains(1, kp=25, kv=10),
                   mismatch=Mismatch(mass_scale=s))
    q, v, qd, vd, ad = 0.4, 0.1, 0.9, -0.2, 1.5
    y = ad + 10 * (vd - v) + 25 * (qd - q)
    tau = law.torque(*(np.array([x]) for x in (q, v, qd, vd, ad)), 0.001)[0]
    assert tau == pytest.approx(s * (inertia() * y + gravity(q)), abs=1e-10)


def test_natural_frequency_gives_critical_damping(pendulum):
    g = make_gains(1, natural_frequency=7.0)
    assert g.kp[0] == pytest.approx(49.0) and g.kv[0] == pytest.approx(14.0)
