"""SE(3) task trajectories: knots met exactly, twist and acceleration are the derivatives of
the sampled pose, geodesic rotation between poses at rest, bad points refused whole."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from motion_control.core.errors import TrajectoryError
from motion_control.core.task_trajectory import TaskPoint, TaskReference, TaskTrajectory

RNG = np.random.default_rng(5)


def quat(R: np.ndarray) -> list[float]:
    q = pin.Quaternion(R)
    return [q.x, q.y, q.z, q.w]


def pose(p, R) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def random_points(fields: str, count: int = 3) -> list[TaskPoint]:
    pts = []
    for i in range(count):
        R = pin.exp3(RNG.normal(size=3) * 0.8)
        pts.append(TaskPoint(RNG.normal(size=3) * 0.2, quat(R),
                             RNG.normal(size=6) * 0.3 if "v" in fields else (),
                             RNG.normal(size=6) * 0.5 if "a" in fields else (),
                             0.4 * (i + 1)))
    return pts


def sample(ref, t: float):
    """(T (4, 4), V, A) of a reference (its pose is a pin.SE3)."""
    T, V, A = ref.sample(t)
    return T.homogeneous, V, A


def twist_between(T0: np.ndarray, T1: np.ndarray, h: float) -> np.ndarray:
    """[ṗ; ω] (base frame) from two poses h apart."""
    return np.concatenate(((T1[:3, 3] - T0[:3, 3]) / h, pin.log3(T1[:3, :3] @ T0[:3, :3].T) / h))


@pytest.mark.parametrize("fields", ["p", "pv", "pva"])
def test_sampled_twist_and_acceleration_are_the_derivatives_of_the_pose(fields):
    start = (pose([0.3, 0.0, 0.5], pin.exp3(np.array([0.1, 0.2, 0.3]))),
             np.array([0.1, 0, 0, 0, 0.2, 0]), np.zeros(6))
    traj = TaskTrajectory(random_points(fields), 1.0, 1.0, start)
    h = 1e-5
    for t in np.linspace(1.01, traj.end_time - 0.01, 23):
        T, V, A = sample(traj, t)
        Tm, Vm, _ = sample(traj, t - h)
        Tp, Vp, _ = sample(traj, t + h)
        np.testing.assert_allclose(V, twist_between(Tm, Tp, 2 * h), atol=1e-6)
        np.testing.assert_allclose(A, (Vp - Vm) / (2 * h), atol=1e-4)
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)


def test_knots_are_met_with_their_twists_and_accelerations():
    pts = random_points("pva")
    start = (np.eye(4), np.zeros(6), np.zeros(6))
    traj = TaskTrajectory(pts, 0.0, 0.0, start)
    for p in pts[:-1]:
        T, V, A = sample(traj, p.time_from_start)
        np.testing.assert_allclose(T[:3, 3], p.position, atol=1e-12)
        q = quat(T[:3, :3])
        assert min(np.abs(np.subtract(q, p.quaternion)).max(),
                   np.abs(np.add(q, p.quaternion)).max()) < 1e-9
        np.testing.assert_allclose(V, p.twist, atol=1e-9)
        np.testing.assert_allclose(A, p.acceleration, atol=1e-8)
    T, V, A = sample(traj, traj.end_time + 1.0)  # holds the last pose, at rest
    np.testing.assert_allclose(T[:3, 3], pts[-1].position)
    assert not V.any() and not A.any()


def test_rotation_between_poses_at_rest_is_the_geodesic():
    R1 = pin.exp3(np.array([0.0, 0.0, 2.5]))
    traj = TaskTrajectory([TaskPoint([0, 0, 0], quat(R1), time_from_start=2.0)], 0.0, 0.0,
                          (np.eye(4), np.zeros(6), np.zeros(6)))
    for t in np.linspace(0.1, 1.9, 7):
        T, V, _ = sample(traj, t)
        axis = pin.log3(T[:3, :3])
        np.testing.assert_allclose(axis[:2], 0.0, atol=1e-12)  # about z only, never off it
        assert 0 < axis[2] < 2.5 and V[5] > 0 and abs(V[3]) + abs(V[4]) < 1e-12


@pytest.mark.parametrize(("point", "message"), [
    (TaskPoint([0, 0, np.nan], [0, 0, 0, 1], time_from_start=1.0), "non-finite"),
    (TaskPoint([0, 0, 0], [0, 0, 0, 2.0], time_from_start=1.0), "norm 2"),
    (TaskPoint([0, 0, 0], [0, 0, 0, 0], time_from_start=1.0), "norm 0"),
    (TaskPoint([0, 0, 0], [0, 0, np.inf, 1], time_from_start=1.0), "not 4 finite"),
    (TaskPoint([0, 0], [0, 0, 0, 1], time_from_start=1.0), "position has 2 values"),
    (TaskPoint([0, 0, 0], [0, 0, 0, 1], twist=[0] * 5, time_from_start=1.0), "twist has 5"),
    (TaskPoint([0, 0, 0], [0, 0, 0, 1], time_from_start=-1.0), "finite and >= 0"),
])
def test_bad_points_are_refused_and_the_reference_is_unchanged(point, message):
    ref = TaskReference(pose([0.1, 0.2, 0.3], np.eye(3)))
    good = TaskPoint([0.2, 0.2, 0.3], [0, 0, 0, 1], twist=point.twist, time_from_start=0.5)
    with pytest.raises(TrajectoryError, match=message):
        ref.start([good, point] if point.time_from_start > 0.5 else [point], 0.0, 0.0)
    assert ref.trajectory is None
    np.testing.assert_array_equal(sample(ref, 0.2)[0][:3, 3], [0.1, 0.2, 0.3])


def test_a_new_trajectory_continues_from_the_current_reference_state():
    ref = TaskReference(np.eye(4))
    ref.start([TaskPoint([0.2, 0, 0], [0, 0, 0, 1], time_from_start=1.0)], 0.0, 0.0)
    T_mid, V_mid, A_mid = sample(ref, 0.5)
    ref.start([TaskPoint([0, 0.2, 0], [0, 0, 0, 1], time_from_start=1.0)], 0.5, 0.5)
    T, V, A = sample(ref, 0.5)
    np.testing.assert_allclose(T, T_mid)
    np.testing.assert_allclose(V, V_mid, atol=1e-12)


def test_a_poses_only_path_turns_through_its_knots_at_the_mean_of_the_adjacent_rates():
    """About z by 0, 0.3, 0.8, 1.0 rad at t = 0, 1, 2, 3 s: constant-rate slopes 0.3, 0.5, 0.2
    rad/s, so the knot rates are 0.4 and 0.35 rad/s (their means) and 0 at the end, and the
    angular velocity is continuous through each knot."""
    from motion_control.core.task_trajectory import TaskPoint, TaskTrajectory

    def pose(angle):
        return pin.SE3(pin.AngleAxis(angle, np.array([0.0, 0.0, 1.0])).matrix(),
                       np.array([0.5, 0.0, 0.4]))

    points = [TaskPoint([0.5, 0.0, 0.4], pin.Quaternion(pose(a).rotation).coeffs().tolist(),
                        (), (), t) for a, t in ((0.3, 1.0), (0.8, 2.0), (1.0, 3.0))]
    traj = TaskTrajectory(points, 0.0, 0.0, (pose(0.0), np.zeros(6), np.zeros(6)))
    eps = 1e-7
    for t_knot, rate in ((1.0, 0.4), (2.0, 0.35)):
        before, after = traj.sample(t_knot - eps)[1], traj.sample(t_knot + eps)[1]
        np.testing.assert_allclose(before[3:], [0.0, 0.0, rate], atol=1e-6)
        np.testing.assert_allclose(after[3:], [0.0, 0.0, rate], atol=1e-6)
    np.testing.assert_allclose(traj.sample(3.0 - eps)[1][3:], 0.0, atol=1e-6)
    for t, a in ((1.0, 0.3), (2.0, 0.8)):
        assert traj.sample(t)[0].isApprox(pose(a), 1e-12)
