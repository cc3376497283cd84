"""Trajectory sampling meets its boundary conditions; malformed trajectories are refused whole."""

from __future__ import annotations

import numpy as np
import pytest

from motion_control.core.errors import TrajectoryError
from motion_control.core.trajectory import JointTrajectory, Point, Reference

NAMES = ["a", "b"]
START = (np.array([0.0, 1.0]), np.array([0.5, 0.0]), np.array([0.0, -1.0]))


def numeric_derivative(traj, t, h=1e-6):
    (p0, v0, _), (p1, v1, _) = traj.sample(t - h), traj.sample(t + h)
    return (p1 - p0) / (2 * h), (v1 - v0) / (2 * h)


def test_quintic_matches_positions_velocities_accelerations():
    pts = [Point([1.0, 2.0], [0.2, -0.1], [0.0, 0.3], 1.0),
           Point([0.5, 2.5], [0.0, 0.0], [0.0, 0.0], 2.5)]
    tr = JointTrajectory(NAMES, pts, NAMES, start_time=10.0, now=10.0, start_state=START)
    assert tr.fields == "pva"
    checkpoints = [(10.0, START), (11.0 - 1e-12, (pts[0].positions, pts[0].velocities,
                                                  pts[0].accelerations)),
                   (12.5 - 1e-12, (pts[1].positions, pts[1].velocities, pts[1].accelerations))]
    for t, (p, v, a) in checkpoints:
        qs, vs, as_ = tr.sample(t)
        np.testing.assert_allclose(qs, p, atol=1e-9)
        np.testing.assert_allclose(vs, v, atol=1e-8)
        np.testing.assert_allclose(as_, a, atol=1e-6)
    for t in (10.3, 11.7):  # sampled derivatives are the derivatives of the sampled positions
        dq, dv = numeric_derivative(tr, t)
        _, v, a = tr.sample(t)
        np.testing.assert_allclose(dq, v, atol=1e-6)
        np.testing.assert_allclose(dv, a, atol=1e-5)


def test_cubic_with_velocities_and_hold_after_the_end():
    pts = [Point([1.0, 2.0], [0.2, -0.1], (), 1.0), Point([0.5, 2.5], [0.0, 0.0], (), 2.0)]
    tr = JointTrajectory(NAMES, pts, NAMES, 0.0, 0.0, START)
    assert tr.fields == "pv"
    q, v, _ = tr.sample(1.0 - 1e-12)
    np.testing.assert_allclose(q, [1.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(v, [0.2, -0.1], atol=1e-8)
    for t in (2.0, 5.0, 1e6):
        q, v, a = tr.sample(t)
        np.testing.assert_array_equal(q, [0.5, 2.5])
        assert not v.any() and not a.any()


def test_positions_only_never_overshoots_and_is_c1():
    pts = [Point([1.0, 1.0], (), (), 1.0), Point([2.0, 0.0], (), (), 2.0),
           Point([2.0, 0.5], (), (), 3.0)]
    start = (np.array([0.0, 1.0]), np.zeros(2), np.zeros(2))
    tr = JointTrajectory(NAMES, pts, NAMES, 0.0, 0.0, start)
    ts = np.linspace(0, 3, 3001)
    qs = np.array([tr.sample(t)[0] for t in ts])
    assert qs[:, 0].min() >= -1e-12 and qs[:, 0].max() <= 2.0 + 1e-12  # monotone path
    assert qs[:, 1].min() >= -1e-12 and qs[:, 1].max() <= 1.0 + 1e-12
    for knot in (1.0, 2.0):
        v_left, v_right = tr.sample(knot - 1e-9)[1], tr.sample(knot + 1e-9)[1]
        np.testing.assert_allclose(v_left, v_right, atol=1e-6)


def test_future_stamp_and_points_in_the_past():
    pts = [Point([1.0, 2.0], (), (), 1.0), Point([3.0, 2.0], (), (), 2.0)]
    tr = JointTrajectory(NAMES, pts, NAMES, start_time=5.0, now=0.0, start_state=START)
    np.testing.assert_allclose(tr.sample(6.0)[0], [1.0, 2.0])
    assert tr.knots[0] == 5.0  # starts at its stamp, not at arrival
    for t in (0.0, 2.5, 4.999):  # holds the start position until then
        q, v, a = tr.sample(t)
        np.testing.assert_array_equal(q, START[0])
        assert not v.any() and not a.any()
    # so the same trajectory received at another time before its start is the same motion
    other = JointTrajectory(NAMES, pts, NAMES, start_time=5.0, now=3.0, start_state=START)
    for t in (5.5, 6.2, 6.9):
        np.testing.assert_array_equal(other.sample(t)[0], tr.sample(t)[0])
    late = JointTrajectory(NAMES, pts, NAMES, start_time=0.0, now=1.5, start_state=START)
    assert late.knots.tolist() == [1.5, 2.0]
    with pytest.raises(TrajectoryError, match="every point is in the past"):
        JointTrajectory(NAMES, pts, NAMES, start_time=0.0, now=3.0, start_state=START)


BAD = [
    ([], [Point([1.0])], "no joint names"),
    (["a"], [], "no points"),
    (["a", "a"], [Point([1.0, 1.0], (), (), 1)], "duplicate joint names"),
    (["a", "zz"], [Point([1.0, 1.0], (), (), 1)], r"unknown joint names \['zz'\]"),
    (NAMES, [Point([1.0], (), (), 1)], "positions has 1 values for 2 joint names"),
    (NAMES, [Point([1.0, 1.0], [1.0], (), 1)], "velocities has 1 values"),
    (NAMES, [Point([1.0, np.nan], (), (), 1)], "non-finite"),
    (NAMES, [Point([1.0, 1.0], (), (), np.inf)], "must be finite"),
    (NAMES, [Point([1.0, 1.0], (), (), 1), Point([1.0, 1.0], (), (), 1)], "strictly increasing"),
    (NAMES, [Point([1.0, 1.0], (), (), 2), Point([1.0, 1.0], (), (), 1)], "strictly increasing"),
    (NAMES, [Point([1.0, 1.0], (), [0, 0], 1)], "accelerations given without velocities"),
    (NAMES, [Point([1.0, 1.0], [0, 0], (), 1), Point([1.0, 1.0], (), (), 2)], "same fields"),
]


@pytest.mark.parametrize(("names", "points", "message"), BAD)
def test_malformed_trajectory_is_refused_whole(names, points, message):
    ref = Reference(NAMES, [0.0, 1.0])
    ref.start(NAMES, [Point([0.3, 0.3], (), (), 1.0)], 0.0, 0.0)
    before = [ref.sample(t) for t in (0.5, 2.0)]
    with pytest.raises(TrajectoryError, match=message):
        ref.start(names, points, 0.0, 0.0)
    after = [ref.sample(t) for t in (0.5, 2.0)]
    for b, a in zip(before, after, strict=True):
        for x, y in zip(b, a, strict=True):
            np.testing.assert_array_equal(x, y)


def test_partial_trajectory_keeps_the_other_joints_reference():
    ref = Reference(["a", "b", "c"], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(ref.sample(0.0)[0], [0, 0, 0])  # holds the start
    ref.start(["a", "b"], [Point([1.0, 1.0], (), (), 2.0)], 0.0, 0.0)
    ref.start(["b"], [Point([-1.0], (), (), 1.0)], 1.0, 1.0)
    q, _, _ = ref.sample(1.5)
    q_a_alone = JointTrajectory(["a"], [Point([1.0], (), (), 2.0)], ["a"], 0, 0,
                                (np.zeros(1), np.zeros(1), np.zeros(1))).sample(1.5)[0]
    assert q[0] == pytest.approx(q_a_alone[0])  # a still follows the first trajectory
    assert q[2] == 0.0  # c never named: holds
    np.testing.assert_allclose(ref.sample(10.0)[0], [1.0, -1.0, 0.0])


def test_new_trajectory_continues_from_the_current_reference():
    ref = Reference(["a"], [0.0])
    ref.start(["a"], [Point([1.0], (), (), 1.0)], 0.0, 0.0)
    mid = ref.sample(0.5)
    ref.start(["a"], [Point([-1.0], (), (), 1.0)], 0.5, 0.5)
    after = ref.sample(0.5)
    np.testing.assert_allclose(after[0], mid[0])
    np.testing.assert_allclose(after[1], mid[1])


def test_the_reference_ends_when_its_last_active_trajectory_does():
    """Two trajectories on different joints, ending at 2 s and at 1 s: the reference moves
    until 2 s (the later), and holds before any starts (−inf)."""
    names = ["a", "b", "c"]
    ref = Reference(names, np.zeros(3))
    assert ref.end_time == -np.inf
    ref.start(["a"], [Point([0.5], (), (), 2.0)], 0.0, 0.0)
    ref.start(["b"], [Point([0.2], (), (), 1.0)], 0.0, 0.0)
    assert ref.end_time == 2.0
    np.testing.assert_allclose(ref.sample(2.5)[0], [0.5, 0.2, 0.0])


@pytest.mark.parametrize("fields", ["p", "pv", "pva"])
def test_all_segments_built_at_once_equal_each_segment_from_its_formula(fields):
    """The build evaluates the cubic/quintic formulas for every segment in one broadcast; each
    segment's coefficients are those of the formula with that segment's own ends and length."""
    from motion_control.core.trajectory import cubic, knot_velocities, quintic

    rng = np.random.default_rng(3)
    K, t = 40, np.cumsum(rng.uniform(0.01, 0.3, 40))
    P = rng.uniform(-1, 1, (K, 2))
    V = rng.uniform(-1, 1, (K, 2)) if "v" in fields else [()] * K
    A = rng.uniform(-1, 1, (K, 2)) if "a" in fields else [()] * K
    pts = [Point(P[k], V[k], A[k], t[k]) for k in range(K)]
    start = (np.array([0.1, -0.2]), np.array([0.3, 0.0]), np.array([0.0, 0.5]))
    traj = JointTrajectory(NAMES, pts, NAMES, start_time=0.0, now=0.0, start_state=start)
    knots = np.concatenate([[0.0], t])
    P1 = np.vstack([start[0], P])
    V1 = np.vstack([start[1], V]) if "v" in fields else knot_velocities(knots, P1, start[1])
    A1 = np.vstack([start[2], A]) if "a" in fields else None
    assert traj.coeffs.shape == (K, 6, 2)
    for k in range(K):
        T = float(knots[k + 1] - knots[k])
        want = (quintic(P1[k], V1[k], A1[k], P1[k + 1], V1[k + 1], A1[k + 1], T) if A1 is not None
                else cubic(P1[k], V1[k], P1[k + 1], V1[k + 1], T))
        np.testing.assert_allclose(traj.coeffs[k], want, rtol=1e-12, atol=1e-12)
        p, v, _ = traj.sample(knots[k + 1] - 1e-12)  # each segment ends on its point
        np.testing.assert_allclose(p, P1[k + 1], atol=1e-9)


@pytest.mark.parametrize(("bad", "message"), [
    ({"positions": [1.0]}, "point 5: positions has 1 values for 2 joint names"),
    ({"positions": [1.0, np.inf]}, "point 5: positions has a non-finite value"),
    ({"velocities": [0.0, np.nan]}, "point 5: velocities has a non-finite value"),
])
def test_a_bad_point_deep_in_a_long_trajectory_is_named(bad, message):
    pts = [Point([0.1 * k, 0.0], [0.0, 0.0], (), 0.1 * (k + 1)) for k in range(200)]
    p = pts[5]
    pts[5] = Point(bad.get("positions", p.positions), bad.get("velocities", p.velocities), (),
                   p.time_from_start)
    with pytest.raises(TrajectoryError, match=message):
        JointTrajectory(NAMES, pts, NAMES, start_time=0.0, now=0.0,
                        start_state=(np.zeros(2), np.zeros(2), np.zeros(2)))
