"""The controller's parameters through ROS: law switches, refusals, random sets,
the atomic request and what `ros2 param describe` shows (real processes over DDS)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from motion_control.core.laws import JOINT_LAWS
from motion_control.core.model import RobotModel

from ros_helpers import (
    IIWA,
    Q0,
    expected_torque,
    fresh_domain,
    stamp,
)

pytestmark = pytest.mark.timeout(180)


# --------------------------------------------------------------------------- tracking
def test_arm_reaches_and_tracks_a_trajectory(system):
    system.wait_sim_time(0.2)
    np.testing.assert_allclose(system.q(), Q0, atol=1e-3)  # holds the start before a trajectory
    goal = Q0 + np.array([0.3, -0.2, 0.3, 0.3, -0.3, 0.3, 0.5])
    t0 = system.send([(Q0 + goal) / 2, goal], [1.0, 2.0])
    system.wait_sim_time(t0 + 2.8)
    np.testing.assert_allclose(system.q(), goal, atol=1e-3)
    moving = [r for r in system.references if t0 < stamp(r) < t0 + 2.0]
    assert len(moving) > 500
    q_by_stamp = {stamp(s): s for s in system.states[-5000:]}
    errs = [np.abs(np.array(r.position) - np.array(q_by_stamp[stamp(r)].position[:7])).max()
            for r in moving if stamp(r) in q_by_stamp]
    assert len(errs) > 300 and max(errs) < 0.01  # computed torque tracks within 10 mrad
    assert system.non_finite_commands == 0


# --------------------------------------------------------------------------- parameters
def test_every_law_switches_through_set_parameters_and_takes_effect(system):

    values = yaml.safe_load(IIWA.read_text())["/**"]["ros__parameters"]
    model = RobotModel.from_builtin("iiwa")
    system.wait_sim_time(0.2)
    for name in JOINT_LAWS:
        (res,) = system.set_params(controller=name)
        assert res.successful, res.reason
        system.probe.wait_for(lambda n=name: system.latest_diag().get("law") == n, 5,
                              f"diagnostics to report {name}")
        if name in ("pid", "pid_inverse_dynamics"):
            continue  # ∫e is internal: test_controller_core checks their torques exactly
        # after the switch for sure: the controller's own clock when it published diagnostics
        # naming the new law (the probe's view of sim time can lag: its references were then a
        # backlog from before the switch, 1 run in 9)
        # + 0.02: that clock is /clock, which moves in 10 ms steps (clock_every 10)
        t_after = system.diagnostic_stamps[-1] + 0.02

        def pairs(t=t_after):
            """(reference, the state it answers) after t; a reference can arrive before its
            state (two writers), so only pairs both sides of which have arrived."""
            states = {stamp(s): s for s in system.states[-3000:]}
            return [(r, states[stamp(r)]) for r in system.references[-300:]
                    if stamp(r) > t and stamp(r) in states]

        # a cheap wait, then pairs() once: as a wait_for predicate it ran once per message and
        # the probe fell behind its 2 kHz topics
        system.wait_sim_time(t_after + 0.3)
        got = pairs()
        if len(got) <= 20:
            system.probe.spin_for(1.0)
            got = pairs()
        assert len(got) > 20, (name, len(got))
        for ref, st in got:
            tau = expected_torque(model, name, values, st, ref)
            np.testing.assert_allclose(ref.effort, tau, atol=1e-9, err_msg=name)


BAD_PARAMETERS = [
    ({"controller": "pdd"}, "unknown controller 'pdd'"),
    ({"kp": [1.0, 2.0, 3.0]}, "kp has 3 values; give 1 or 7"),
    ({"kv": [20.0, 20.0, -1.0, 20.0, 20.0, 20.0, 20.0]}, "kv[2] must be ≥ 0"),
    # scalars out of the declared range: rclpy refuses them by the descriptor's range
    ({"kp": float("nan")}, "Parameter kp out of range Min: 0.0"),
    ({"kp": "stiff"}, "kp must be a number or a list"),
    ({"natural_frequency": -3.0}, "Parameter natural_frequency out of range Min: 0.0"),
    ({"effort_limit": [-1.0] * 7}, "effort_limit[0] must be ≥ 0"),
    ({"effort_limit": [0.0] + [10.0] * 6}, "effort_limit must be positive (0 alone"),
    ({"state_timeout": -1.0}, "Parameter state_timeout out of range Min: 0.0"),
    ({"monitor_every": 0}, "Parameter monitor_every out of range"),
    # last: SetParameters applies ki (valid under inverse_dynamics) before refusing the law
    ({"ki": 20000.0, "controller": "pid_inverse_dynamics"}, "Routh-Hurwitz"),
]


def test_bad_parameters_are_refused_with_the_reason_and_tracking_goes_on(system):
    """Each kind through the SetParameters service, one after another on one running pair
    (test_controller_core checks each in-process): the reason comes back, the law in force
    stays, the loop goes on holding."""
    system.wait_sim_time(0.2)
    system.probe.wait_for(lambda: "law" in system.latest_diag(), 5, "diagnostics")
    before = system.latest_diag()["law"]
    for change, reason in BAD_PARAMETERS:
        results = system.set_params(**change)  # SetParameters applies each on its own
        refused = [r for r in results if not r.successful]
        assert refused and reason in refused[-1].reason, (change, results)
        t = system.sim_time()
        n_diag = len(system.diagnostics)
        system.probe.wait_for(lambda n=n_diag: len(system.diagnostics) > n, 5,
                              "new diagnostics")
        assert system.latest_diag()["law"] == before, change
        system.wait_sim_time(t + 0.2)  # the loop goes on
        np.testing.assert_allclose(system.q(), Q0, atol=1e-3, err_msg=str(change))


# --------------------------------------------------------------------------- parameter abuse
def test_random_parameter_sets_are_applied_whole_or_refused(system):
    import random

    from rcl_interfaces.srv import GetParameters

    rng = random.Random(7)
    names = ["controller", "kp", "kv", "ki", "natural_frequency", "damping_ratio",
             "effort_limit", "integral_limit", "state_timeout", "monitor_every", "no_such_param",
             "task_frame", "orientation_error", "task.kp", "task.natural_frequency",
             "task.posture", "task.damping", "task.euler_method", "task.error_frame"]
    values = [1, -1, 0, 2.5, -3.0, float("nan"), float("inf"), "pd", "pid_inverse_dynamics",
              "nonsense", True, [1.0] * 7, [1.0] * 3, [-1.0] * 7, [5e5] * 7, [1e-9] * 7,
              "task_inverse_dynamics", "se3_inverse_dynamics", "lbr_iiwa_link_7", "quaternion",
              "euler_zyx", "ee", [50.0] * 6, [0.0] * 6, 2]
    getter = system.probe.node.create_client(GetParameters, "/motion_controller/get_parameters")
    system.wait_sim_time(0.2)
    for _ in range(60):
        change = {rng.choice(names): rng.choice(values)}
        results = system.set_params(**change)
        name, value = next(iter(change.items()))
        found = system.probe.call(getter, GetParameters.Request(names=[name])).values
        got = found[0] if found else None
        fields = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value"}
        stored = (None if got is None or got.type not in (1, 2, 3, 4, 8) else
                  list(got.double_array_value) if got.type == 8 else getattr(got,
                                                                             fields[got.type]))
        if results[0].successful:
            assert stored == value, change
        else:
            assert results[0].reason, change  # refused with a reason
            assert stored != value or (isinstance(value, float) and math.isnan(value)), change
    # the law in force is always one that passed validation: the loop still holds
    t = system.sim_time()
    system.wait_sim_time(t + 0.3)
    assert system.non_finite_commands == 0
    assert all(p.alive() for p in system.procs)


def test_a_refused_request_changes_nothing_not_even_monitor_every():
    """set_parameters_atomically with one bad value refuses the whole request."""
    import rclpy
    from rclpy.parameter import Parameter

    from motion_control.ros.controller_node import ControllerNode

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain(),
               args=["x", "--ros-args", "--params-file", str(IIWA)])
    node = ControllerNode(context=ctx)
    try:
        res = node.set_parameters_atomically([Parameter("monitor_every", value=5),
                                              Parameter("kp", value=[1.0, 2.0])])
        assert not res.successful and "kp has 2 values" in res.reason
        assert node.core.monitor_every == 10 and node.get_parameter("monitor_every").value == 10
        assert node.set_parameters_atomically([Parameter("monitor_every", value=5)]).successful
        assert node.core.monitor_every == 5
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)




# --------------------------------------------------------------------------- describe
def test_describe_parameters_shows_each_parameters_description_range_and_constraints(system):
    """What `ros2 param describe` prints, through the describe_parameters service of both
    nodes: every parameter of each schema, with its own description, its range where it has
    one, its constraints and read-only flag."""
    from rcl_interfaces.srv import DescribeParameters, ListParameters

    from motion_control.core.parameters import CONTROLLER
    from sim_bridge.parameters import SIM

    system.wait_sim_time(0.1)
    for node, schema in (("motion_controller", CONTROLLER), ("sim_bridge", SIM)):
        n = system.probe.node
        listed = system.probe.call(n.create_client(ListParameters, f"/{node}/list_parameters"),
                                   ListParameters.Request()).result.names
        assert {p.name for p in schema} <= set(listed), node
        client = n.create_client(DescribeParameters, f"/{node}/describe_parameters")
        described = system.probe.call(client, DescribeParameters.Request(
            names=[p.name for p in schema])).descriptors
        assert len(described) == len(schema)
        texts = set()
        for p, d in zip(schema, described, strict=True):
            assert d.name == p.name and d.description.startswith(p.description), (node, d)
            texts.add(d.description)
            assert d.read_only == p.read_only, p.name
            assert d.additional_constraints, p.name
            if p.kind in ("double", "doubles") and p.low is not None:
                (r,) = d.floating_point_range
                assert r.from_value == p.low and r.to_value == (p.high or math.inf), p.name
            if p.kind == "int" and p.low is not None:
                (r,) = d.integer_range
                assert r.from_value == p.low, p.name
            if p.choices:
                assert all(c in d.additional_constraints for c in p.choices), p.name
        assert len(texts) == len(schema), f"{node}: two parameters share a description"
