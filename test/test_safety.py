"""Safe by default: derived gains hold every arm, the sampled-loop check agrees with pybullet on
both sides of its bound, the divergence guard trips on run-aways and not on hard moves."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from motion_control.core import settings
from motion_control.core.errors import GainError, MotionControlError
from motion_control.core.gains import make_gains
from motion_control.core.guard import WINDOW
from motion_control.core.laws import JOINT_LAWS, TASK_LAWS, make_law
from motion_control.core.loop import ControlLoop
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from motion_control.core.stability import spectral_radius
from sim_bridge.world import World, WorldConfig

H = 1e-3
START = {name: list(BUILTIN_ROBOTS[name].home) for name in ("iiwa", "panda", "xarm6")}
MODELS = {name: RobotModel.from_builtin(name) for name in START}


def world(name: str, q0, **kw) -> World:
    m = MODELS.get(name) or RobotModel.from_builtin(name)
    return World(WorldConfig(str(builtin_urdf_path(name)), joints=m.joint_names,
                             initial_positions=list(q0), effort_limit="urdf", **kw))


def simulate(name, loop, q_d, seconds, delay=0, q0=None, **world_kw):
    """Run loop against pybullet with a constant joint reference; (q, v) (K, n) and the step
    at which the guard tripped (None)."""
    q0 = np.array(START[name] if q0 is None else q0)
    qs, vs, trip = [], [], None
    with world(name, q0, **world_kw) as w:
        n = w.n
        held = np.zeros(n)
        for k in range(int(seconds / H)):
            q, v = w.true_state()
            tau = loop.step(q, v, q_d, np.zeros(n), np.zeros(n), H)
            if trip is None and loop.guard.reason:
                trip = k
            w.step(held if delay else tau)
            held = tau
            qs.append(q)
            vs.append(v)
    return np.array(qs), np.array(vs), trip


# ----------------------------------------------------------------- defaults hold every arm
@pytest.mark.parametrize("law", JOINT_LAWS)
@pytest.mark.parametrize("robot", sorted(START))
def test_with_only_the_law_named_every_joint_law_holds_a_move_on_every_arm(robot, law):
    m = MODELS[robot]
    q0 = np.array(START[robot])
    built = settings.build(m, {"controller": law}, q=q0)
    loop = ControlLoop(built.law, built.effort_limit)
    q_d = q0 + 0.15
    # pid's integral is slow by design (K_i = ω³ M̄ / 27): it removes the gravity error in ~10 s
    qs, vs, trip = simulate(robot, loop, q_d, 10.0 if law == "pid" else 4.0)
    assert trip is None, loop.guard.reason
    q = qs[-1]
    assert np.abs(vs[-200:]).max() < 0.05  # at rest
    if law == "pd":  # the seed: a steady error under gravity, e = K_p⁻¹ g(q)
        np.testing.assert_allclose(q_d - q, m.gravity(q) / built.law.kp, atol=1e-3)
        assert np.abs(q_d - q).max() > 1e-3  # really a gravity error, not exact
    else:
        assert np.abs(q_d - q).max() < 0.01


@pytest.mark.parametrize("law", TASK_LAWS)
@pytest.mark.parametrize("robot", sorted(START))
def test_with_only_the_law_named_every_task_law_regulates_a_pose_step(robot, law):
    m = MODELS[robot]
    q0 = np.array(START[robot])
    built = settings.build(m, {"controller": law}, q=q0)
    loop = ControlLoop(built.law, built.effort_limit)
    built.law.hold_posture(q0)
    T0 = m.frame_placement(q0, built.law.task.frame)
    T_d = pin.SE3(T0.rotation @ pin.exp3(np.array([0.0, 0.2, 0.0])),
                  T0.translation + np.array([0.05, 0.0, -0.03]))
    z = np.zeros(6)
    # the derived task_pd_gravity gains ring slowly (lightly damped coupled modes): 12.5 s
    seconds = 12.5 if law == "task_pd_gravity" else 5.0
    with world(robot, q0) as w:
        for _ in range(int(seconds / H)):
            q, v = w.true_state()
            w.step(loop.step(q, v, T_d, z, z, H))
        q, v = w.true_state()
    assert loop.guard.reason is None
    T = m.frame_placement(q, built.law.task.frame)
    assert np.linalg.norm(T.translation - T_d.translation) < 1e-3
    assert np.linalg.norm(pin.log3(T.rotation.T @ T_d.rotation)) < 0.01


def test_pid_laws_run_with_no_gain_given_and_are_hurwitz():
    m = MODELS["iiwa"]
    built = settings.build(m, {"controller": "pid_inverse_dynamics"}, q=np.array(START["iiwa"]))
    g = built.law
    assert np.all(g.ki > 0) and np.all(g.ki < g.kp * g.kv)  # Routh–Hurwitz
    # the derived K_i puts a double real pole at −ω/3: s³ + 2ω s² + ω² s + (4/27) ω³
    omega = 20.0
    roots = np.roots([1.0, g.kv[0], g.kp[0], g.ki[0]])
    np.testing.assert_allclose(np.sort(roots.real), [-4 * omega / 3, -omega / 3, -omega / 3],
                               rtol=1e-5)
    assert settings.build(m, {"controller": "pid"}, q=np.array(START["iiwa"])).law.ki.min() > 0


def test_pd_defaults_scale_with_each_joints_free_inertia():
    m = MODELS["panda"]
    q0 = np.array(START["panda"])
    law = settings.build(m, {"controller": "pd"}, q=q0).law
    free = 1.0 / np.diag(np.linalg.inv(m.mass_matrix(q0)))
    np.testing.assert_allclose(law.kp, 400.0 * free)
    np.testing.assert_allclose(law.kv, 40.0 * free)


# ----------------------------------------------------------------- the check against pybullet
def _diverges(qs, e0) -> bool:
    return bool(np.abs(qs[-100:]).max() > 10 * e0 or not np.isfinite(qs).all())


@pytest.mark.parametrize("delay", [0, 1])
def test_the_check_is_exact_for_inverse_dynamics_on_both_sides_of_the_bound(delay):
    """Computed torque on the iiwa (plant = model): ρ(Φ) < 1 exactly where pybullet's loop
    stays bounded, a few percent either side of the bound. (The pendulum URDF will not do:
    its tip has no inertial, which pybullet reads as 1 kg and Pinocchio as none.)"""
    kp = 400.0
    lo, hi = 0.0, 4000.0  # the bound on K_v at margin 1, by bisection on the check itself
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if spectral_radius([[kp]], [[mid]], None, H, delay) < 1 else (lo, mid)
    bound = lo
    if delay == 0:  # the closed form for semi-implicit Euler: h K_v < 2 − h² K_p / 2
        assert bound == pytest.approx(2 / H - H * kp / 2, rel=1e-9)
    m = MODELS["iiwa"]
    q0 = np.array(START["iiwa"])
    for factor in (0.97, 1.03):
        law = make_law("inverse_dynamics", m, make_gains(7, kp=kp, kv=bound * factor))
        loop = ControlLoop(law, np.full(7, np.inf))
        qs, _, _ = simulate("iiwa", loop, q0 + 0.01, 1.0, delay=delay)
        assert _diverges(qs - q0 - 0.01, 0.01) == (factor > 1), (delay, factor, bound)


def test_the_check_agrees_with_pybullet_for_pd_on_the_iiwa_wrist():
    """PD (the linearisation, not exact): sweep K_v of joint 7 across the check's bound."""
    m = MODELS["iiwa"]
    q0 = np.array(START["iiwa"])
    base = settings.build(m, {"controller": "pd"}, q=q0).law

    def rho(kv7):
        kv = base.kv.copy()
        kv[6] = kv7
        law = make_law("pd", m, make_gains(7, kp=base.kp, kv=kv))
        from motion_control.core.stability import law_loops, worst
        return worst(law_loops(law, q0)[0], H, 1.0)[0], law

    lo, hi = 0.0, 5.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rho(mid)[0] < 1 else (lo, mid)
    for factor, unstable in ((0.9, False), (1.1, True)):
        r, law = rho(lo * factor)
        assert (r >= 1) == unstable
        loop = ControlLoop(law, m.effort_limit)
        # delay 1 is the worst case the check takes at this bound? run the delay it chose
        worst_delay = max((spectral_radius(*_mats(law, q0), H, d), d) for d in (0, 1))[1]
        qs, _, _ = simulate("iiwa", loop, q0 + 0.01, 3.0, delay=worst_delay)
        assert _diverges(qs[:, 6] - q0[6] - 0.01, 0.01) == unstable, (factor, lo)


def _mats(law, q):
    from motion_control.core.stability import law_loops
    loop = law_loops(law, q)[0]
    return loop.matrices(loop.gains)


def test_an_unstable_gain_is_refused_naming_joint_gain_and_bound():
    m = MODELS["iiwa"]
    with pytest.raises(GainError, match=r"kv\[6\] = 20 on lbr_iiwa_joint_7 \(inertia "
                                        r"0\.000\d+ kg m²\) makes the sampled loop unstable at "
                                        r"a 1 ms period.*kv\[6\] must be below 0\.\d+"):
        settings.build(m, {"controller": "pd", "kv": [0, 0, 0, 0, 0, 0, 20.0]},
                       q=np.array(START["iiwa"]))


def test_a_joint_whose_gains_are_all_too_large_is_told_by_how_much_to_scale_them():
    """lbr_iiwa_joint_7 (inertia ~1e-3 kg m²) with kp = 1e4 and kv = 40: kp h²/I and kv h/I
    are far beyond the sampled loop's bounds, so lowering either alone cannot make it stable.
    The refusal names both gains and a common factor, and the factor is right: the gains times
    0.9 of it are accepted, times 1.1 of it refused. Both were given, the other joints' gains
    derived: the refusal does not call them derived (it did, gain by name, not by entry)."""
    m = MODELS["iiwa"]
    q0 = np.array(START["iiwa"])

    def pd(scale: float) -> dict:
        return {"controller": "pd", "kp": [0.0] * 6 + [1e4 * scale],
                "kv": [0.0] * 6 + [40.0 * scale]}

    with pytest.raises(GainError) as refused:
        settings.build(m, pd(1.0), q=q0)
    text = str(refused.value)
    found = re.search(r"kp\[6\] = 1e\+04, kv\[6\] = 40 on lbr_iiwa_joint_7 make the sampled "
                      r"loop unstable at a 1 ms period .*: scale them by less than ([0-9.e+-]+) "
                      r"\(kp\[6\] < ([0-9.e+-]+), kv\[6\] < ([0-9.e+-]+)\)$", text)
    assert found, text
    factor = float(found.group(1))
    assert 0 < factor < 1
    assert float(found.group(2)) == pytest.approx(1e4 * factor, rel=5e-3)
    assert float(found.group(3)) == pytest.approx(40.0 * factor, rel=5e-3)
    assert "derived" not in text
    settings.build(m, pd(0.9 * factor), q=q0)  # the advice, followed: accepted
    with pytest.raises(GainError, match=r"lbr_iiwa_joint_7"):
        settings.build(m, pd(1.1 * factor), q=q0)


def test_a_refusal_calls_a_gain_derived_only_where_its_entry_was():
    """kp[0] given, kv[0] derived from a natural frequency far too high: the refusal names
    kv[0] and says it was derived, and what to change."""
    with pytest.raises(GainError, match=r"kv\[0\] = .* on lbr_iiwa_joint_1 .*\(kv was derived "
                                        r"from the bandwidth: lower the natural frequency or set "
                                        r"kv\)"):
        settings.build(MODELS["iiwa"], {"controller": "pd", "kp": [1e4] + [0.0] * 6,
                                        "natural_frequency": 3000.0},
                       q=np.array(START["iiwa"]))


def test_stability_margin_zero_turns_the_check_off_and_a_bad_margin_is_refused():
    m = MODELS["iiwa"]
    q0 = np.array(START["iiwa"])
    with pytest.raises(GainError):
        settings.build(m, {"controller": "pd", "kv": 20.0}, q=q0)
    settings.build(m, {"controller": "pd", "kv": 20.0, "stability_margin": 0.0}, q=q0)
    with pytest.raises(settings.SettingsError, match="stability_margin must be >= 1"):
        settings.build(m, {"stability_margin": 0.5})


@pytest.mark.parametrize(("values", "message"), [
    ({"loop_period": -0.001}, "loop_period must be > 0"),
    ({"loop_period": "fast"}, "loop_period must be a number"),
    ({"task.method1_rates": "euler"}, "task.method1_rates must be one of 'analytic', 'numerical'"),
    ({"kv": [1.0, 1.0, -1.0, 1.0, 1.0, 1.0, 1.0]},
     r"kv\[2\] must be ≥ 0 \(N·m·s/rad or 1/s\), got -1.0"),
    ({"natural_frequency": [20.0, 0.0, 20.0, 20.0, 20.0, 20.0, 20.0]},
     r"natural_frequency\[1\] = 0 is not positive"),
])
def test_bad_values_of_the_new_parameters_are_refused_naming_them(values, message):
    with pytest.raises(MotionControlError, match=message):
        settings.build(MODELS["iiwa"], values)


def test_a_slower_measured_period_is_checked_at_that_period():
    """The same gains pass at 1 ms and are refused at a 10 ms state period."""
    m, q0 = MODELS["iiwa"], np.array(START["iiwa"])
    settings.build(m, {"controller": "inverse_dynamics", "natural_frequency": 60.0}, q=q0)
    with pytest.raises(GainError, match="at a 10 ms period"):
        settings.build(m, {"controller": "inverse_dynamics", "natural_frequency": 60.0}, q=q0,
                       period=0.01)


# ----------------------------------------------------------------- the divergence guard
def test_a_saturating_one_radian_shoulder_step_under_inverse_dynamics_does_not_trip():
    m = MODELS["iiwa"]
    q0 = np.array(START["iiwa"])
    built = settings.build(m, {"controller": "inverse_dynamics"}, q=q0)
    loop = ControlLoop(built.law, built.effort_limit)
    q_d = q0 + np.array([0, 1.0, 0, 0, 0, 0, 0])
    qs, _, trip = simulate("iiwa", loop, q_d, 1.5)
    assert loop.saturations > 10  # it is a saturating move
    assert trip is None, loop.guard.reason
    assert np.abs(qs[-1] - q_d).max() < 1e-3


@pytest.mark.parametrize("case", ["payload", "unstable_gain"])
def test_a_run_away_trips_the_guard_before_any_joint_passes_its_velocity_limit(case):
    m = MODELS["iiwa"]
    q0 = np.array(START["iiwa"])
    if case == "payload":  # 100 kg the model lacks: the arm cannot hold it
        values, world_kw = {"controller": "inverse_dynamics"}, {
            "payload_mass": 100.0, "payload_link": "lbr_iiwa_link_7"}
    else:  # a wrist K_v the check refuses, forced through with the check off
        values, world_kw = {"controller": "pd", "kv": [0, 0, 0, 0, 0, 0, 2.0],
                            "stability_margin": 0.0}, {}
    built = settings.build(m, values, q=q0)
    loop = ControlLoop(built.law, built.effort_limit)
    _, vs, trip = simulate("iiwa", loop, q0, 1.0, **world_kw)
    assert trip is not None
    assert trip * H < 0.35  # documented: within 0.35 s here (speed or no-progress rule)
    before = np.abs(vs[:trip]).max(axis=0)
    assert np.all(before <= m.velocity_limit), before


def test_the_guard_window_rule_trips_on_saturation_without_progress():
    from motion_control.core.guard import DivergenceGuard
    g = DivergenceGuard(np.full(2, 10.0))
    g.start()
    steps = int(round(WINDOW / H))
    for _ in range(steps - 1):
        assert not g.observe(True, H)
    assert g.observe(True, H)
    assert g.close_window(0.5, 0.5)  # saturated all along, the arm no closer
    assert "got no closer to the reference (0.5 -> 0.5)" in g.reason
    g.reset()
    g.start()
    for _ in range(steps):
        g.observe(True, H)
    assert not g.close_window(0.5, 0.4)  # saturated, but closing in
    g.reset()
    g.start()
    for _ in range(steps):
        g.observe(False, H)
    assert not g.close_window(0.5, 0.6)  # no closer, but not saturated: a hard move
    g.reset()
    g.start()
    for k in range(steps):
        g.observe(k % 2 == 0, H)
    assert not g.close_window(0.5, 0.6)  # saturated in half the steps only: below 90 %
    free = DivergenceGuard(np.array([0.0, 10.0]))  # a URDF velocity limit of 0: none
    assert free.free == 10.0
    free.check_speed(np.array([50.0, 0.0]))
    assert free.reason is None
    g.reset()
    g.check_speed(np.array([9.9, -9.9]))
    assert g.reason is None  # below the limit
    g.check_speed(np.array([0.0, -10.5]))
    assert "joint index 1 moves at -10.5 rad/s" in g.reason  # falling: a hard move, not a run-away
