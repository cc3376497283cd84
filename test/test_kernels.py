"""The compiled kernels against independent implementations: Pinocchio's log3 and quaternion,
NumPy's inverse, solve and determinant (the laws' own tests check the physics)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from motion_control.core import kernels

RNG = np.random.default_rng(5)


def rotations():
    """Random rotations, and ones near 0 and near π (log3's special branches)."""
    for _ in range(200):
        yield pin.exp3(RNG.normal(size=3))
    for theta in (0.0, 1e-9, 1e-6, 1e-3, np.pi - 1e-1, np.pi - 1e-2, np.pi - 1e-5, np.pi):
        axis = RNG.normal(size=3)
        yield pin.exp3(axis / np.linalg.norm(axis) * theta)


def test_log3_is_pinocchios():
    for R in rotations():
        np.testing.assert_allclose(kernels.log3(R), pin.log3(R), atol=1e-12)


def test_quaternion_vector_is_pinocchios_on_the_hemisphere_w_ge_0():
    for R in rotations():
        quat = pin.Quaternion(R)
        expected = np.array([quat.x, quat.y, quat.z]) * (1.0 if quat.w >= 0 else -1.0)
        np.testing.assert_allclose(kernels.quaternion_vector(R), expected, atol=1e-12)


def test_euler_rate_matrix_inverse_is_the_inverse():
    for _ in range(50):
        phi = np.array([RNG.uniform(-3, 3), RNG.uniform(-1.4, 1.4), RNG.uniform(-3, 3)])
        np.testing.assert_allclose(kernels.euler_zyx_rate_matrix_inverse(phi),
                                   np.linalg.inv(kernels.euler_zyx_rate_matrix(phi)), atol=1e-9)


@pytest.mark.parametrize("n", [6, 7])
def test_damped_solve_and_manipulability_are_numpys(n):
    for _ in range(50):
        J = RNG.normal(size=(6, n))
        b = RNG.normal(size=6)
        A = J @ J.T
        w = np.sqrt(np.linalg.det(A))
        x, w_k, lam2 = kernels.damped_solve(A, b, 0.0, 0.05)  # threshold 0: never damped
        assert lam2 == 0.0 and w_k == pytest.approx(w, rel=1e-9)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-8, atol=1e-10)
        x, _, lam2 = kernels.damped_solve(A, b, 2 * w, 0.05)  # below the threshold: damped
        assert lam2 == pytest.approx(0.05**2 * 0.25)
        np.testing.assert_allclose(x, np.linalg.solve(A + lam2 * np.eye(6), b), rtol=1e-8,
                                   atol=1e-10)


def test_a_singular_matrix_has_manipulability_0_and_an_undamped_solve_is_not_finite():
    J = np.zeros((6, 7))
    J[:5, :5] = np.eye(5)  # rank 5
    w, _, ok = kernels.manipulability(J @ J.T)
    assert w == 0.0 and not ok
    x, _, _ = kernels.damped_solve(J @ J.T, np.ones(6), 0.0, 0.05)
    assert not np.isfinite(x).all()


def test_products_are_numpys():
    A, B, x = RNG.normal(size=(6, 7)), RNG.normal(size=(7, 7)), RNG.normal(size=7)
    np.testing.assert_allclose(kernels.matvec(A, x), A @ x, atol=1e-12)
    np.testing.assert_allclose(kernels.tmatvec(A, x[:6]), A.T @ x[:6], atol=1e-12)
    np.testing.assert_allclose(kernels.a_at(A), A @ A.T, atol=1e-12)
    np.testing.assert_allclose(kernels.a_b_at(A, B), A @ B @ A.T, atol=1e-11)
    R, S = pin.exp3(RNG.normal(size=3)), pin.exp3(RNG.normal(size=3))
    np.testing.assert_allclose(kernels.rt_mul(R, S), R.T @ S, atol=1e-12)



def test_the_sim_and_the_tools_never_import_numba():
    """Only what steps a law loads numba (~0.3 s, ~60 MB): the sim node (it steps pybullet,
    not a law) and the bag tools import the model and the core's trajectories without it."""
    code = """
import sys
import sim_bridge.node, sim_bridge.closed_loop
import motion_control.cli.record, motion_control.cli.report, motion_control.cli.replay
import motion_control.cli.send_trajectory
from motion_control.core.model import RobotModel
from motion_control.core.trajectory import JointTrajectory, Reference
model = RobotModel.from_builtin("iiwa")
model.gravity(model.lower * 0)
print("numba" in sys.modules)
"""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["False"], out.stdout


def strided(x: np.ndarray) -> np.ndarray:
    """x (n,) as a non-contiguous view of the same values."""
    wide = np.empty(2 * x.size)
    wide[::2] = x
    return wide[::2]


def test_joint_acceleration_is_numpys_bit_for_bit_in_any_layout():
    """y = q̈_d + K_v (q̇_d − q̇) + K_p (q_d − q) as NumPy computes it (the same rounding, so
    inverse dynamics' torques are unchanged), for contiguous and strided arrays alike."""
    for _ in range(50):
        q, v, qd, vd, ad, kp, kv = (RNG.normal(size=7) * 10 for _ in range(7))
        expected = ad + kv * (vd - v) + kp * (qd - q)
        for args in ((q, v, qd, vd, ad, kp, kv), tuple(strided(x) for x in (q, v, qd, vd, ad,
                                                                            kp, kv))):
            out = np.full(7, np.nan)
            kernels.joint_acceleration(*args, out)
            assert np.array_equal(out, expected)


def test_clamp_check_clamps_and_tells_each_case():
    limit = np.array([10.0, 20.0, np.inf])
    v = np.zeros(3)
    out = np.empty(3)
    assert kernels.clamp_check(np.array([9.0, -20.0, 1e300]), v, limit, 1.0, out) == 0
    assert out.tolist() == [9.0, -20.0, 1e300]  # at the limit is not clamped
    code = kernels.clamp_check(np.array([11.0, -25.0, 0.0]), v, limit, 1.0, out)
    assert code == kernels.CLAMPED and out.tolist() == [10.0, -20.0, 0.0]
    for bad in (np.nan, np.inf, -np.inf):
        assert kernels.clamp_check(np.array([0.0, 0.0, bad]), v, limit, 1.0,
                                   out) == kernels.NOT_FINITE
    code = kernels.clamp_check(np.zeros(3), np.array([0.0, -1.5, 0.0]), limit, 1.0, out)
    assert code == kernels.FAST
    code = kernels.clamp_check(strided(np.array([0.0, 30.0, 0.0])), strided(np.full(3, 2.0)),
                               limit, 1.0, out)
    assert code == kernels.CLAMPED | kernels.FAST


def test_the_joint_step_kernels_have_one_signature_and_compile_nothing_new():
    """They are compiled for arrays of any layout: a call with other arrays uses that one
    specialization (never a compile in the loop) or is refused."""
    kernels.compile_all()
    for name in ("joint_acceleration", "clamp_check"):
        assert len(getattr(kernels, name).signatures) == 1
    x = strided(np.ones(7))
    kernels.joint_acceleration(x, x, x, x, x, x, x, np.empty(7))
    kernels.clamp_check(x, x, x, 1.0, np.empty(7))
    for name in ("joint_acceleration", "clamp_check"):
        assert len(getattr(kernels, name).signatures) == 1
    with pytest.raises(TypeError):
        kernels.clamp_check(np.ones(7, dtype=np.float32), x, x, 1.0, np.empty(7))


def test_after_load_a_task_law_step_loads_nothing_more():
    """The controller node calls warm.load(model) at start: afterwards a switch to any task law
    (here built as the controller builds it, at the arm's configuration, with a moving
    reference) runs code already in the process, no new compiled specialization."""
    code = """
import numpy as np
from motion_control.core import kernels, settings
from motion_control.core.laws import TASK_LAWS
from motion_control.core.model import RobotModel
from motion_control.core.task_trajectory import TaskPoint, TaskReference
from motion_control.core.warm import load
model = RobotModel.from_builtin("panda")
load(model)
steps = ("task_inverse_dynamics_acceleration", "task_pd_gravity_torque",
         "se3_inverse_dynamics_torque")
before = {k: len(getattr(kernels, k).signatures) for k in steps}
q = settings.reference_configuration(model) + 0.05
for name in TASK_LAWS:
    law = settings.build(model, {"controller": name, "orientation_error": "euler_zyx"}, q,
                         0.001).law
    T = law.pose(q)
    ref = TaskReference(T)
    quat = T.rotation  # the same orientation, 5 cm away, in 1 s
    import pinocchio as pin
    xyzw = pin.Quaternion(quat).coeffs()
    ref.start([TaskPoint(T.translation + 0.05, xyzw, time_from_start=1.0)], 0.0, 0.0)
    T_d, V_d, A_d = ref.sample(0.5)
    law.torque(q, np.full(model.n, 0.1), T_d, V_d, A_d, 0.001)
print(before == {k: len(getattr(kernels, k).signatures) for k in steps}, min(before.values()))
"""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["True", "1"], out.stdout
