"""The Pinocchio model equals pybullet's plant, and C is the Christoffel factorisation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet as p
import pytest

from motion_control.core.errors import ModelError
from motion_control.core.model import Mismatch, RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from sim_bridge.world import World, WorldConfig

TOL = 1e-9


def random_states(model, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = pin.randomConfiguration(model.model)
        yield q, rng.normal(size=model.n) * 2, rng.normal(size=model.n) * 3


@pytest.mark.parametrize("robot", ["iiwa", "panda", "xarm6"])
def test_model_matches_pybullet_mass_matrix_and_inverse_dynamics(robot):
    full = RobotModel(RobotModel.from_builtin(robot).urdf)  # every movable joint, as pybullet
    with World(WorldConfig(str(builtin_urdf_path(robot)), joints=full.joint_names)) as w:
        assert w.joint_names == full.joint_names
        for q, v, a in random_states(full, 50, seed=1):
            M_b = np.array(p.calculateMassMatrix(w.body, q.tolist(), physicsClientId=w.client))
            tau_b = np.array(p.calculateInverseDynamics(
                w.body, q.tolist(), v.tolist(), a.tolist(), physicsClientId=w.client))
            np.testing.assert_allclose(full.mass_matrix(q), M_b, rtol=0, atol=TOL)
            np.testing.assert_allclose(full.inverse_dynamics(q, v, a), tau_b, rtol=0, atol=TOL)


@pytest.mark.parametrize(("robot", "fingers_held", "rtol", "tau_scale"),
                         [("iiwa", False, 0, 5.0), ("panda", False, 0, 5.0),
                          ("panda", True, 1e-3, 5.0), ("xarm6", False, 0, 0.5)])
def test_one_pybullet_step_accelerates_as_the_model_says(robot, fingers_held, rtol, tau_scale):
    """The plant is the model: (q̇₁ − q̇₀)/dt = M⁻¹(τ − h) after one semi-implicit Euler step.

    With every joint torque-controlled the agreement is to rounding. With the panda fingers held
    by pybullet's position motor (a stiff but compliant constraint) against the reduced model
    with the fingers rigid, it is to ~1e-5 relative; 1e-3 is asserted. The xarm6 wrist
    (4.5e-5 kg m²) gets smaller torques: pybullet caps joint speed at 100 rad/s.
    """
    model = RobotModel.from_builtin(robot)
    if not fingers_held:
        model = RobotModel(model.urdf)
    with World(WorldConfig(str(builtin_urdf_path(robot)), joints=model.joint_names)) as w:
        rng = np.random.default_rng(2)
        for q, v, _ in random_states(model, 20, seed=3):
            tau = rng.normal(size=model.n) * tau_scale
            w.reset(q, v)
            w.step(tau)
            _, v1 = w.true_state()
            acc = (v1 - v) / w.config.time_step
            np.testing.assert_allclose(acc, model.forward_dynamics(q, v, tau), rtol=rtol, atol=1e-7)


def test_panda_reduced_model_is_the_full_model_with_fingers_locked():
    panda = RobotModel.from_builtin("panda")
    assert panda.n == 7 and panda.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    assert set(panda.locked_positions) == {"panda_finger_joint1", "panda_finger_joint2"}
    full = RobotModel(panda.urdf)
    for q, v, a in random_states(panda, 10, seed=4):
        qf = np.concatenate([q, [0.0, 0.0]])
        vf, af = np.concatenate([v, [0, 0]]), np.concatenate([a, [0, 0]])
        np.testing.assert_allclose(panda.inverse_dynamics(q, v, a),
                                   full.inverse_dynamics(qf, vf, af)[:7], atol=1e-12)


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_mdot_minus_2c_is_skew_symmetric(robot):
    """xᵀ(Ṁ − 2C)x = 0, with Ṁ = dM/dt along q̇ by central differences."""
    model = RobotModel.from_builtin(robot)
    rng = np.random.default_rng(5)
    h = 1e-6
    for q, v, _ in random_states(model, 20, seed=6):
        M_dot = (model.mass_matrix(q + h * v) - model.mass_matrix(q - h * v)) / (2 * h)
        N = M_dot - 2 * model.coriolis_matrix(q, v)
        np.testing.assert_allclose(N + N.T, 0, atol=1e-6)
        x = rng.normal(size=model.n)
        assert abs(x @ N @ x) < 1e-6 * (1 + np.abs(M_dot).max())
        # and C q̇ + g is RNEA's bias: the factorisation is of the true h(q, q̇)
        np.testing.assert_allclose(model.coriolis_matrix(q, v) @ v + model.gravity(q),
                                   model.nonlinear_effects(q, v), atol=1e-10)


def test_limits_come_from_the_urdf(iiwa):
    np.testing.assert_array_equal(iiwa.effort_limit, np.full(7, 300.0))
    np.testing.assert_allclose(iiwa.upper[:2], [2.96705972839, 2.09439510239])
    np.testing.assert_array_equal(iiwa.velocity_limit, np.full(7, 10.0))


def test_joints_select_and_order(iiwa):
    sub = RobotModel(iiwa.urdf, joints=["lbr_iiwa_joint_2", "lbr_iiwa_joint_1"])
    assert sub.n == 2 and sub.joint_names == ["lbr_iiwa_joint_1", "lbr_iiwa_joint_2"]
    assert sub.user_order.tolist() == [1, 0]


def test_payload_mismatch_equals_the_plant_payload(iiwa):
    """A payload added to the model equals pybullet's changeDynamics payload (same point)."""
    heavy = iiwa.with_mismatch(Mismatch(payload_mass=2.0, payload_link="lbr_iiwa_link_7"))
    cfg = WorldConfig(str(builtin_urdf_path("iiwa")), payload_mass=2.0,
                      payload_link="lbr_iiwa_link_7")
    with World(cfg) as w:
        for q, v, a in random_states(iiwa, 10, seed=7):
            tau_b = p.calculateInverseDynamics(w.body, q.tolist(), v.tolist(), a.tolist(),
                                               physicsClientId=w.client)
            np.testing.assert_allclose(heavy.inverse_dynamics(q, v, a), tau_b, atol=1e-9)
            assert not np.allclose(iiwa.inverse_dynamics(q, v, a), tau_b, atol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"robot": "ur5"}, "unknown robot 'ur5'"),
        ({"robot": "iiwa", "joints": ["lbr_iiwa_joint_9"]}, "not in the URDF"),
        ({"robot": "iiwa", "joints": ["lbr_iiwa_joint_1", "lbr_iiwa_joint_1"]}, "twice"),
        ({"urdf_path": "/nonexistent/robot.urdf"}, "does not exist"),
        ({"robot_description": "<robot name='x'><link"}, "cannot parse the URDF"),
        ({"robot_description": "<robot name='x'><link name='a'/></robot>"},
         "has no movable joint"),
        ({}, "no model given"),
    ],
)
def test_model_refusals_name_the_problem(kwargs, message):
    with pytest.raises(ModelError, match=message):
        RobotModel.load(**kwargs)


def test_unknown_frame_and_bad_mismatch_are_refused(iiwa):
    with pytest.raises(ModelError, match="frame 'tool0' is not in the model"):
        iiwa.frame_placement(np.zeros(7), "tool0")
    with pytest.raises(ModelError, match="mass_scale must be a positive"):
        iiwa.with_mismatch(Mismatch(mass_scale=-1))
    with pytest.raises(ModelError, match="link 'gripper' is not a frame"):
        iiwa.with_mismatch(Mismatch(payload_mass=1, payload_link="gripper"))


def christoffel_coriolis(model, q, v, h=1e-6):
    """C_ij = Σ_k ½(∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i) q̇_k, from finite differences of M."""
    n = model.n
    dM = np.empty((n, n, n))  # dM[k] = ∂M/∂q_k
    for k in range(n):
        dq = np.zeros(n)
        dq[k] = h
        dM[k] = (model.mass_matrix(q + dq) - model.mass_matrix(q - dq)) / (2 * h)
    gamma = 0.5 * (np.transpose(dM, (1, 2, 0)) + np.transpose(dM, (1, 0, 2)) - dM)  # Γ_ijk
    return gamma @ v


@pytest.mark.parametrize("robot", ["iiwa", "panda"])
def test_coriolis_matrix_is_the_christoffel_one(robot):
    model = RobotModel.from_builtin(robot)
    for q, v, _ in random_states(model, 5, seed=8):
        np.testing.assert_allclose(model.coriolis_matrix(q, v), christoffel_coriolis(model, q, v),
                                   atol=1e-6)


def test_pd_plus_torque_uses_the_christoffel_coriolis_matrix(iiwa):
    """τ = K_p e + K_v ė + M(q)q̈_d + C(q, q̇)q̇_d + g(q) with C from M's derivatives (not Cᵀ)."""
    from motion_control.core.gains import make_gains
    from motion_control.core.laws import make_law

    g = make_gains(7, kp=50.0, kv=9.0)
    law = make_law("pd_plus", iiwa, g)
    rng = np.random.default_rng(9)
    for q, v, a_d in random_states(iiwa, 5, seed=10):
        q_d, v_d = q + rng.normal(size=7) * 0.1, rng.normal(size=7) * 2
        C = christoffel_coriolis(iiwa, q, v)
        expected = (g.kp * (q_d - q) + g.kv * (v_d - v) + iiwa.mass_matrix(q) @ a_d + C @ v_d
                    + iiwa.gravity(q))
        np.testing.assert_allclose(law.torque(q, v, q_d, v_d, a_d, 0.001), expected, atol=1e-5)


def test_world_injections_are_what_they_say(iiwa):
    """Friction, disturbance and effort limit act as τ_joint = clamp(τ) + τ_d − b q̇ − f_c sign(q̇);
    sensor noise is seeded and of the configured size."""
    urdf = str(builtin_urdf_path("iiwa"))
    q = np.array(BUILTIN_ROBOTS["iiwa"].home)
    v = np.array([0.5, -0.4, 0.3, 0.2, -0.6, 0.7, -0.8])
    tau = np.array([100.0, -400.0, 5.0, 350.0, 1.0, -2.0, 0.1])
    b, fc, td, lim = 0.8, 0.3, np.array([1.0, 2.0, -1.0, 0.5, 0.0, 0.1, -0.2]), 300.0
    cfg = WorldConfig(urdf, viscous_friction=b, coulomb_friction=fc, disturbance=td.tolist(),
                      effort_limit=lim)
    with World(cfg) as w:
        w.reset(q, v)
        w.step(tau)
        _, v1 = w.true_state()
        applied = np.clip(tau, -lim, lim)
        np.testing.assert_array_equal(w.state()[2], applied)  # measured effort: the actuator's
        expected = iiwa.forward_dynamics(q, v, applied + td - b * v - fc * np.sign(v))
        np.testing.assert_allclose((v1 - v) / 0.001, expected, rtol=0, atol=1e-7)
    noisy = [World(WorldConfig(urdf, initial_positions=q, position_noise=0.01,
                               velocity_noise=0.1, seed=3)) for _ in range(2)]
    try:
        a = np.array([noisy[0].state()[0] - q for _ in range(2000)])
        b2 = np.array([noisy[1].state()[0] - q for _ in range(2000)])
        np.testing.assert_array_equal(a, b2)  # seeded: the same noise twice
        assert a.std() == pytest.approx(0.01, rel=0.05) and abs(a.mean()) < 1e-3
    finally:
        for w in noisy:
            w.close()


def test_xarm6_impossible_urdf_inertias_are_zeroed_like_pybullet():
    """link2 and link3 of the xarm6 URDF break the triangle inequality of principal moments;
    pybullet zeroes them, so the model must too (else M differs by ~3e-2)."""
    model = RobotModel.from_builtin("xarm6")
    assert model.zeroed_inertias == ["joint2", "joint3"]
    assert RobotModel.from_builtin("iiwa").zeroed_inertias == []


def test_the_sim_refuses_a_urdf_with_no_joint_to_control(tmp_path):
    from sim_bridge.world import World, WorldConfig, loadable_urdf

    text, missing = loadable_urdf("<robot name='x'><link name='a'/></robot>")
    assert missing == []
    path = tmp_path / "x.urdf"
    path.write_text(text)
    with pytest.raises(ValueError, match="no movable"):
        World(WorldConfig(str(path)))
