"""Gain refusals, the effort clamp and its count, and refusal of non-finite states."""

from __future__ import annotations

import numpy as np
import pytest

from motion_control.core.errors import GainError, StateError, UnknownLawError
from motion_control.core.gains import make_gains
from motion_control.core.laws import JOINT_LAWS, REGISTRY, make_law
from motion_control.core.loop import ControlLoop

from conftest import IIWA_Q0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kp": [1, 2, 3]}, r"kp has 3 values; give 1 or 7"),
        ({"kv": float("nan")}, "kv has a non-finite value"),
        ({"kp": [100, 100, 0, 100, 100, 100, 100]}, r"kp\[2\] = 0 is not positive"),
        ({"kv": -1}, r"kv\[0\] = -1 is not positive: K_v must be positive definite"),
        ({"ki": -5}, "ki.*negative"),
        ({"kp": "stiff"}, "kp must be a number or a list"),
        ({"natural_frequency": [10, -1, 10, 10, 10, 10, 10]}, r"natural_frequency\[1\]"),
        ({"natural_frequency": 10, "damping_ratio": 0}, r"damping_ratio\[0\] = 0"),
        ({"integral_limit": 0}, "integral_limit must be"),
    ],
)
def test_bad_gains_are_refused_with_the_reason(kwargs, message):
    with pytest.raises(GainError, match=message):
        make_gains(7, **kwargs)


def test_routh_hurwitz_is_enforced_for_pid_inverse_dynamics(iiwa):
    ok = make_gains(7, kp=100, kv=20, ki=1999)
    make_law("pid_inverse_dynamics", iiwa, ok)
    bad = make_gains(7, kp=100, kv=20, ki=[10, 10, 10, 2000, 10, 10, 10])
    with pytest.raises(GainError, match=r"K_i < K_p K_v.*joint 3: K_i = 2000 >= K_p K_v = 2000"):
        make_law("pid_inverse_dynamics", iiwa, bad)
    with pytest.raises(GainError, match="K_i of pid"):
        make_law("pid", iiwa, make_gains(7, ki=0))


def test_unknown_law_lists_the_valid_names(iiwa):
    with pytest.raises(UnknownLawError, match="unknown controller 'pdd'; choose one of .*pd_plus"):
        make_law("pdd", iiwa, make_gains(7))
    assert set(JOINT_LAWS) <= set(REGISTRY)


def loop_for(iiwa, name, **gains):
    return ControlLoop(make_law(name, iiwa, make_gains(7, ki=1.0, **gains)))


@pytest.mark.parametrize("name", JOINT_LAWS)
def test_every_law_clamps_to_the_urdf_limits_and_counts(iiwa, name):
    loop = loop_for(iiwa, name, kp=1e5, kv=10)
    z = np.zeros(7)
    tau = loop.step(IIWA_Q0, z, IIWA_Q0 + 1.0, z, z, 0.001)
    assert np.all(np.abs(tau) <= iiwa.effort_limit)
    assert np.sum(np.abs(tau) == iiwa.effort_limit) >= 3  # the big joints saturate
    assert loop.saturations == 1
    tau = loop.step(IIWA_Q0, z, IIWA_Q0, z, z, 0.001)
    assert np.all(np.abs(tau) < iiwa.effort_limit) and loop.saturations == 1
    loop.set_effort_limit(5.0)
    tau = loop.step(IIWA_Q0, z, IIWA_Q0 + 0.1, z, z, 0.001)
    assert np.abs(tau).max() == 5.0 and loop.saturations == 2


@pytest.mark.parametrize("name", JOINT_LAWS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state_is_an_error_not_a_nan_command(iiwa, name, bad):
    loop = loop_for(iiwa, name)
    z = np.zeros(7)
    q = IIWA_Q0.copy()
    q[3] = bad
    with pytest.raises(StateError, match="non-finite position at joint index 3"):
        loop.step(q, z, IIWA_Q0, z, z, 0.001)
    v = z.copy()
    v[5] = bad
    with pytest.raises(StateError, match="non-finite velocity at joint index 5"):
        loop.step(IIWA_Q0, v, IIWA_Q0, z, z, 0.001)
    with pytest.raises(StateError, match=r"expected \(7,\)"):
        loop.step(IIWA_Q0[:6], z[:6], IIWA_Q0, z, z, 0.001)
    # nothing was half-applied: the next good state gives a finite command, integrators clean
    tau = loop.step(IIWA_Q0, z, IIWA_Q0 + 0.01, z, z, 0.001)
    assert np.isfinite(tau).all() and loop.steps == 1
    if hasattr(loop.law, "integral"):
        np.testing.assert_allclose(loop.law.integral.value, 0.01 * 0.001)


def test_integral_is_clamped_and_reset_on_switch(iiwa):
    loop = ControlLoop(make_law("pid", iiwa, make_gains(7, kp=1, kv=1, ki=1, integral_limit=0.05)))
    z = np.zeros(7)
    for _ in range(1000):
        loop.step(IIWA_Q0, z, IIWA_Q0 + 1.0, z, z, 0.01)
    np.testing.assert_allclose(loop.law.integral.value, 0.05)
    loop.set_law(loop.law)
    np.testing.assert_array_equal(loop.law.integral.value, 0.0)
