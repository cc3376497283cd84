"""FollowJointTrajectory's semantics in-process (core/follow.py, ControllerCore.on_goal): JTC's
tolerance rules, error codes and ends of a goal, against the real pybullet iiwa in closed loop.
The action over DDS is test_ros_follow.py."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest
from test_controller_core import JOINTS, Q0, Clock, Plant

from motion_control.core import follow
from motion_control.core.controller import ControllerCore
from motion_control.core.errors import JointNamesError, TrajectoryError
from motion_control.core.follow import GoalMonitor, Tolerances, default_tolerances, goal_tolerances
from motion_control.core.model import RobotModel
from motion_control.core.trajectory import Point

from conftest import Log

N = len(JOINTS)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel.from_builtin("iiwa")


def defaults(**values) -> Tolerances:
    return default_tolerances(values, JOINTS)


# --------------------------------------------------------------------------- tolerances
def test_parameters_give_jtc_defaults_and_a_goal_overrides_sets_keeps_or_erases():
    d = defaults(**{"constraints.lbr_iiwa_joint_2.trajectory": 0.1,
                    "constraints.lbr_iiwa_joint_2.goal": 0.02,
                    "constraints.lbr_iiwa_joint_3.goal": 0.03,
                    "constraints.stopped_velocity_tolerance": 0.05,
                    "constraints.goal_time": 0.5})
    assert d.path[1, 0] == 0.1 and d.path[0, 0] == 0.0  # unset: 0, not checked
    assert d.goal[1, 0] == 0.02 and (d.goal[:, 1] == 0.05).all() and d.goal_time == 0.5
    t = goal_tolerances(d, JOINTS,
                        path=[("lbr_iiwa_joint_2", -1.0, 0.0, 0.0),   # erased
                              ("lbr_iiwa_joint_4", 0.2, 0.3, 0.0)],   # set
                        goal=[("lbr_iiwa_joint_2", 0.0, 0.0, 0.0),    # kept
                              ("lbr_iiwa_joint_3", 0.01, -1.0, 0.0)],  # set, velocity erased
                        goal_time=0.0)                                 # kept
    assert t.path[1, 0] == 0.0 and t.path[3, 0] == 0.2 and t.path[3, 1] == 0.3
    assert t.goal[1, 0] == 0.02 and t.goal[2, 0] == 0.01 and t.goal[2, 1] == 0.0
    assert t.goal[0, 1] == 0.05 and t.goal_time == 0.5
    assert goal_tolerances(d, JOINTS, goal_time=2.0).goal_time == 2.0
    assert d.path is not t.path and d.path[1, 0] == 0.1  # the defaults are not changed


@pytest.mark.parametrize(("kw", "err", "words"), [
    ({"path": [("elbow", 0.1, 0, 0)]}, JointNamesError, "'elbow'"),
    ({"goal": [("lbr_iiwa_joint_1", -2.0, 0, 0)]}, TrajectoryError, "position -2.0"),
    ({"goal": [("lbr_iiwa_joint_1", 0.1, float("nan"), 0)]}, TrajectoryError, "velocity nan"),
    ({"goal_time": -1.0}, TrajectoryError, "goal_time_tolerance -1.0"),
])
def test_a_goal_with_bad_tolerances_is_refused_naming_them(kw, err, words):
    with pytest.raises(err, match=words.replace("(", r"\(")):
        goal_tolerances(defaults(), JOINTS, **kw)


def test_the_monitor_aborts_on_a_path_violation_and_succeeds_or_times_out_at_the_goal():
    tol = goal_tolerances(defaults(**{"constraints.lbr_iiwa_joint_5.trajectory": 0.1,
                                      "constraints.lbr_iiwa_joint_5.goal": 0.01}),
                          JOINTS, goal_time=0.5)
    mon = GoalMonitor(tol, JOINTS, end_time=2.0)
    z = np.zeros(N)
    q_d = np.zeros(N)
    q = np.zeros(N)
    q[4] = 0.09  # within the path tolerance while running
    assert mon.step(1.0, q_d, q, z, z) is None
    q[4] = 0.11
    out = mon.step(1.5, q_d, q, z, z)
    assert out.status == "aborted" and out.code == follow.PATH_TOLERANCE_VIOLATED
    assert "lbr_iiwa_joint_5 position error -0.11 > 0.1" in out.text
    assert out.text.startswith(follow.PATH_VIOLATED)
    # at the end: the path tolerance no longer applies, the goal tolerance does
    q[4] = 0.05
    assert mon.step(2.2, q_d, q, z, z) is None  # outside, within goal_time
    v = np.zeros(N)
    v[0] = 0.02  # moving faster than stopped_velocity_tolerance (0.01)
    q[4] = 0.005
    assert mon.step(2.3, q_d, q, z, v) is None
    out = mon.step(2.4, q_d, q, z, z)
    assert out.status == "succeeded" and out.code == follow.SUCCESSFUL
    q[4] = 0.05
    out = mon.step(2.51, q_d, q, z, z)
    assert out.code == follow.GOAL_TOLERANCE_VIOLATED
    assert "exceeding by 0.010000 seconds" in out.text


def test_the_path_check_compares_each_joint_not_a_norm():
    """Several joints near their tolerances (the norm of the scaled error > 1) are within it;
    one joint beyond (the norm < its own ratio) is not; velocity tolerances alone work too."""
    tol = goal_tolerances(defaults(), JOINTS,
                          path=[(j, 0.1, 0.0, 0.0) for j in JOINTS[:4]] +
                               [(JOINTS[6], 0.0, 0.5, 0.0)])
    mon = GoalMonitor(tol, JOINTS, end_time=10.0)
    z = np.zeros(N)
    q = np.array([0.099, -0.099, 0.099, -0.099, 5.0, 5.0, 0.0])  # joints 5, 6: unchecked
    assert mon.step(1.0, z, q, z, z) is None
    q[2] = 0.1001
    assert mon.step(1.0, z, q, z, z).code == follow.PATH_TOLERANCE_VIOLATED
    v = np.zeros(N)
    v[6] = 0.49
    assert mon.step(1.0, z, z, z, v) is None
    v[6] = -0.51
    out = mon.step(1.0, z, z, z, v)
    assert out.code == follow.PATH_TOLERANCE_VIOLATED and "lbr_iiwa_joint_7 velocity" in out.text


def test_goal_time_zero_waits_as_long_as_it_takes():
    tol = goal_tolerances(defaults(**{"constraints.lbr_iiwa_joint_1.goal": 1e-6}), JOINTS)
    mon = GoalMonitor(tol, JOINTS, end_time=1.0)
    q = np.full(N, 0.1)
    z = np.zeros(N)
    assert all(mon.step(t, z, q, z, z) is None for t in (1.0, 10.0, 1e4))


# --------------------------------------------------------------------------- in closed loop
def make_core(model, **values) -> ControllerCore:
    return ControllerCore(model, values, Log(), Clock())


@contextmanager
def closed_loop(model, plant_kw=None, **values):
    """(core, ends, plant): a core with these parameter values in closed loop with the
    pybullet iiwa; ``ends`` collects every Outcome the core reports."""
    core = make_core(model, **values)
    ends: list[follow.Outcome] = []
    core.on_goal_end = ends.append
    plant = Plant(core, **(plant_kw or {}))
    try:
        yield core, ends, plant
    finally:
        plant.close()


def goal_point(q, t):
    return [Point(list(q), (), (), t)]


def test_a_goal_in_closed_loop_succeeds_at_its_end_within_tolerance(model):
    tight = {f"constraints.{j}.goal": 1e-3 for j in JOINTS}
    with closed_loop(model, **tight) as (core, ends, plant):
        plant.run(0.05)
        goal = Q0 + 0.1
        assert core.on_goal(JOINTS, goal_point(goal, 0.5)) is None
        start = core.t_last
        plant.run(0.3)
        assert ends == []  # running
        plant.run(0.5)
        assert [e.status for e in ends] == ["succeeded"]
        assert ends[0].text == follow.REACHED
        assert np.abs(plant.q() - goal).max() < 1e-3
        assert core.t_last >= start + 0.5  # not before the trajectory's end
        assert core.goal is None and core.stats["goals_succeeded"] == 1


def test_refused_goals_get_jtc_codes_and_leave_the_active_goal_running(model):
    with closed_loop(model) as (core, ends, plant):
        plant.run(0.05)
        assert core.on_goal(JOINTS, goal_point(Q0 + 0.2, 1.0)) is None
        active = core.goal
        code, why = core.on_goal(["elbow"] + JOINTS[1:], goal_point(Q0, 1.0))
        assert code == follow.INVALID_JOINTS and "unknown joint names ['elbow']" in why
        code, why = core.on_goal(JOINTS, goal_point(Q0, 0.02), stamp=0.01)  # ended at 0.03
        assert code == follow.OLD_HEADER_TIMESTAMP and "in the past" in why
        code, why = core.on_goal(JOINTS, [Point(list(Q0), (), (), -1.0)])
        assert code == follow.INVALID_GOAL and "time_from_start" in why
        code, why = core.on_goal(JOINTS, goal_point(Q0, 1.0), goal=[(JOINTS[0], -3, 0, 0)])
        assert code == follow.INVALID_GOAL and "not a tolerance" in why
        assert core.goal is active and ends == []
        plant.run(1.2)
        assert [e.status for e in ends] == ["succeeded"]
        assert np.abs(plant.q() - (Q0 + 0.2)).max() < 1e-2


def test_a_new_goal_preempts_a_cancel_holds_and_a_topic_trajectory_takes_over(model):
    with closed_loop(model) as (core, ends, plant):
        plant.run(0.05)
        assert core.on_goal(JOINTS, goal_point(Q0 + 0.3, 2.0)) is None
        plant.run(0.5)
        assert core.on_goal(JOINTS, goal_point(Q0 - 0.2, 2.0)) is None
        assert ends[-1].status == "aborted" and ends[-1].code == follow.INVALID_GOAL
        assert ends[-1].text == follow.PREEMPTED
        plant.run(0.5)  # mid-motion
        core.cancel_goal()
        assert ends[-1].status == "canceled" and core.goal is None
        held = plant.q().copy()
        plant.run(1.0)
        # it holds where the arm was at the cancel (it was moving: it stops close by), far
        # from where the cancelled goal went
        assert np.abs(plant.q() - held).max() < 0.05
        assert np.abs(plant.q() - (Q0 - 0.2)).max() > 0.1
        # a topic trajectory replaces the goal's motion: the goal is judged on it
        assert core.on_goal(JOINTS, goal_point(Q0 + 0.1, 3.0)) is None
        plant.run(0.2)
        assert core.on_trajectory(JOINTS, goal_point(Q0, 0.5)) is None
        assert core.goal.end_time == pytest.approx(core.t_last + 0.5, abs=2e-3)
        plant.run(1.0)
        assert ends[-1].status == "succeeded"
        assert np.abs(plant.q() - Q0).max() < 1e-2


def test_a_path_violation_aborts_and_the_arm_holds_where_it_is(model):
    # a constant disturbance on joint 2 that the PD-type law cannot reject at once
    path = {f"constraints.{j}.trajectory": 0.02 for j in JOINTS}
    disturbance = {"disturbance": [0.0, 60.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
    with closed_loop(model, plant_kw=disturbance, **path) as (core, ends, plant):
        plant.run(0.5)
        assert core.on_goal(JOINTS, goal_point(Q0 + 0.3, 1.0)) is None
        plant.run(0.02)
        # the goal starts where the reference is: the disturbed error is already there
        assert [e.code for e in ends] == [follow.PATH_TOLERANCE_VIOLATED]
        assert "lbr_iiwa_joint_2 position error" in ends[0].text
        held = core.q_d.copy()  # the configuration measured at the abort
        plant.run(1.0)
        # the reference holds it (the disturbance still acts on the arm), not on to the goal
        assert np.array_equal(core.q_d, held) and not core.v_d.any()
        assert np.abs(plant.q() - (Q0 + 0.3)).max() > 0.2


def test_a_task_law_refuses_goals_and_a_switch_to_one_aborts_the_active_goal(model):
    with closed_loop(model) as (core, ends, plant):
        plant.run(0.05)
        assert core.on_goal(JOINTS, goal_point(Q0 + 0.2, 2.0)) is None
        assert core.set_parameters({"controller": "task_inverse_dynamics"}) is None
        assert ends[-1].status == "aborted" and "task_inverse_dynamics" in ends[-1].text
        code, why = core.on_goal(JOINTS, goal_point(Q0, 1.0))
        assert code == follow.INVALID_GOAL and "task-space law" in why


def test_constraint_parameters_are_validated_and_applied_live(model):
    core = make_core(model)
    assert core.set_parameters({"constraints.lbr_iiwa_joint_1.goal": -0.1}) is not None
    assert "no such parameter" in core.set_parameters({"constraints.elbow.goal": 0.1})
    assert core.set_parameters({"constraints.lbr_iiwa_joint_1.goal": 0.1,
                                "constraints.goal_time": 1.0}) is None
    t = default_tolerances(core._follow, JOINTS)
    assert t.goal[0, 0] == 0.1 and t.goal_time == 1.0
    with pytest.raises(Exception, match="constraints.goal_time"):
        make_core(model, **{"constraints.goal_time": -1.0})


def test_a_guard_trip_and_a_restart_abort_the_active_goal(model):
    """The divergence guard's safe hold aborts the goal (PATH_TOLERANCE_VIOLATED, with the
    guard's reason); states that stop and come back later (the controller starts again from
    where the arm is) abort it too (INVALID_GOAL)."""
    clock = Clock()
    core = ControllerCore(model, {"effort_limit": 1.0}, Log(), clock)  # cannot hold the arm
    ends = []
    core.on_goal_end = ends.append
    plant = Plant(core)
    try:
        plant.run(0.01, clock)
        assert core.on_goal(JOINTS, goal_point(Q0 + 0.2, 2.0)) is None
        plant.run(1.0, clock)  # the arm falls away, saturated: the guard trips
        assert core.tripped is not None
        assert [e.code for e in ends] == [follow.PATH_TOLERANCE_VIOLATED]
        assert ends[0].text.startswith("Aborted: the arm cannot follow: divergence guard")
    finally:
        plant.close()
    clock = Clock()
    core = make_core(model)
    core.clock = clock
    ends = []
    core.on_goal_end = ends.append
    q = list(Q0)
    z = [0.0] * N
    for k in range(1, 20):
        core.on_state(JOINTS, q, z, k * 1e-3)
        clock.t += 1e-3
    assert core.on_goal(JOINTS, goal_point(Q0 + 0.2, 2.0)) is None
    for _ in range(5):  # no state for 0.25 s: stale
        clock.t += 0.05
        core.watchdog()
    assert core.stale and ends == []  # stale alone does not end it
    core.on_state(JOINTS, q, z, 5.0)  # back, much later in plant time: a fresh start
    assert [e.code for e in ends] == [follow.INVALID_GOAL]
    assert "states are back" in ends[0].text
