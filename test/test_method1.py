"""Task space, Method 1: a task trajectory through inverse kinematics into (q_d, q̇_d, q̈_d), then
joint laws. Geometry against its definitions, the numerical variant's order, joint limits, and
the closed loop in pybullet beside Method 2."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from motion_control.core import settings
from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.laws.task_base import default_task_config
from motion_control.core.loop import ControlLoop
from motion_control.core.method1 import Method1, Method1Error
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from motion_control.core.task_trajectory import TaskPoint, TaskTrajectory
from motion_control.core.trajectory import Point, Reference
from sim_bridge.closed_loop import task_circle
from sim_bridge.world import World, WorldConfig

START = {name: list(BUILTIN_ROBOTS[name].home) for name in ("iiwa", "panda", "xarm6")}
MODELS = {name: RobotModel.from_builtin(name) for name in START}
H = 1e-3


def frame(robot: str) -> str:
    return BUILTIN_ROBOTS[robot].task_frame


def circle(T0: pin.SE3):
    """The test reference: a 10 cm circle in 2 s, the orientation rocking ±0.1 rad."""
    return task_circle(T0, radius=0.05, duration=2.0, tilt=0.1)


def drift(conv: Method1, q, v) -> np.ndarray:
    """J̇ q̇ (6,): the classical acceleration at q̈ = 0, base-aligned."""
    pin.forwardKinematics(conv.model, conv.data, q, v, np.zeros(len(q)))
    return pin.getFrameClassicalAcceleration(conv.model, conv.data, conv.fid,
                                             pin.LOCAL_WORLD_ALIGNED).vector


@pytest.mark.parametrize("robot", sorted(START))
def test_every_sample_meets_the_pose_its_twist_and_its_acceleration(robot):
    m, q0 = MODELS[robot], np.array(START[robot])
    conv = Method1(m, frame(robot))
    sample = circle(m.frame_placement(q0, frame(robot)))
    s = conv.convert(sample, 0.0, 2.0, 0.005, q0)
    for t, q, v, a in zip(s.t, s.q, s.v, s.a, strict=True):
        T_d, V_d, A_d = sample(t)
        T = m.frame_placement(q, frame(robot))
        assert np.linalg.norm(pin.log6(T.actInv(T_d)).vector) < 1e-9  # FK(q_d) = T_d
        np.testing.assert_allclose(conv.jacobian(q) @ v, V_d, atol=1e-9)  # J q̇_d = 𝒱_d
        np.testing.assert_allclose(conv.jacobian(q) @ a + drift(conv, q, v), A_d, atol=1e-9)
    # warm-started: no branch jump between samples (5 ms apart, ≤ 0.8 rad/s here)
    assert np.abs(np.diff(s.q, axis=0)).max() < 0.01


def test_a_six_joint_arm_gets_the_lectures_exact_inverse():
    m, q0 = MODELS["xarm6"], np.array(START["xarm6"])
    conv = Method1(m, "link6")
    sample = circle(m.frame_placement(q0, "link6"))
    s = conv.convert(sample, 0.0, 2.0, 0.01, q0)
    for t, q, v, a in zip(s.t, s.q, s.v, s.a, strict=True):
        _, V_d, A_d = sample(t)
        J = conv.jacobian(q)
        np.testing.assert_allclose(v, np.linalg.solve(J, V_d), atol=1e-9)
        np.testing.assert_allclose(a, np.linalg.solve(J, A_d - drift(conv, q, v)), atol=1e-8)


@pytest.mark.parametrize("robot", sorted(START))
def test_numerical_rates_agree_with_the_analytic_ones_to_second_order(robot):
    """The lecture's cheaper variant: differences of q_d. Halving dt quarters the gap (away
    from the ends, where the time scaling's jerk jumps)."""
    m, q0 = MODELS[robot], np.array(START[robot])
    conv = Method1(m, frame(robot))
    sample = circle(m.frame_placement(q0, frame(robot)))
    gaps = []
    for dt in (0.004, 0.002):
        an = conv.convert(sample, 0.0, 2.0, dt, q0)
        nu = conv.convert(sample, 0.0, 2.0, dt, q0, rates="numerical")
        np.testing.assert_array_equal(an.q, nu.q)  # the same q_d, only the rates differ
        inner = (an.t > 0.1) & (an.t < 1.9)
        gaps.append((np.abs(an.v - nu.v)[inner].max(), np.abs(an.a - nu.a)[inner].max()))
    for (v1, a1), (v2, a2) in zip(gaps[:-1], gaps[1:], strict=True):
        assert v1 / v2 == pytest.approx(4.0, rel=0.05)
        assert a1 / a2 == pytest.approx(4.0, rel=0.05)
    assert gaps[-1][0] < 1e-4


def test_a_path_leaving_a_joint_range_is_refused_naming_the_joint():
    m = MODELS["xarm6"]
    q0 = np.array([0.0, 0.2, 0.1, 0.0, 1.2, 0.0])  # joint3 near its upper limit 0.192
    q1 = q0.copy()
    q1[2] = 0.35  # where the pose below needs it: beyond the limit
    T0, T1 = m.frame_placement(q0, "link6"), m.frame_placement(q1, "link6")
    quat = pin.Quaternion(T1.rotation).coeffs().tolist()
    traj = TaskTrajectory([TaskPoint(T1.translation.tolist(), quat, time_from_start=1.0)],
                          0.0, 0.0, (T0, np.zeros(6), np.zeros(6)))
    with pytest.raises(Method1Error, match=r"needs joint3 = 0\.19\d+ rad, beyond its limit "
                                           r"0\.1920"):
        Method1(m, "link6").convert(traj.sample, 0.0, 1.0, 0.005, q0)


def test_an_unreachable_pose_is_refused():
    m, q0 = MODELS["iiwa"], np.array(START["iiwa"])
    T0 = m.frame_placement(q0, "lbr_iiwa_link_7")
    quat = pin.Quaternion(T0.rotation).coeffs().tolist()
    traj = TaskTrajectory([TaskPoint([1.5, 0.0, 0.5], quat, time_from_start=1.0)], 0.0, 0.0,
                          (T0, np.zeros(6), np.zeros(6)))
    with pytest.raises(Method1Error, match="no joint solution"):
        Method1(m, "lbr_iiwa_link_7").convert(traj.sample, 0.0, 1.0, 0.005, q0)


# ----------------------------------------------------------------- closed loop in pybullet
def _run(robot, step, seconds):
    """Step ``step(t, q, v) -> τ`` against pybullet; the task-frame position error (K,)."""
    m, q0 = MODELS[robot], np.array(START[robot])
    sample = circle(m.frame_placement(q0, frame(robot)))
    errors = []
    with World(WorldConfig(str(builtin_urdf_path(robot)), joints=m.joint_names,
                           initial_positions=list(q0))) as w:
        for k in range(int(seconds / H)):
            t = k * H
            q, v = w.true_state()
            errors.append(np.linalg.norm(m.frame_placement(q, frame(robot)).translation
                                         - sample(t)[0].translation))
            w.step(step(t, q, v))
    return np.array(errors)


def _method1_step(robot, law_name, gains):
    """The node's Method 1: joint samples every 5 ms, quintic between, any joint law."""
    m, q0 = MODELS[robot], np.array(START[robot])
    sample = circle(m.frame_placement(q0, frame(robot)))
    s = Method1(m, frame(robot)).convert(sample, 0.0, 2.0, 0.005, q0)
    ref = Reference(m.joint_names, q0)
    ref.start(m.joint_names, [Point(s.q[k], s.v[k], s.a[k], s.t[k]) for k in range(1, len(s.t))],
              0.0, 0.0)
    loop = ControlLoop(make_law(law_name, m, gains), m.effort_limit)
    return lambda t, q, v: loop.step(q, v, *ref.sample(t), H)


def test_a_circle_under_inverse_dynamics_via_method_1_tracks_like_method_2(capsys):
    robot = "iiwa"
    m = MODELS[robot]
    m1 = _run(robot, _method1_step(robot, "inverse_dynamics",
                                   make_gains(7, natural_frequency=20.0)), 2.5)
    law = make_law("task_inverse_dynamics", m, make_gains(7, natural_frequency=20.0),
                   task=default_task_config(m, frame(robot)))
    law.hold_posture(np.array(START[robot]))
    loop = ControlLoop(law, m.effort_limit)
    sample = circle(m.frame_placement(np.array(START[robot]), frame(robot)))
    m2 = _run(robot, lambda t, q, v: loop.step(q, v, *sample(t), H), 2.5)
    with capsys.disabled():
        print(f"\n10 cm circle in 2 s, iiwa: max position error Method 1 (inverse_dynamics) "
              f"{m1.max() * 1e3:.3f} mm, Method 2 (task_inverse_dynamics) {m2.max() * 1e3:.3f} mm")
    # both follow the curve to the ZOH's floor (O(dt), ~0.1 mm at 1 ms), and both end on it
    assert m1.max() < 1e-3 and m2.max() < 1e-3
    assert m1[-1] < 1e-5 and m2[-1] < 1e-4


def test_a_circle_under_pd_gravity_via_method_1_has_the_bounded_error_the_seed_claims():
    robot = "iiwa"
    m, q0 = MODELS[robot], np.array(START[robot])
    gains = settings.build(m, {"controller": "pd_gravity"}, q=q0).law.gains
    e = _run(robot, _method1_step(robot, "pd_gravity", gains), 4.0)
    moving = e[(np.arange(len(e)) * H > 0.2) & (np.arange(len(e)) * H < 1.8)]
    # bounded (the derived ω = 20 rad/s lags a 0.3 m/s circle by centimetres, within its
    # 10 cm diameter) and non-zero while the reference moves
    assert 1e-3 < moving.max() < 0.1
    assert e[-1] < 1e-3  # exact regulation once it holds


def test_task_to_joint_writes_the_joint_trajectory_send_trajectory_reads(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from motion_control.cli.send_trajectory import from_file
    from motion_control.cli.task_to_joint import read_task_file

    exe = Path(sys.executable).parent / "task_to_joint"
    example = Path(__file__).resolve().parent.parent / "config" / "task_trajectory_example.yaml"
    out = tmp_path / "joint.yaml"
    start = "0,0.5,0,-1,0,0.8,0"
    r = subprocess.run([str(exe), str(example), "--start", start, "-o", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    names, points = from_file(str(out))  # send_trajectory's own reader
    m = MODELS["iiwa"]
    assert names == m.joint_names
    frame_name, task = read_task_file(str(example))
    last = task[-1]
    quat = np.array(last.quaternion) / np.linalg.norm(last.quaternion)  # as the trajectory does
    T_d = pin.XYZQUATToSE3(np.array([*last.position, *quat]))
    T = m.frame_placement(np.array(points[-1].positions), frame_name)
    assert np.linalg.norm(pin.log6(T.actInv(T_d)).vector) < 1e-9
    assert points[-1].time_from_start == pytest.approx(last.time_from_start)
    far = tmp_path / "far.yaml"
    far.write_text("points:\n  - position: [1.5, 0.0, 0.5]\n    orientation: [0, 0, 0, 1]\n"
                   "    time_from_start: 1.0\n")
    r = subprocess.run([str(exe), str(far), "--start", start], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "no joint solution" in r.stderr and "Traceback" not in r.stderr
