"""ControllerCore in-process: every behaviour of the controller node without DDS.

The plant, where one is needed, is the real pybullet World the sim node wraps; torques are
checked against closed forms built from M(q), C(q, q̇), g(q), never against the law code.
The process tests (test_ros_*.py) keep what needs DDS: discovery, QoS, remapping, namespaces,
kills and the lockstep protocol between processes.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pinocchio as pin
import pytest

from motion_control.core.controller import (
    ERROR,
    LOCKSTEP_DEAD,
    OK,
    PERIOD_SAMPLES,
    WARN,
    WATCHDOG_PERIOD,
    ControllerCore,
)
from motion_control.core.model import Mismatch, RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from motion_control.core.task_trajectory import TaskPoint
from motion_control.core.trajectory import Point
from sim_bridge.world import World, WorldConfig

from conftest import Log

IIWA = BUILTIN_ROBOTS["iiwa"]
JOINTS = list(IIWA.joints)
Q0 = np.array(IIWA.home)
H = 1e-3




class Clock:
    """The watchdog's wall clock, moved by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.from_builtin("iiwa")


def make_core(model, clock=None, **values) -> ControllerCore:
    return ControllerCore(model, values, Log(), clock or Clock())


def state(core, q, v, t):
    """on_state with the iiwa's names in a shuffled order (the core must not care)."""
    order = [3, 0, 6, 1, 5, 2, 4]
    names = [JOINTS[i] for i in order]
    return core.on_state(names, [float(q[i]) for i in order], [float(v[i]) for i in order], t)


class Plant:
    """The pybullet iiwa in closed loop with a core: state → command → one step."""

    def __init__(self, core: ControllerCore, q0=Q0, **kw) -> None:
        self.core = core
        self.world = World(WorldConfig(str(builtin_urdf_path("iiwa")), joints=JOINTS,
                                       initial_positions=list(q0), **kw))

    def run(self, seconds: float, clock: Clock | None = None) -> None:
        for _ in range(int(round(seconds / self.world.config.time_step))):
            q, v, _ = self.world.state_lists()
            tau = self.core.on_state(JOINTS, q, v, self.world.time)
            assert tau is not None, self.core.log.lines[-3:]
            self.world.step_checked(np.asarray(tau))
            if clock is not None:
                clock.t += self.world.config.time_step

    def q(self) -> np.ndarray:
        return self.world.true_state()[0]

    def close(self) -> None:
        self.world.close()


# --------------------------------------------------------------------------- the laws' torques
def closed_form(model, name, kp, kv, ki, q, v, q_d, v_d, a_d, integral):
    """τ of each joint law from M, C, g (model functions), as the lecture writes it."""
    e, de = q_d - q, v_d - v
    M, C, g = model.mass_matrix(q), model.coriolis_matrix(q, v), model.gravity(q)
    if name == "pd":
        return kp * e + kv * de
    if name == "pid":
        return kp * e + kv * de + ki * integral
    if name == "pd_feedforward":
        return (kp * e + kv * de + model.mass_matrix(q_d) @ a_d
                + model.coriolis_matrix(q_d, v_d) @ v_d + model.gravity(q_d))
    if name == "pd_gravity":
        return kp * e + kv * de + g
    if name == "pd_plus":
        return kp * e + kv * de + M @ a_d + C @ v_d + g
    if name == "inverse_dynamics":
        return M @ (a_d + kv * de + kp * e) + C @ v + g
    if name == "pid_inverse_dynamics":
        return M @ (a_d + kv * de + kp * e + ki * integral) + C @ v + g
    if name == "approximate_inverse_dynamics":  # mass_scale 0.5: M̂ = M/2, ĥ = h/2
        return 0.5 * (M @ (a_d + kv * de + kp * e) + C @ v + g)
    raise AssertionError(name)


@pytest.mark.parametrize("name", ["pd", "pid", "pd_feedforward", "pd_gravity", "pd_plus",
                                  "inverse_dynamics", "approximate_inverse_dynamics",
                                  "pid_inverse_dynamics"])
def test_every_joint_law_commands_its_closed_form_along_a_moving_reference(model, name):
    """Off the reference (e ≠ 0, ė ≠ 0) while it moves (q̇_d, q̈_d ≠ 0), the integral
    accumulating: the command (in ``joints`` order) is the lecture's formula."""
    kp, kv, ki = np.linspace(80, 140, 7), np.linspace(15, 25, 7), np.linspace(5, 11, 7)
    core = make_core(model, controller=name, kp=kp.tolist(), kv=kv.tolist(), ki=ki.tolist(),
                     integral_limit=10.0, stability_margin=0.0, natural_frequency=0.0,
                     **{"approximate.mass_scale": 0.5})
    state(core, Q0, np.zeros(7), 0.0)  # held from here
    goal = Q0 + np.array([0.4, -0.3, 0.2, 0.3, -0.2, 0.3, 0.5])
    assert core.on_trajectory(JOINTS, [Point(goal, (), (), 1.0)], 0.0) is None
    rng = np.random.default_rng(3)
    integral = np.zeros(7)
    checked = 0
    for k in range(1, 400):
        t = k * H
        q_d, v_d, a_d = core.reference.sample(t)
        q = q_d + rng.normal(0, 0.01, 7)
        v = v_d + rng.normal(0, 0.05, 7)
        integral += (q_d - q) * H
        cmd = state(core, q, v, t)
        tau = closed_form(model, name, kp, kv, ki, q, v, q_d, v_d, a_d, integral)
        np.testing.assert_allclose(cmd, tau[model.user_order], atol=1e-9, err_msg=name)
        checked += np.abs(v_d).max() > 1e-3 and np.abs(a_d).max() > 1e-3
    assert checked > 300


def test_the_effort_clamp_takes_each_joints_own_limit(model):
    """Unequal limits and a torque (35 N·m) between the smallest and the largest: each joint
    clamps to its own, and the step counts as saturated."""
    limit = np.array([40.0, 80.0, 30.0, 30.0, 20.0, 10.0, 50.0])
    core = make_core(model, controller="pd", effort_limit=limit.tolist(), kp=[1000.0] * 7,
                     kv=[1.0] * 7, stability_margin=0.0, natural_frequency=0.0)
    state(core, Q0, np.zeros(7), 0.0)
    cmd = state(core, Q0 - 0.035, np.zeros(7), H)  # K_p e = 35 N·m on every joint
    np.testing.assert_allclose(cmd, np.minimum(35.0, limit[model.user_order]))
    assert core.loop.saturations == 1
    cmd = state(core, Q0 - 0.005, np.zeros(7), 2 * H)  # 5 N·m: inside every limit
    np.testing.assert_allclose(cmd, 5.0)
    assert core.loop.saturations == 1
    cmd = state(core, Q0 + 0.035, np.zeros(7), 3 * H)  # −35 N·m: the lower limits
    np.testing.assert_allclose(cmd, -np.minimum(35.0, limit[model.user_order]))
    assert core.loop.saturations == 2
    with pytest.raises(ValueError, match="effort_limit must be 1 or 7 positive values"):
        core.loop.set_effort_limit([0.0] * 7)


@pytest.mark.parametrize("drop", [False, True])
def test_approximate_inverse_dynamics_drops_exactly_the_coriolis_term(model, drop):
    """drop_coriolis: τ = M y + g (no C q̇); else M y + C q̇ + g; at q̇ ≠ 0 they differ."""
    core = make_core(model, controller="approximate_inverse_dynamics", kp=[100.0] * 7,
                     kv=[20.0] * 7, natural_frequency=0.0, stability_margin=0.0,
                     **{"approximate.drop_coriolis": drop})
    state(core, Q0, np.zeros(7), 0.0)
    v = np.array([1.0, -0.8, 0.6, 1.0, -0.5, 0.7, 0.9])
    cmd = state(core, Q0, v, H)
    y = 20.0 * (0 - v)
    coriolis = model.coriolis_matrix(Q0, v) @ v
    expected = model.mass_matrix(Q0) @ y + model.gravity(Q0) + (0 if drop else coriolis)
    np.testing.assert_allclose(cmd, expected[model.user_order], atol=1e-9)
    assert np.abs(coriolis).max() > 0.5  # the term is not negligible here


# --------------------------------------------------------------------------- start, tracking
def test_before_the_first_state_everything_is_refused_with_the_reason(model):
    core = make_core(model)
    assert core.on_trajectory(JOINTS, [Point(Q0, (), (), 1.0)]) == "no /joint_states received yet"
    assert core.on_target("", pin.SE3.Identity()) == "no /joint_states received yet"
    assert core.watchdog() is None  # nothing to judge before states flow
    level, message, _ = core.diagnostics()
    assert (level, message) == (WARN, "waiting for /joint_states")


def test_default_core_holds_then_tracks_a_trajectory_to_its_goal_in_pybullet(model):
    core = make_core(model)
    plant = Plant(core)
    try:
        plant.run(0.2)
        np.testing.assert_allclose(plant.q(), Q0, atol=1e-4)  # holds the first state
        goal = Q0 + np.array([0.3, -0.2, 0.3, 0.3, -0.3, 0.3, 0.5])
        assert core.on_trajectory(JOINTS, [Point((Q0 + goal) / 2, (), (), 1.0),
                                           Point(goal, (), (), 2.0)]) is None
        errors = []
        for _ in range(25):
            plant.run(0.1)
            errors.append(np.abs(core.q_d - core.q).max())
        np.testing.assert_allclose(plant.q(), goal, atol=1e-3)
        assert max(errors) < 0.01  # computed torque tracks within 10 mrad
        assert core.stats["trajectories"] == 1 and core.diagnostics()[0] == OK
    finally:
        plant.close()


def test_a_trajectory_stamped_in_the_future_holds_until_its_stamp(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    goal = Q0 + 0.2
    assert core.on_trajectory(JOINTS, [Point(goal, (), (), 1.0)], stamp=0.5) is None
    np.testing.assert_allclose(core.reference.sample(0.4)[0], Q0)
    np.testing.assert_allclose(core.reference.sample(1.5)[0], goal)
    assert 0 < np.abs(core.reference.sample(1.0)[0] - Q0).max() < 0.2


# --------------------------------------------------------------------------- bad input
BAD_STATES = [
    ([], [], [], "lacks joints"),
    (JOINTS, [math.nan] + Q0.tolist()[1:], [0.0] * 7, "non-finite position at joint index 0"),
    (JOINTS, Q0.tolist(), [0.0] * 6 + [math.inf], "non-finite velocity at joint index 6"),
    (JOINTS, Q0.tolist()[:5], [0.0] * 7, "7 names, 5 positions, 7 velocities"),
    (["nobody"] * 7, Q0.tolist(), [0.0] * 7, "lacks joints"),
    (JOINTS + JOINTS[:1], Q0.tolist() + [0.0], [0.0] * 8, "names a joint twice"),
    (JOINTS, Q0.tolist(), [], "7 names, 7 positions, 0 velocities"),
]


@pytest.mark.parametrize(("names", "q", "v", "reason"), BAD_STATES)
def test_each_kind_of_bad_state_is_refused_naming_it_and_the_next_good_one_is_answered(
        model, names, q, v, reason):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    before = core.command.copy()
    assert core.on_state(names, q, v, H) is None
    assert core.stats["states_rejected"] == 1
    assert core.log.has("warning", reason), core.log.lines
    np.testing.assert_array_equal(core.command, before)  # nothing new to send
    assert state(core, Q0, np.zeros(7), 2 * H) is not None


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # 1e308 on purpose
def test_a_state_that_makes_the_torque_non_finite_is_refused(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    assert state(core, np.full(7, 1e308), np.zeros(7), H) is None
    assert core.log.has("warning", "not finite")
    assert core.on_state(JOINTS, Q0.tolist(), [0.0] * 7, math.nan) is None
    assert core.log.has("warning", "stamp nan is not finite")


def test_repeated_bad_input_is_logged_once_per_second_per_kind(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    for _ in range(50):
        core.on_state(["nobody"], [0.0], [0.0], H)
        core.on_state(JOINTS, [math.nan] * 7, [0.0] * 7, H)
    warnings = [m for lv, m in core.log.lines if lv == "warning"]
    assert len(warnings) == 2 and core.stats["states_rejected"] == 100


BAD_TRAJECTORIES = [
    ([], [], "no joint names"),
    (JOINTS, [], "no points"),
    (["nobody"], [Point([0.0], (), (), 1.0)], "nobody"),
    (JOINTS[:1] * 2, [Point([0.0, 0.0], (), (), 1.0)], "duplicate joint names"),
    (JOINTS, [Point([0.0] * 6, (), (), 1.0)], "positions has 6 values for 7 joint names"),
    (JOINTS, [Point([0.0] * 7, (), (), 2.0), Point([0.1] * 7, (), (), 1.0)],
     "strictly increasing"),
    (JOINTS, [Point([math.nan] * 7, (), (), 1.0)], "finite"),
    (JOINTS, [Point([0.0] * 7, [0.0], (), 1.0)], "velocities"),
]


@pytest.mark.parametrize(("names", "points", "reason"), BAD_TRAJECTORIES)
def test_each_kind_of_bad_trajectory_is_refused_whole_and_the_reference_goes_on(
        model, names, points, reason):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    goal = Q0 + 0.1
    assert core.on_trajectory(JOINTS, [Point(goal, (), (), 1.0)]) is None
    why = core.on_trajectory(names, points)
    assert why is not None and reason in why, why
    assert core.stats["trajectories_rejected"] == 1
    np.testing.assert_allclose(core.reference.sample(2.0)[0], goal)  # the first one goes on


# --------------------------------------------------------------------------- parameters
def test_a_refused_request_changes_nothing_not_even_monitor_every(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    before = core.describe()
    why = core.set_parameters({"monitor_every": 5, "kp": [1.0, 2.0]})
    assert why is not None and "kp has 2 values" in why
    assert core.monitor_every == 10 and core.describe() == before  # the default, unchanged
    assert core.set_parameters({"monitor_every": 5}) is None and core.monitor_every == 5


@pytest.mark.parametrize(("change", "reason"), [
    ({"controller": "pdd"}, "unknown controller 'pdd'"),
    ({"kp": "stiff"}, "kp must be a number or a list of numbers"),
    ({"kv": [20.0, 20.0, -1.0, 20.0, 20.0, 20.0, 20.0]}, "kv[2] must be ≥ 0"),
    ({"state_timeout": 0.0}, "state_timeout must be > 0"),
    ({"monitor_every": 0}, "monitor_every must be ≥ 1"),
    ({"monitor_every": 2.5}, "monitor_every must be an integer"),
    ({"robot": "panda"}, "robot is read-only"),
    ({"stale_command": "brake"}, "stale_command must be one of 'zero', 'gravity'"),
    ({"controller": "pd", "kv": [1.0] * 6 + [20.0]},
     "kv[6] = 20 on lbr_iiwa_joint_7"),  # the sampled-loop stability check
])
def test_each_kind_of_bad_parameter_is_refused_naming_it_and_the_law_runs_on(model, change,
                                                                            reason):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    law, before = core.law, core.describe()
    why = core.set_parameters(change)
    assert why is not None and reason in why, why
    assert core.law is law and core.describe() == before
    assert state(core, Q0, np.zeros(7), H) is not None


def test_a_switch_is_bumpless_and_a_space_switch_holds_the_measured_configuration(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    q = Q0 + 0.05
    state(core, q, np.zeros(7), H)
    assert core.set_parameters({"controller": "task_inverse_dynamics"}) is None
    state(core, q, np.zeros(7), 2 * H)
    T = model.frame_placement(q, IIWA.task_frame)
    assert core.q_d.isApprox(T, 1e-12)  # the task reference holds T(q), not T(q_d)
    assert np.linalg.norm(core.law.error) < 1e-12
    assert core.set_parameters({"controller": "pd_plus"}) is None
    state(core, q, np.zeros(7), 3 * H)
    np.testing.assert_allclose(core.q_d, q)  # back in joint space: the joints held at q


def test_monitor_every_marks_every_nth_command(model):
    core = make_core(model, monitor_every=3)
    due = []
    for k in range(9):
        state(core, Q0, np.zeros(7), k * H)
        due.append(core.monitor)
    assert due == [False, False, True] * 3


def test_the_measured_period_rechecks_the_gains_at_that_period(model):
    """States 10 ms apart: after PERIOD_SAMPLES of them the check runs at 10 ms, and a gain
    fine at 1 ms but not at 10 ms trips the safe hold with the reason."""
    core = make_core(model, controller="pd_gravity", natural_frequency=60.0)
    for k in range(PERIOD_SAMPLES + 2):
        state(core, Q0, np.zeros(7), k * 0.01)
    assert core.tripped is not None and "10 ms" in core.tripped, core.log.lines[-3:]
    calm = make_core(model, controller="pd_gravity", natural_frequency=5.0)
    for k in range(PERIOD_SAMPLES + 2):
        state(calm, Q0, np.zeros(7), k * 0.01)
    assert calm.tripped is None and "checked at 10 ms" in calm.describe()


# --------------------------------------------------------------------------- watchdog
def test_watchdog_zero_command_after_state_timeout_and_a_new_sim_is_taken_up(model):
    clock = Clock()
    core = make_core(model, clock)
    state(core, Q0, np.zeros(7), 5.0)
    for _ in range(int(0.1 / WATCHDOG_PERIOD)):
        clock.t += WATCHDOG_PERIOD
        assert core.watchdog() is None  # within state_timeout
    clock.t += 2 * WATCHDOG_PERIOD
    np.testing.assert_array_equal(core.watchdog(), np.zeros(7))
    assert core.stale and core.log.has("warning", "stale for")
    assert core.diagnostics()[:2] == (WARN, "stale /joint_states: safe command")
    # a new sim: its time starts again, the arm elsewhere: the core holds where it is now
    q1 = Q0 + 0.3
    assert state(core, q1, np.zeros(7), 0.0) is not None
    assert not core.stale and core.log.has("info", "states are back")
    np.testing.assert_allclose(core.q_d, q1)


def test_watchdog_gravity_command_is_g_of_the_last_state_clamped(model):
    clock = Clock()
    core = make_core(model, clock, stale_command="gravity")
    state(core, Q0, np.zeros(7), 0.0)
    cmd = None
    while cmd is None:
        clock.t += WATCHDOG_PERIOD
        cmd = core.watchdog()
    np.testing.assert_allclose(cmd, model.gravity(Q0)[model.user_order], atol=1e-12)


def test_a_late_watchdog_tick_judges_nothing(model):
    """A tick more than 3 periods after the last means this process stalled: no verdict."""
    clock = Clock()
    core = make_core(model, clock)
    state(core, Q0, np.zeros(7), 0.0)
    core.watchdog()
    clock.t += 0.5  # a stall of the whole process
    assert core.watchdog() is None and not core.stale
    clock.t += WATCHDOG_PERIOD
    assert core.watchdog() is not None  # the next regular tick judges the age


def test_a_state_older_than_the_last_is_refused(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 1.0)
    assert state(core, Q0, np.zeros(7), 0.5) is None
    assert core.log.has("warning", "older than the last one")


def test_a_reoffered_state_gets_the_same_answer_and_a_lockstep_pause_is_no_fault(model):
    clock = Clock()
    core = make_core(model, clock)
    state(core, Q0, np.zeros(7), 0.0)
    first = state(core, Q0 + 0.01, np.zeros(7), H).copy()
    again = state(core, Q0 + 0.01, np.zeros(7), H)  # the same stamp: a re-offer
    assert core.resend and np.array_equal(again, first)
    assert core.lockstep and core.stats["reoffers"] == 1 and core.stats["commands"] == 2
    # the plant waits: stale for longer than state_timeout, yet no WARN while < 2 s
    for _ in range(10):
        clock.t += WATCHDOG_PERIOD
        core.watchdog()
    assert core.stale and core.diagnostics()[:2] == (OK, "lockstep sim paused")
    assert not core.log.has("warning", "stale")
    for _ in range(int(LOCKSTEP_DEAD / WATCHDOG_PERIOD)):
        clock.t += WATCHDOG_PERIOD
        core.watchdog()
    assert core.log.has("warning", "stale")
    # plant time goes on by one period: the run goes on, reference untouched
    goal_ref = core.reference.sample(0.5)[0].copy()
    assert state(core, Q0 + 0.01, np.zeros(7), 2 * H) is not None
    assert core.stats["pauses"] >= 1 and not core.stale
    np.testing.assert_allclose(core.reference.sample(0.5)[0], goal_ref)


# --------------------------------------------------------------------------- the guard
def test_the_guard_trips_into_a_safe_hold_and_a_new_trajectory_resumes(model):
    """An unreachable step with a low effort limit: saturated, error not falling → the hold
    τ = g(q) − K_d q̇ (checked against g), diagnostics ERROR; a trajectory ends it."""
    core = make_core(model, effort_limit=[5.0] * 7, stability_margin=0.0)
    plant = Plant(core, effort_limit=None)
    try:
        plant.run(0.05)
        assert core.on_trajectory(JOINTS, [Point(Q0 + 1.0, (), (), 0.2)]) is None
        plant.run(0.6)
        assert core.tripped is not None and "divergence guard" in core.tripped
        assert core.diagnostics()[0] == ERROR and core.stats["guard_trips"] == 1
        q, v = core.q, core.v
        hold = np.clip(model.gravity(q) - core._hold_kd * v, -5.0, 5.0)
        np.testing.assert_allclose(core.tau, hold, atol=1e-9)
        assert core.on_trajectory(JOINTS, [Point(core.q, (), (), 0.5)]) is None
        assert core.tripped is None and core.log.has("info", "ends the safe hold")
    finally:
        plant.close()


# --------------------------------------------------------------------------- task inputs
def _target(model, q) -> pin.SE3:
    return model.frame_placement(q, IIWA.task_frame)


def test_a_target_under_a_joint_law_goes_through_ik_method1(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    q_goal = Q0 + np.array([0.2, 0.1, -0.1, 0.2, 0.1, -0.2, 0.1])
    T = _target(model, q_goal)
    assert core.on_target("", T) is None
    end = core.reference.end_time
    q_d = core.reference.sample(end + 0.1)[0]
    reached = _target(model, q_d)  # an IK solution of the target (to its 1e-6 tolerance)
    assert np.linalg.norm(pin.log6(reached.actInv(T)).vector) < 1e-5
    # rest to rest from where the arm is, never faster than half a joint's velocity limit
    # (a step to the solution tripped the guard's speed rule on a real target, issue 14)
    np.testing.assert_allclose(core.reference.sample(0.0)[0], Q0, atol=1e-12)
    speeds = np.array([core.reference.sample(t)[1] for t in np.linspace(0, end, 400)])
    assert np.all(np.abs(speeds) <= 0.5 * model.velocity_limit + 1e-9)
    assert np.abs(speeds).max(axis=0) @ (1 / model.velocity_limit) > 0.1  # it does move
    np.testing.assert_allclose(core.reference.sample(end)[1], 0.0, atol=1e-9)


def test_a_target_under_a_task_law_is_a_rest_to_rest_move_not_a_step(model):
    """issue 14: a task law's target was a step; a π flip of the wrist then ran the last joint
    beyond its velocity limit and the guard held the arm."""
    core = make_core(model, controller="task_inverse_dynamics")
    state(core, Q0, np.zeros(7), 0.0)
    q_goal = Q0 + np.array([0.2, 0.1, -0.1, 0.2, 0.1, -0.2, 2.5])
    T = _target(model, q_goal)
    assert core.on_target("", T) is None
    ref = core.task_reference
    start, V0, _ = ref.sample(0.0)
    assert np.linalg.norm(pin.log6(start.actInv(_target(model, Q0))).vector) < 1e-9
    assert np.linalg.norm(V0) < 1e-12
    end = ref.end_time
    assert end >= 1.875 * 2.5 / (0.5 * model.velocity_limit[6]) - 1e-9  # joint 7's 2.5 rad
    T_end, V_end, _ = ref.sample(end)
    assert np.linalg.norm(pin.log6(T_end.actInv(T)).vector) < 1e-9
    assert np.linalg.norm(V_end) < 1e-9


def test_unreachable_and_wrongly_framed_targets_are_refused_with_the_reason(model):
    core = make_core(model, controller="task_inverse_dynamics")
    state(core, Q0, np.zeros(7), 0.0)
    far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))
    assert "outside the workspace" in core.on_target("", far)
    assert "is not the model's base frame" in core.on_target("world_x", _target(model, Q0))
    assert core.stats["targets_rejected"] == 2
    assert core.task_reference.sample(0.0)[0].isApprox(_target(model, Q0), 1e-12)


def test_a_joint_trajectory_under_a_task_law_is_refused_and_task_input_is_followed(model):
    core = make_core(model, controller="task_inverse_dynamics")
    state(core, Q0, np.zeros(7), 0.0)
    why = core.on_trajectory(JOINTS, [Point(Q0, (), (), 1.0)])
    assert "task-space law task_inverse_dynamics" in why
    T = _target(model, Q0 + 0.1)
    p = TaskPoint(T.translation.tolist(), pin.Quaternion(T.rotation).coeffs().tolist(), (), (),
                  1.0)
    assert "must be exactly ['lbr_iiwa_link_7']" in core.on_task_trajectory("", ["x"], [p])
    assert core.on_task_trajectory("", [IIWA.task_frame], [p]) is None  # Method 2
    assert core.task_reference.sample(1.0)[0].isApprox(T, 1e-9)


def test_a_task_trajectory_under_a_joint_law_is_converted_method1(model):
    core = make_core(model)
    state(core, Q0, np.zeros(7), 0.0)
    T = _target(model, Q0 + 0.1)
    p = TaskPoint(T.translation.tolist(), pin.Quaternion(T.rotation).coeffs().tolist(), (), (),
                  1.0)
    assert core.on_task_trajectory("", [IIWA.task_frame], [p]) is None
    assert core.log.has("info", "Method 1 under inverse_dynamics")
    reached = _target(model, core.reference.sample(1.0)[0])
    assert np.linalg.norm(pin.log6(reached.actInv(T)).vector) < 1e-8


def test_diagnostics_report_the_law_gains_and_counters(model):
    core = make_core(model, controller="task_pd_gravity")
    state(core, Q0, np.zeros(7), 0.0)
    level, message, kv = core.diagnostics()
    assert (level, message) == (OK, "running")
    assert kv["law"] == "task_pd_gravity" and kv["gains"].startswith("task_pd_gravity:")
    assert kv["commands"] == "1" and kv["task_frame"] == IIWA.task_frame
    assert float(kv["manipulability"]) > 0


def test_repr_of_the_value_types_says_what_they_are(model):
    core = make_core(model)
    assert repr(core).startswith("ControllerCore(iiwa, inverse_dynamics")
    assert "InverseDynamics('inverse_dynamics', iiwa" in repr(core.law)
    assert repr(Mismatch(mass_scale=0.5)).startswith("Mismatch(mass_scale=0.5")
    assert repr(core.law.gains) == "Gains(kp=400, kv=40, ki=1185, integral_limit=1)"  # ω = 20
    task = make_core(model, controller="task_inverse_dynamics")._built.task
    assert repr(task).startswith("TaskConfig('lbr_iiwa_link_7', TaskGains(kp=100, kv=20, ki=0),"
                                 " AxisAngle('base')")


def test_a_saturated_move_that_makes_progress_does_not_trip_the_guard(model):
    """Joint 1 (no gravity load) moved 0.8 rad in 10 ms with a 20 N·m limit under pd_gravity
    (each joint's torque its own), starting just after a window closed: the command saturates
    window after window and the error first rises (the reference outruns the arm), but the
    arm closes in on the reference, so the guard stays armed."""
    limit = [20.0] + [300.0] * 6
    core = make_core(model, controller="pd_gravity", effort_limit=limit)
    plant = Plant(core, effort_limit=limit)
    try:
        plant.run(0.205)  # two unsaturated windows first: the next one starts from their error
        assert core.on_trajectory(JOINTS, [Point(Q0 + np.array([0.8] + [0.0] * 6), (), (),
                                                 0.01)]) is None
        saturated = core.loop.saturations
        plant.run(1.0)
        assert core.loop.saturations - saturated > 150  # more than one whole window
        assert core.tripped is None, core.tripped
        assert abs(plant.q()[0] - Q0[0] - 0.8) < 0.05  # and it got there
    finally:
        plant.close()


def test_a_hold_the_actuators_cannot_give_trips_the_window_rule(model):
    """The shoulder limited to 10 N·m against 33 N·m of gravity: saturated throughout, the
    error growing, speeds still low: the guard's second rule (not the speed rule) trips."""
    limit = [300.0, 10.0] + [300.0] * 5
    assert abs(model.gravity(Q0)[1]) > 30
    core = make_core(model, controller="pd_gravity", effort_limit=limit)
    plant = Plant(core, effort_limit=limit)
    try:
        plant.run(0.3)
        assert core.tripped is not None and "saturated in" in core.tripped, core.tripped
        assert np.abs(core.v).max() < 5.0
    finally:
        plant.close()


def test_a_non_finite_reference_is_refused_naming_what_is_not_finite(model):
    from motion_control.core.errors import StateError
    from motion_control.core.gains import make_gains
    from motion_control.core.laws import make_law
    from motion_control.core.loop import ControlLoop

    loop = ControlLoop(make_law("inverse_dynamics", model, make_gains(7, kp=1.0, kv=0.1)))
    z = np.zeros(7)
    for name, args in (("position", (np.full(7, np.nan), z, z)),
                       ("velocity", (Q0, np.full(7, np.inf), z)),
                       ("acceleration", (Q0, z, np.full(7, np.nan)))):
        with pytest.raises(StateError, match=f"non-finite reference {name}"):
            loop.step(Q0, z, *args, 0.001)


def test_a_task_laws_progress_measure_is_the_pose_error_and_a_falling_arm_trips(model):
    """The no-progress rule under a task law measures ‖log(T(q)⁻¹ T_d)‖ of the configuration
    given (not the last step's error); the shoulder limited to 10 N·m against gravity falls
    away from its pose and trips it."""
    limit = [300.0, 10.0] + [300.0] * 5
    core = make_core(model, controller="task_inverse_dynamics", effort_limit=limit)
    law = core.law
    q1 = Q0 + np.array([0.2, -0.1, 0.1, 0.2, -0.1, 0.1, 0.3])
    T_d = _target(model, q1)
    assert law.distance(q1, T_d) < 1e-12
    expected = np.linalg.norm(pin.log6(_target(model, Q0).actInv(T_d)).vector)
    assert law.distance(Q0, T_d) == pytest.approx(expected, rel=1e-12) and expected > 0.1
    plant = Plant(core, effort_limit=limit)
    try:
        plant.run(0.3)
        assert core.tripped is not None and "got no closer" in core.tripped, core.tripped
    finally:
        plant.close()


@pytest.mark.parametrize("law", ["pd", "pid", "pd_feedforward", "pd_gravity", "pd_plus",
                                 "inverse_dynamics", "approximate_inverse_dynamics",
                                 "pid_inverse_dynamics"])
def test_every_joint_law_runs_on_the_one_joint_pendulum(law):
    """A model with fewer than six joints: the task settings (checked whatever the law) must
    not need a 6-D task inertia (the PD family's derivation of task gains crashed on it)."""
    pendulum = RobotModel.from_builtin("pendulum")
    core = ControllerCore(pendulum, {"controller": law}, Log(), Clock())
    assert core.on_state(["pendulum_joint"], [0.2], [0.0], 0.0) is not None
    np.testing.assert_allclose(core.q_d, [0.2])
    why = core.set_parameters({"controller": "task_inverse_dynamics"})
    assert why is not None and "controls a 6-D pose; the model has only 1 joints" in why


def test_loop_timing_reports_the_longest_publish_call():
    """/diagnostics' timing figures from known instants: a publish call the middleware held
    for 0.25 s shows as publish_us_max, beside medians the one outlier does not move."""
    from motion_control.core.controller import LoopTiming

    timing = LoopTiming()
    for k, hold in enumerate([20e-6, 20e-6, 0.25, 20e-6, 20e-6]):
        t_in = k * 1e-3
        timing.add(t_in, t_in + 30e-6, t_in + 30e-6 + hold)
    figures = timing.summary()
    assert figures["publish_us_max"] == "250000.0"
    assert figures["publish_us_median"] == "20.0"
    assert figures["compute_us_median"] == "30.0"
    assert figures["period_us_median"] == "1000.0"


def test_a_window_holds_the_last_samples_and_its_figures_are_theirs():
    """A Window of 4 after 6 samples holds the last 4: its figures are those of exactly these
    (np.percentile's), without the two it replaced."""
    from motion_control.core.metrics import Window, window_figures

    w = Window(4)
    assert len(w) == 0 and all(np.isnan(window_figures(w, (50.0,))))
    for x in (100.0, 200.0, 1.0, 2.0, 3.0, 4.0):
        w.append(x)
    assert len(w) == 4 and sorted(w.values()) == [1.0, 2.0, 3.0, 4.0]
    assert window_figures(w, (50.0, 99.0)) == pytest.approx(
        [*np.percentile([1, 2, 3, 4], [50, 99]), 4.0], abs=1e-12)
    assert repr(w) == "Window(4 of 4 samples)"


@pytest.mark.parametrize("n", [1, 2, 3, 100, 5001])
def test_window_figures_are_numpys_percentiles_and_the_max(n):
    """/diagnostics' percentiles by a partial sort equal np.percentile's (linear
    interpolation) on any window, ties included; an empty window gives NaN."""
    from motion_control.core.metrics import window_figures

    rng = np.random.default_rng(n)
    for x in (rng.normal(size=n), rng.integers(0, 4, size=n).astype(float)):
        got = window_figures(deque(x.tolist()), (0.0, 50.0, 99.0, 100.0))
        np.testing.assert_allclose(got, [*np.percentile(x, [0, 50, 99, 100]), x.max()],
                                   rtol=0, atol=1e-12)
    assert all(np.isnan(window_figures([], (50.0, 99.0))))
