"""Safe by default, through the ROS contract: the check refuses over SetParameters, the guard
trips and holds, lockstep pauses under load never trip the watchdog or drop the run."""

from __future__ import annotations

import signal

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from ros_helpers import CONFIG, Q0, Proc, System

pytestmark = pytest.mark.timeout(180)


@pytest.fixture
def defaults(tmp_path):
    """sim + controller with config/iiwa.yaml: robot, start pose and sim time, nothing else."""
    s = System(tmp_path, params=CONFIG / "iiwa.yaml")
    with s:
        yield s


def double_array(name, values):
    return ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[float(v) for v in values]))


def string(name, value):
    return ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value=value))


def test_an_unstable_kv_is_refused_with_joint_gain_and_bound_and_a_stable_one_applied(defaults):
    s = defaults
    s.wait_sim_time(0.2)
    s.probe.wait_for(lambda: "gains" in s.latest_diag(), 10, "diagnostics with the gains")
    assert s.set_params(controller="pd")[0].successful
    s.probe.wait_for(lambda: s.latest_diag().get("law") == "pd", 10, "pd in force")
    before = s.latest_diag()["gains"]
    res = s.probe.call(s.param_client, SetParameters.Request(
        parameters=[double_array("kv", [0, 0, 0, 0, 0, 0, 20.0])])).results[0]
    assert not res.successful
    assert "kv[6] = 20 on lbr_iiwa_joint_7" in res.reason and "must be below" in res.reason, \
        res.reason
    n = len(s.diagnostics)
    s.probe.wait_for(lambda: len(s.diagnostics) > n, 5, "new diagnostics")
    assert s.latest_diag()["gains"] == before  # the running law untouched
    bound = float(res.reason.rsplit("must be below ", 1)[1].split()[0])
    res = s.probe.call(s.param_client, SetParameters.Request(
        parameters=[double_array("kv", [0, 0, 0, 0, 0, 0, 0.5 * bound])])).results[0]
    assert res.successful, res.reason
    t = s.sim_time()
    s.wait_sim_time(t + 1.0)
    assert np.abs(np.array(s.states[-1].velocity[:7])).max() < 0.05  # holds, at rest


@pytest.mark.system_args()
def test_the_guard_trips_into_a_safe_hold_and_a_trajectory_resumes(defaults):
    s = defaults
    s.wait_sim_time(0.2)
    # an unstable wrist gain, forced with the check off: the guard must catch the run-away
    res = s.probe.call(s.param_client, SetParameters.Request(parameters=[
        ParameterMsg(name="stability_margin", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=0.0)),
        string("controller", "pd"), double_array("kv", [0, 0, 0, 0, 0, 0, 2.0])])).results
    assert all(r.successful for r in res), res
    s.probe.wait_for(lambda: s.latest_diag().get("guard") == "tripped", 20, "the guard to trip")
    ctl = s.procs[1]
    assert "safe hold" in ctl.output() and "divergence guard" in ctl.output()
    t = s.sim_time()
    s.wait_sim_time(t + 1.0)
    v = np.array(s.states[-1].velocity[:7])
    assert np.abs(v).max() < 0.5, v  # the damped hold brakes the wrist
    # a stable gain and a new trajectory: the law resumes from where the arm is
    assert s.set_params(kv=[0.0] * 7)[0].successful
    goal = Q0 + np.array([0.1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    t = s.send([goal], [1.0])
    s.probe.wait_for(lambda: s.latest_diag().get("guard") == "armed", 10, "the guard re-armed")
    s.wait_sim_time(t + 2.5)
    assert np.abs(np.array(s.states[-1].velocity[:7])).max() < 0.05


def test_starting_and_stopping_recorders_during_a_lockstep_run_never_drops_it(defaults,
                                                                             tmp_path):
    """Each new ROS process stalls DDS (measured: whole processes for up to ~0.5 s here). The
    plant is paused meanwhile: no watchdog trip, no dropped trajectory, no warning."""
    s = defaults
    s.wait_sim_time(0.2)
    s.probe.wait_for(lambda: s.latest_diag().get("plant") == "lockstep", 10,
                     "the controller to know the plant is lockstep")
    goal = Q0 + np.array([0.3, -0.2, 0.3, 0.3, -0.3, 0.3, 0.5])
    waypoints = [Q0 + (goal - Q0) * f for f in (0.25, 0.5, 0.75, 1.0)]
    t0 = s.send(waypoints, [5.0, 10.0, 15.0, 20.0])  # sim time; the recorders come and go
    # within its first ~10-15 s
    node = s.probe.node
    readers = node.count_subscribers("/joint_states")
    for i in range(4):
        rec = Proc("record", ["-o", str(tmp_path / f"bag{i}"), "/joint_states"], s.domain,
                   tmp_path)
        # once it has joined the graph (its DDS discovery is what stalls the others)
        s.probe.wait_for(lambda r=readers: node.count_subscribers("/joint_states") > r, 30,
                         f"recorder {i} to subscribe")
        s.probe.spin_for(0.5)
        assert rec.stop(signal.SIGINT) == 0, rec.output()
        s.probe.wait_for(lambda r=readers: node.count_subscribers("/joint_states") == r, 30,
                         f"recorder {i} to leave")
    s.wait_sim_time(t0 + 21.0, timeout=120)
    np.testing.assert_allclose(s.q(), goal, atol=2e-3)
    ctl, sim = s.procs[1].output(), s.procs[0].output()
    assert "stale for" not in ctl, ctl
    assert "states are back: holding" not in ctl, ctl  # the trajectory was never dropped
    assert "no command within lockstep_timeout" not in sim, sim
