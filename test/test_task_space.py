"""Orientation errors agree to first order and differ as the seed says for large errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from motion_control.core.task_space import (
    damped_pinv,
    error_axis_angle,
    error_euler_zyx,
    error_quaternion,
    euler_zyx,
    euler_zyx_rate_matrix,
    rotation_zyx,
)

RNG = np.random.default_rng(11)


def random_rotation() -> np.ndarray:
    return pin.exp3(RNG.normal(size=3))


def test_euler_zyx_round_trip_and_rate_matrix():
    for _ in range(20):
        phi = np.array([RNG.uniform(-3, 3), RNG.uniform(-1.4, 1.4), RNG.uniform(-3, 3)])
        np.testing.assert_allclose(euler_zyx(rotation_zyx(phi)), phi, atol=1e-12)
        phidot = RNG.normal(size=3)
        h = 1e-6
        R0, R1 = rotation_zyx(phi - h * phidot), rotation_zyx(phi + h * phidot)
        omega = pin.log3(R1 @ R0.T) / (2 * h)  # base-frame angular velocity
        np.testing.assert_allclose(euler_zyx_rate_matrix(phi) @ phidot, omega, atol=1e-7)


@pytest.mark.parametrize("frame", ["ee", "base"])
def test_small_errors_agree_to_first_order(frame):
    for _ in range(20):
        R = random_rotation()
        delta = RNG.normal(size=3) * 1e-4  # a small rotation in the EE frame
        R_d = R @ pin.exp3(delta)
        expected = delta if frame == "ee" else R @ delta
        np.testing.assert_allclose(error_axis_angle(R, R_d, frame), expected, atol=1e-15)
        np.testing.assert_allclose(2 * error_quaternion(R, R_d, frame), expected, atol=1e-11)
        # Euler method 2 is in EE-frame coordinates, to first order
        if frame == "ee":
            np.testing.assert_allclose(error_euler_zyx(R, R_d, 2)[::-1], delta, atol=1e-7)


def test_large_errors_differ_as_the_seed_says():
    axis = np.array([0.0, 0.0, 1.0])
    R = np.eye(3)
    for theta in (2.0, 3.0):
        R_d = pin.AngleAxis(theta, axis).matrix()
        assert np.linalg.norm(error_axis_angle(R, R_d)) == pytest.approx(theta)  # grows as θ
        assert np.linalg.norm(error_quaternion(R, R_d)) == pytest.approx(np.sin(theta / 2))
    # the quaternion error saturates: nearly the same at 2.9 rad as at 3.1 rad
    q29 = np.linalg.norm(error_quaternion(R, pin.AngleAxis(2.9, axis).matrix()))
    q31 = np.linalg.norm(error_quaternion(R, pin.AngleAxis(3.1, axis).matrix()))
    assert abs(q31 - q29) < 0.01
    # Euler method 1 on angles that wrap: yaw from 3.0 to −3.0 is 0.28 rad, not 6
    Ra, Rb = rotation_zyx(np.array([3.0, 0.1, 0.2])), rotation_zyx(np.array([-3.0, 0.1, 0.2]))
    assert abs(error_euler_zyx(Ra, Rb, 1)[0]) == pytest.approx(2 * np.pi - 6.0)


def test_quaternion_error_points_the_short_way_for_every_rotation():
    """q and −q are the same rotation; the error must use w ≥ 0 so that it points along the
    shortest rotation, log(Rᵀ R_d), even near π where the quaternion can come out with w < 0."""
    for _ in range(500):
        R = random_rotation()
        axis = RNG.normal(size=3)
        axis /= np.linalg.norm(axis)
        R_d = R @ pin.exp3(axis * RNG.uniform(2.5, 3.1))
        e_q, e_log = error_quaternion(R, R_d), error_axis_angle(R, R_d)
        assert e_q @ e_log > 0
        np.testing.assert_allclose(e_q / np.linalg.norm(e_q), e_log / np.linalg.norm(e_log),
                                   atol=1e-9)


def test_quaternion_error_takes_the_shorter_hemisphere():
    axis = np.array([1.0, 0.0, 0.0])
    R = np.eye(3)
    near = error_quaternion(R, pin.AngleAxis(-0.2, axis).matrix())
    far = error_quaternion(R, pin.AngleAxis(2 * np.pi - 0.2, axis).matrix())  # same rotation
    np.testing.assert_allclose(far, near, atol=1e-12)
    assert near[0] < 0  # points the short way (−0.2 rad about x)


def test_damped_pinv_is_bounded_near_a_singularity():
    J = np.array([[1.0, 0.0, 0.0], [0.0, 1e-9, 0.0]])  # nearly rank 1
    full = RNG.normal(size=(2, 3))
    np.testing.assert_allclose(full @ damped_pinv(full, 0.0), np.eye(2), atol=1e-12)
    assert np.abs(damped_pinv(J, 0.05)).max() < 1 / (2 * 0.05) + 1e-9  # ≤ 1/(2λ)
    assert np.abs(damped_pinv(J, 0.0)).max() > 1e8  # the undamped one blows up
