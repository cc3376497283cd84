"""Task-space laws against closed forms at a state, and in closed loop in pybullet.

At a state: the acceleration each law commands (q̈ = ABA(τ)) makes the error obey
ë + K_v ė + K_p e = 0 exactly, checked by finite differences in time, independently of the
law's code; SE(3) inverse dynamics makes 𝒱̇ = y. In pybullet: regulation from 10–20 cm and
20–30° away, a 10 cm circle in 2 s, the analytic error solution on the 6-DoF xarm6, the
null-space posture on the 7-DoF iiwa and a path through a near-singular configuration.
"""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from motion_control.core.errors import GainError, ModelError, MotionControlError
from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.laws.task_base import default_task_config, make_task_gains
from motion_control.core.loop import ControlLoop
from motion_control.core.model import RobotModel
from motion_control.core.orientation import make_orientation_error
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from motion_control.core.task_space import euler_zyx, rotation_zyx
from motion_control.core.task_trajectory import TaskPoint, TaskReference
from sim_bridge.closed_loop import run_task
from sim_bridge.world import World, WorldConfig

Q0 = {"iiwa": np.array([0.3, 0.6, 0.5, -1.2, -0.4, 0.9, 0.2]),
      "xarm6": np.array([0.0, -0.4, -0.6, 0.0, 1.0, 0.0])}
# The circle from here keeps the xarm6 above the damping threshold (w >= 0.028 > 0.01); from
# Q0 it passes w = 0.006, where damped least squares trades accuracy for bounded torque.
Q_CIRCLE = {"iiwa": Q0["iiwa"], "xarm6": np.array([0.0, 0.2, -1.6, 0.0, 1.2, 0.0])}
OMEGA = 10.0  # rad/s: K_p = 100, K_v = 20 (critically damped) for the inverse-dynamics laws
ORIENTATIONS = [("euler_zyx", 1, "base"), ("euler_zyx", 2, "base"), ("axis_angle", 1, "base"),
                ("axis_angle", 1, "ee"), ("quaternion", 1, "base"), ("quaternion", 1, "ee")]
# task_pd_gravity: stiffness N/m and N·m/rad; the light wrists (xarm6 link6: 8e-5 kg m²) set
# how much orientation damping a 1 ms loop can take.
PD_GAINS = {"iiwa": make_task_gains(kp=[1000] * 3 + [30] * 3, kv=[80] * 3 + [1] * 3),
            "xarm6": make_task_gains(kp=[300] * 3 + [2] * 3, kv=[50] * 3 + [0.1] * 3)}


def task_law(robot: str, law: str, orientation=("axis_angle", 1, "base"), **kw):
    model = RobotModel.from_builtin(robot)
    kw.setdefault("gains", PD_GAINS[robot] if law == "task_pd_gravity"
                  else make_task_gains(natural_frequency=OMEGA))
    cfg = default_task_config(model, BUILTIN_ROBOTS[robot].task_frame,
                              orientation=make_orientation_error(*orientation), **kw)
    return model, make_law(law, model, make_gains(model.n), task=cfg)


def world(robot: str, q0: np.ndarray) -> World:
    model = RobotModel.from_builtin(robot)
    return World(WorldConfig(str(builtin_urdf_path(robot)), joints=model.joint_names,
                             initial_positions=q0))


def offset_pose(T0: pin.SE3) -> pin.SE3:
    """T0 moved 13.7 cm and turned 22.4° (in its own frame)."""
    return T0 * pin.SE3(pin.exp3(np.array([0.2, -0.3, 0.15])), np.array([0.08, -0.1, 0.05]))


# --------------------------------------------------------------------------- at a state
def reference_at(t, T_d, V_d, A_d):
    """The reference moved by t along its own twist and acceleration (second order)."""
    T = pin.SE3(pin.exp3(V_d[3:] * t + 0.5 * A_d[3:] * t * t) @ T_d.rotation,
                T_d.translation + V_d[:3] * t + 0.5 * A_d[:3] * t * t)
    return T, V_d + A_d * t, A_d


def random_case(model, law, rng):
    q = Q0[model.name] + rng.normal(size=model.n) * 0.2
    v = rng.normal(size=model.n) * 0.5
    T_d = offset_pose(law.pose(q))
    return q, v, T_d, rng.normal(size=6) * 0.3, rng.normal(size=6)


@pytest.mark.parametrize("robot", ["xarm6", "iiwa"])
@pytest.mark.parametrize("orientation", ORIENTATIONS)
def test_task_inverse_dynamics_makes_the_error_obey_the_linear_closed_loop(robot, orientation):
    """ddt(ė) = −K_v ė − K_p e at random states, with q̈ from the plant's forward dynamics;
    for Euler angles ė is also the exact derivative of e (both seed methods)."""
    model, law = task_law(robot, "task_inverse_dynamics", orientation)
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(5):
        q, v, T_d, V_d, A_d = random_case(model, law, rng)
        tau = law.torque(q, v, T_d, V_d, A_d, 0.001).copy()
        a = model.forward_dynamics(q, v, tau)
        samples = []
        for s in (-h, 0.0, h):
            law.torque(q + v * s + 0.5 * a * s * s, v + a * s, *reference_at(s, T_d, V_d, A_d),
                       0.001)
            samples.append((law.error.copy(), law.error_rate.copy()))
        (e_m, de_m), (e, de), (e_p, de_p) = samples
        dde = (de_p - de_m) / (2 * h)
        np.testing.assert_allclose(dde, -law.tkv * de - law.tkp * e,
                                   atol=2e-5 * (1 + abs(dde).max()))
        if orientation[0] == "euler_zyx":
            np.testing.assert_allclose((e_p - e_m) / (2 * h), de, atol=1e-6)


@pytest.mark.parametrize("robot", ["xarm6", "iiwa"])
def test_se3_inverse_dynamics_makes_the_body_acceleration_equal_y(robot):
    """𝒱̇ = y = d/dt([Ad] 𝒱_d) + K_p X_e + K_d 𝒱_e, every term by its definition here
    (X_e = log6(T⁻¹T_d), the time derivative by central differences)."""
    model, law = task_law(robot, "se3_inverse_dynamics")
    fid = model.frame_id(law.task.frame)
    rng = np.random.default_rng(4)
    h = 1e-6

    def body_twist(T_d, V_d):
        R = T_d.rotation
        return pin.Motion(R.T @ V_d[:3], R.T @ V_d[3:])

    def terms(q, v, s, T_d, V_d, A_d):
        Ts, Vs, _ = reference_at(s, T_d, V_d, A_d)
        pin.forwardKinematics(model.model, model.data, q, v)
        T = pin.updateFramePlacement(model.model, model.data, fid)
        V = pin.getFrameVelocity(model.model, model.data, fid, pin.LOCAL).vector
        Te = T.actInv(Ts)
        return Te.act(body_twist(Ts, Vs)).vector, V, pin.log6(Te).vector

    for _ in range(5):
        q, v, T_d, V_d, A_d = random_case(model, law, rng)
        tau = law.torque(q, v, T_d, V_d, A_d, 0.001).copy()
        a = model.forward_dynamics(q, v, tau)
        (adv_m, V_m, _), (adv, V, X_e), (adv_p, V_p, _) = (
            terms(q + v * s + 0.5 * a * s * s, v + a * s, s, T_d, V_d, A_d) for s in (-h, 0, h))
        y = (adv_p - adv_m) / (2 * h) + law.tkp * X_e + law.tkv * (adv - V)
        np.testing.assert_allclose((V_p - V_m) / (2 * h), y, atol=1e-4 * (1 + abs(y).max()))


def test_se3_inverse_dynamics_is_the_seeds_formula_on_the_6dof_arm():
    """τ = Jᵀ(Λ y + η) with Λ = (J M⁻¹ Jᵀ)⁻¹, η = Λ(J M⁻¹ h − J̇q̇) built here from crba and
    nonLinearEffects: the law's (cheaper) h + JᵀΛ(y − J̇q̇) is the same torque."""
    model, law = task_law("xarm6", "se3_inverse_dynamics")
    rng = np.random.default_rng(6)
    for _ in range(5):
        q, v, T_d, V_d, A_d = random_case(model, law, rng)
        tau = law.torque(q, v, T_d, V_d, A_d, 0.001).copy()
        Lam, eta = law.task_dynamics(q, v)
        J = law.jacobian.copy()
        a = model.forward_dynamics(q, v, tau)
        pin.forwardKinematics(model.model, model.data, q, v, a)
        vdot = pin.getFrameAcceleration(model.model, model.data, law.fid, pin.LOCAL).vector
        np.testing.assert_allclose(J.T @ (Lam @ vdot + eta), tau, rtol=1e-8, atol=1e-8)


def test_analytic_jacobian_is_the_derivative_of_the_euler_pose():
    """J_a = diag(I, E(φ)⁻¹) J_g equals ∂[p; φ(R)]/∂q by finite differences."""
    model, law = task_law("xarm6", "task_pd_gravity", ("euler_zyx", 1, "base"))
    q = Q0["xarm6"] + 0.1
    R = law.pose(q).rotation
    J = model.frame_jacobian(q, law.task.frame)
    B = law.task.orientation.rate_matrix(R, R)
    Ja = np.vstack((J[:3], B @ J[3:]))

    def x(qq):
        Tq = law.pose(qq)
        return np.concatenate((Tq.translation, euler_zyx(Tq.rotation)))

    h = 1e-7
    fd = np.column_stack([(x(q + h * np.eye(6)[i]) - x(q - h * np.eye(6)[i])) / (2 * h)
                          for i in range(6)])
    np.testing.assert_allclose(Ja, fd, atol=1e-7)


# --------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("robot", ["iiwa", "xarm6"])
@pytest.mark.parametrize(("law_name", "seconds", "pos_tol", "rot_tol"), [
    ("task_inverse_dynamics", 2.5, 1e-6, 1e-5),
    ("se3_inverse_dynamics", 2.5, 1e-6, 1e-5),
    ("task_pd_gravity", 5.0, 1e-3, 5e-3),
])
def test_each_task_law_regulates_to_a_pose_137_mm_and_22_degrees_away(robot, law_name, seconds,
                                                                     pos_tol, rot_tol):
    """ID laws (ω = 10 rad/s): e(2.5 s) = e₀(1 + ωt)e^{−ωt} ≈ 3e-10 e₀, so 1 µm is a loose
    bound; PD + gravity converges slower (light wrists limit its damping): 1 mm, 0.3°."""
    _, law = task_law(robot, law_name)
    loop = ControlLoop(law)
    T_d = offset_pose(law.pose(Q0[robot]))
    z = np.zeros(6)
    with world(robot, Q0[robot]) as w:
        run = run_task(w, loop, lambda t: (T_d, z, z), seconds)
    assert run.position_error[0] == pytest.approx(0.1375, abs=1e-3)
    assert np.degrees(run.rotation_error[0]) == pytest.approx(22.4, abs=0.1)
    assert run.position_error[-1] < pos_tol and run.rotation_error[-1] < rot_tol
    assert np.isfinite(run.tau).all() and loop.saturations == 0


@pytest.mark.parametrize("method", [1, 2])
def test_xarm6_task_error_follows_the_analytic_second_order_solution(method):
    """Euler ZYX errors from rest: e(t) = e₀(1 + ωt) e^{−ωt} per coordinate (ζ = 1). The
    1 ms zero-order hold and semi-implicit Euler make an O(ω dt) = 1 % difference; 2 % of |e₀|
    is asserted, as for the joint-space law."""
    _, law = task_law("xarm6", "task_inverse_dynamics", ("euler_zyx", method, "base"))
    loop = ControlLoop(law)
    T_d = offset_pose(law.pose(Q0["xarm6"]))
    z = np.zeros(6)
    with world("xarm6", Q0["xarm6"]) as w:
        run = run_task(w, loop, lambda t: (T_d, z, z), 1.0)
    e0 = run.error[0]
    analytic = e0 * ((1 + OMEGA * run.t) * np.exp(-OMEGA * run.t))[:, None]
    assert np.abs(run.error - analytic).max() < 0.02 * np.abs(e0).max()


@pytest.mark.parametrize("robot", ["iiwa", "xarm6"])
@pytest.mark.parametrize("law_name", ["task_inverse_dynamics", "se3_inverse_dynamics"])
def test_a_10_cm_circle_in_2_s_is_tracked(robot, law_name):
    """Starting at rest on a circle whose reference moves at 0.314 m/s, the position error is
    the closed-loop response to that velocity step: e(t) = ė₀ t e^{−ωt}, largest at t = 1/ω:
    |ė₀|/(ω e) = 11.6 mm. Asserted: it follows that curve to 3 % of its peak; after 1 s the
    transient is 1.4e-5 m and what is left is the 1 ms zero-order hold's O(dt) floor (0.11 to
    0.13 mm measured, halving when dt halves): under 0.2 mm; orientation held to 1e-3 rad."""
    _, law = task_law(robot, law_name)
    loop = ControlLoop(law)
    T0 = law.pose(Q_CIRCLE[robot])
    radius, w_c = 0.1, np.pi  # 2 s per turn
    centre = T0.translation - np.array([radius, 0.0, 0.0])

    def circle(t):
        s, c = np.sin(w_c * t), np.cos(w_c * t)
        T = pin.SE3(T0.rotation, centre + radius * np.array([c, 0.0, s]))
        V, A = np.zeros(6), np.zeros(6)
        V[:3] = radius * w_c * np.array([-s, 0.0, c])
        A[:3] = -radius * w_c**2 * np.array([c, 0.0, s])
        return T, V, A

    with world(robot, Q_CIRCLE[robot]) as w:
        run = run_task(w, loop, circle, 4.0)
    assert np.nanmin(run.manipulability) > law.task.manipulability_threshold  # undamped
    de0 = radius * w_c
    peak = de0 / (OMEGA * np.e)
    response = de0 * run.t * np.exp(-OMEGA * run.t)
    assert run.position_error.max() == pytest.approx(peak, rel=0.03)
    assert np.abs(run.position_error - response).max() < 0.03 * peak
    assert run.position_error[run.t > 1.0].max() < 2e-4
    assert run.rotation_error.max() < 1e-3 and loop.saturations == 0


@pytest.mark.parametrize("law_name", ["task_inverse_dynamics", "se3_inverse_dynamics"])
def test_iiwa_null_space_posture_holds_while_the_end_effector_tracks(law_name):
    """Three laps of a 20 cm diamond in the x–z plane: with the posture term the arm comes
    back to its start configuration (each joint within 1 mrad); without it the self-motion
    drifts (> 0.2 rad)."""
    drift = {}
    for kp in (25.0, 0.0):
        _, law = task_law("iiwa", law_name, nullspace_kp=np.full(7, kp),
                          nullspace_kv=np.full(7, 2 * np.sqrt(kp)))
        loop = ControlLoop(law)
        T0 = law.pose(Q0["iiwa"])
        ref = TaskReference(T0)
        c = pin.Quaternion(T0.rotation)
        quat = [c.x, c.y, c.z, c.w]
        pts = [TaskPoint(T0.translation + [dx, 0.0, dz], quat, time_from_start=t)
               for t, dx, dz in [(0.5, -0.1, 0.1), (1.0, -0.2, 0.0), (1.5, -0.1, -0.1),
                                 (2.0, 0.0, 0.0)]]
        ref.start([TaskPoint(p.position, quat, time_from_start=p.time_from_start + 2.0 * k)
                   for k in range(3) for p in pts], 0.0, 0.0)
        with world("iiwa", Q0["iiwa"]) as w:
            run = run_task(w, loop, ref.sample, 7.0)
        drift[kp] = np.abs(run.q[-1] - Q0["iiwa"]).max()
        if kp:
            assert run.position_error[-1] < 1e-4
    assert drift[25.0] < 1e-3 and drift[0.0] > 0.2, drift  # measured 1e-4..3e-4 vs 0.9..2.6


@pytest.mark.parametrize("law_name", ["task_inverse_dynamics", "se3_inverse_dynamics"])
def test_a_path_through_a_near_singular_configuration_keeps_torques_bounded(law_name):
    """iiwa from a bent arm to almost straight up (manipulability 1.3e-5, below the 0.01
    threshold, so the damping acts) and back in 4 s: torques < 60 N·m (limits 300), no
    saturation, |q̇| < 10 rad/s, back on the start pose to 0.1 mm."""
    q_start = np.array([0.0, 0.4, 0.0, -0.6, 0.0, 0.4, 0.0])
    q_near = np.array([0.0, 0.03, 0.0, -0.04, 0.0, 0.03, 0.0])
    _, law = task_law("iiwa", law_name)
    loop = ControlLoop(law)
    T0, Ts = law.pose(q_start), law.pose(q_near)
    ref = TaskReference(T0)
    pts = []
    for T, t in ((Ts, 2.0), (T0, 4.0)):
        c = pin.Quaternion(T.rotation)
        pts.append(TaskPoint(T.translation, [c.x, c.y, c.z, c.w], time_from_start=t))
    ref.start(pts, 0.0, 0.0)
    with world("iiwa", q_start) as w:
        run = run_task(w, loop, ref.sample, 5.0)
    assert np.nanmin(run.manipulability) < 0.01  # the damping was needed on this path
    assert np.isfinite(run.tau).all() and np.abs(run.tau).max() < 60 and loop.saturations == 0
    assert np.abs(run.v).max() < 10 and run.position_error[-1] < 1e-4


@pytest.mark.parametrize("law_name", ["task_inverse_dynamics", "se3_inverse_dynamics"])
def test_at_an_exact_singularity_the_damped_torque_is_finite_and_bounded(law_name):
    """q = 0 (iiwa straight up: det J Jᵀ = 0) with a target 5 cm away: damped, τ is finite and
    of the order of gravity plus K_p·5 cm; undamped (λ = 0) the loop refuses the non-finite or
    huge result rather than command it."""
    q, v, z = np.zeros(7), np.zeros(7), np.zeros(6)
    for damping in (0.05, 0.0):
        _, law = task_law("iiwa", law_name, damping=damping)
        T_d = law.pose(q)
        T_d.translation += np.array([0.05, 0.0, -0.05])
        tau = law.torque(q, v, T_d, z, z, 0.001).copy()
        assert law.manipulability < 1e-9
        if damping:
            assert law.damping_sq == pytest.approx(0.05**2, rel=1e-3)
            assert np.isfinite(tau).all() and np.abs(tau).max() < 300
        else:
            assert not (np.isfinite(tau).all() and np.abs(tau).max() < 300)


def test_se3_integral_removes_the_pose_error_a_constant_disturbance_leaves():
    """A constant disturbance torque τ_d = M(q₀) · 1 rad/s² (xarm6; its wrist is too light for
    a flat one): without K_i the pose settles off the target (by ~M⁻¹τ_d/K_p ≈ 0.01);
    with K_i = 200 (< K_p K_d = 2000) the error goes to zero."""
    final = {}
    for ki in (0.0, 200.0):
        gains = make_task_gains(natural_frequency=OMEGA, ki=ki, integral_limit=1.0)
        _, law = task_law("xarm6", "se3_inverse_dynamics", gains=gains)
        loop = ControlLoop(law)
        T_d = law.pose(Q0["xarm6"])
        z = np.zeros(6)
        model = RobotModel.from_builtin("xarm6")
        cfg = WorldConfig(str(builtin_urdf_path("xarm6")), joints=model.joint_names,
                          initial_positions=Q0["xarm6"],
                          disturbance=np.diag(model.mass_matrix(Q0["xarm6"])).tolist())
        with World(cfg) as w:
            run = run_task(w, loop, lambda t, T_d=T_d, z=z: (T_d, z, z), 4.0)
        final[ki] = np.abs(run.error[-1]).max()
    assert final[0.0] > 1e-3 and final[200.0] < 1e-5, final
    with pytest.raises(GainError, match="Routh-Hurwitz"):
        task_law("xarm6", "se3_inverse_dynamics",
                 gains=make_task_gains(natural_frequency=OMEGA, ki=3000.0))


# --------------------------------------------------------------------------- refusals
def test_task_law_refusals_name_the_problem():
    model = RobotModel.from_builtin("iiwa")
    with pytest.raises(ModelError, match="frame 'no_such_link' is not in the model"):
        make_law("task_inverse_dynamics", model, make_gains(7),
                 task=default_task_config(model, "no_such_link"))
    with pytest.raises(GainError, match=r"task.kp has 4 values; give 1 or 6"):
        make_task_gains(kp=[1, 2, 3, 4])
    with pytest.raises(GainError, match="task.kv.*not positive"):
        make_task_gains(kv=[1, 1, 1, 0, 1, 1])
    pendulum = RobotModel.from_builtin("pendulum")
    with pytest.raises(ModelError, match="only 1 joints"):
        make_law("task_inverse_dynamics", pendulum, make_gains(1),
                 task=default_task_config(pendulum, "tip"))


@pytest.mark.parametrize(("change", "message"), [
    ({"task_frame": "nope"}, "frame 'nope' is not in the model"),
    ({"task_frame": 3}, "task_frame must be a string"),
    ({"orientation_error": "rpy"}, "orientation_error must be one of 'axis_angle', 'euler_zyx'"),
    ({"task.euler_method": 3}, "task.euler_method must be [1, 2]"),
    ({"task.error_frame": "tool"}, "task.error_frame must be one of 'base', 'ee'"),
    ({"task.kp": [1.0] * 4, "task.natural_frequency": 0.0}, "task.kp has 4 values"),
    ({"task.natural_frequency": -1.0}, "task.natural_frequency must be ≥ 0 (rad/s), got -1.0"),
    ({"task.posture": [0.0] * 3}, "task.posture"),
    ({"task.nullspace_kp": -1.0}, "task.nullspace_kp must be ≥ 0"),
    ({"task.damping": -0.1}, "task.damping must be ≥ 0, got -0.1"),
    ({"controller": "se3_inverse_dynamics", "task.ki": 1e4}, "Routh-Hurwitz"),
    ({"task.kv": "fast"}, "task.kv must be a number or a list of numbers"),
])
def test_task_settings_are_validated_whatever_the_law(change, message):
    """Checked even while a joint law runs, so a later switch to a task law cannot fail."""
    from motion_control.core import settings

    model = RobotModel.from_builtin("iiwa")
    values = {"controller": "inverse_dynamics", **change}
    with pytest.raises(MotionControlError, match=re.escape(message)):
        settings.build(model, values)
    assert settings.build(model, {"controller": "task_inverse_dynamics"}).law.name == \
        "task_inverse_dynamics"


# --------------------------------------------------------------------------- pinned formulas
def test_task_pd_gravity_is_the_analytic_jacobian_transpose_law_with_euler_angles():
    """τ = J_aᵀ(K_p e − K_v ẋ) + g(q) with J_a = ∂[p; φ(R)]/∂q by finite differences and
    euler method 1 (e = x_d − x): B ≠ I here, so B for Bᵀ is caught."""
    model, law = task_law("xarm6", "task_pd_gravity", ("euler_zyx", 1, "base"),
                          gains=make_task_gains(kp=[30.0, 40.0, 50.0, 6.0, 7.0, 8.0],
                                                kv=[3.0, 4.0, 5.0, 0.6, 0.7, 0.8]))
    q = Q0["xarm6"] + np.array([0.1, -0.2, 0.15, 0.3, -0.25, 0.2])
    v = np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2])

    def x(qq):
        Tq = model.frame_placement(qq, law.task.frame)
        return np.concatenate((Tq.translation, euler_zyx(Tq.rotation)))

    h = 1e-6
    Ja = np.column_stack([(x(q + h * np.eye(6)[i]) - x(q - h * np.eye(6)[i])) / (2 * h)
                          for i in range(6)])
    x_d = x(q) + np.array([0.02, -0.03, 0.01, 0.2, -0.1, 0.15])
    T_d = pin.SE3(rotation_zyx(x_d[3:]), x_d[:3])
    z = np.zeros(6)
    tau = law.torque(q, v, T_d, z, z, 0.0)
    g = law.task.gains
    expected = Ja.T @ (g.kp * (x_d - x(q)) - g.kv * (Ja @ v)) + model.gravity(q)
    np.testing.assert_allclose(tau, expected, atol=1e-6)


def test_se3_integral_at_the_routh_hurwitz_boundary_is_refused():
    """K_i = K_p K_v exactly is marginal (a pole pair on the imaginary axis): refused."""
    kp, kv = 100.0, 20.0
    with pytest.raises(GainError, match="Routh-Hurwitz"):
        task_law("xarm6", "se3_inverse_dynamics",
                 gains=make_task_gains(kp=kp, kv=kv, ki=kp * kv))
    task_law("xarm6", "se3_inverse_dynamics", gains=make_task_gains(kp=kp, kv=kv,
                                                                     ki=0.99 * kp * kv))


def test_a_6dof_arm_near_a_singularity_runs_the_damped_inverse_with_no_posture_term():
    """xarm6 near its wrist singularity: y = Jᵀ(J Jᵀ + λ² I)⁻¹ (a − J̇q̇), λ² = λ_max²(1 −
    w/w₀)², and nothing else (a 6-DoF arm has no null space to hold a posture in)."""
    model, law = task_law("xarm6", "task_inverse_dynamics")
    q = Q0["xarm6"].copy()
    q[4] = 1e-3  # joint 5 near 0: the wrist axes line up
    v = np.array([0.1, -0.1, 0.2, 0.1, 0.05, -0.1])
    frame = law.task.frame
    J = model.frame_jacobian(q, frame)
    w = np.sqrt(np.linalg.det(J @ J.T))
    assert w < law.task.manipulability_threshold
    lam2 = law.task.damping**2 * (1 - w / law.task.manipulability_threshold) ** 2
    T_d = model.frame_placement(q, frame)
    z = np.zeros(6)
    tau = law.torque(q, v, T_d, z, z, 0.0)
    # at the target (e = 0), b = the orientation error's [p̈*; ω̇*]; J̇q̇ by finite differences
    h = 1e-6
    Jdot_v = (model.frame_jacobian(q + h * v, frame) - model.frame_jacobian(q - h * v, frame)) \
        @ v / (2 * h)
    V = J @ v  # [ṗ; ω]: J̇q̇ above is d/dt(J) q̇, the classical acceleration at q̈ = 0
    e, de, b = law.task.orientation.evaluate6(T_d, V, T_d, z, z, law.tkp, law.tkv)
    y = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), b - Jdot_v)
    np.testing.assert_allclose(tau, model.inverse_dynamics(q, v, y), atol=1e-6)


def test_a_task_integral_limit_of_zero_is_refused():
    with pytest.raises(GainError, match="task.integral_limit must be positive"):
        make_task_gains(integral_limit=0.0)


@pytest.mark.parametrize("orientation", ORIENTATIONS)
def test_task_pd_gravity_uses_the_rate_matrix_of_its_own_orientation_error(orientation):
    """τ = J_gᵀ [K_p e_p − K_v ṗ; Bᵀ(K_p e_R + K_v ė_R)] + g(q), ė_R = −B ω. Euler ZYX: B =
    −∂e_R/∂θ, the derivative of the representation's own error along a base-frame rotation of
    R (finite differences, R_d fixed), which for method 2 depends on R_d too. Axis-angle and
    quaternion: the seed's rate, ė_R the angular-velocity error, B = I (base) or Rᵀ (EE)."""
    model, law = task_law("xarm6", "task_pd_gravity", orientation,
                          gains=make_task_gains(kp=[30.0, 40.0, 50.0, 6.0, 7.0, 8.0],
                                                kv=[3.0, 4.0, 5.0, 0.6, 0.7, 0.8]))
    orient = law.task.orientation
    q = Q0["xarm6"] + np.array([0.1, -0.2, 0.15, 0.3, -0.25, 0.2])
    v = np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2])
    T = model.frame_placement(q, law.task.frame)
    T_d = pin.SE3(pin.exp3(np.array([0.3, -0.2, 0.25])) @ T.rotation,
                  T.translation + np.array([0.02, -0.03, 0.01]))
    z = np.zeros(6)

    def rotation_error(R):
        T_R = pin.SE3(R, T.translation)
        return orient.evaluate6(T_R, z, T_d, z, z, law.tkp, law.tkv)[0][3:]

    h = 1e-6
    B = -np.column_stack([(rotation_error(pin.exp3(h * np.eye(3)[k]) @ T.rotation)
                           - rotation_error(pin.exp3(-h * np.eye(3)[k]) @ T.rotation)) / (2 * h)
                          for k in range(3)])
    if orientation[0] != "euler_zyx":  # the seed's first-order rate
        B = np.eye(3) if orientation[2] == "base" else T.rotation.T
    J = model.frame_jacobian(q, law.task.frame)
    V = J @ v
    g = law.task.gains
    f_p = g.kp[:3] * (T_d.translation - T.translation) - g.kv[:3] * V[:3]
    f_R = g.kp[3:] * rotation_error(T.rotation) - g.kv[3:] * (B @ V[3:])
    expected = J.T @ np.concatenate((f_p, B.T @ f_R)) + model.gravity(q)
    np.testing.assert_allclose(law.torque(q, v, T_d, z, z, 0.0), expected, atol=1e-6)


def test_a_non_finite_task_reference_is_refused_naming_it():
    from motion_control.core.errors import StateError

    model, law = task_law("xarm6", "task_inverse_dynamics")
    loop = ControlLoop(law)
    q, z = Q0["xarm6"], np.zeros(6)
    T_bad = pin.SE3(np.eye(3), np.array([np.nan, 0.0, 0.5]))
    with pytest.raises(StateError, match="non-finite reference pose"):
        loop.step(q, z, T_bad, z, z, 0.001)
    with pytest.raises(StateError, match="non-finite reference twist"):
        loop.step(q, z, law.pose(q), np.full(6, np.inf), z, 0.001)


@pytest.mark.parametrize("orientation", ORIENTATIONS)
def test_the_3d_and_6d_orientation_errors_agree(orientation):
    """evaluate (3-D) and evaluate6's rotational half are one formula (the base-frame axis-angle
    and quaternion errors have a 6-D fast path of their own)."""
    orient = make_orientation_error(*orientation)
    rng = np.random.default_rng(11)
    for _ in range(5):
        R, R_d = pin.exp3(rng.normal(size=3)), pin.exp3(rng.normal(size=3) * 0.5)
        V, V_d, A_d = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
        kp, kv = rng.uniform(1, 5, 6), rng.uniform(1, 5, 6)
        T, T_d = pin.SE3(R, rng.normal(size=3)), pin.SE3(R_d, rng.normal(size=3))
        six = orient.evaluate6(T, V, T_d, V_d, A_d, kp, kv)
        three = orient.evaluate(R, V[3:], R_d, V_d[3:], A_d[3:], kp[3:], kv[3:])
        for a, b in zip(six, three, strict=True):
            np.testing.assert_allclose(a[3:], b, atol=1e-12)
