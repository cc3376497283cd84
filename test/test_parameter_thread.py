"""Parameter changes never hold the loop: the controller's parameter services are served on a
thread of their own (motion_control.ros.parameter_thread), which hands a change to the loop
thread and waits; the loop thread validates, builds and checks the new law a step per period,
in the slack after a command, and applies it at the last."""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin
import pytest
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.core import settings
from motion_control.core.controller import ControllerCore
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.ros.run import attach_deferred, make_executor, run_deferred

from ros_helpers import IIWA, fresh_domain

pytestmark = pytest.mark.timeout(120)
JOINTS = list(BUILTIN_ROBOTS["iiwa"].joints)
Q0 = list(BUILTIN_ROBOTS["iiwa"].home)


def _context(*args: str) -> Context:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=fresh_domain(), args=["x", "--ros-args", *args])
    return ctx


def _string(name: str, value: str) -> SetParameters.Request:
    return SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value=value))])


class Rig:
    """A ControllerNode and a probe node in one context, spun by one EventsExecutor on the
    test's thread (the loop thread); states are published by hand."""

    def __init__(self, *ros_args: str) -> None:
        from motion_control.ros.controller_node import ControllerNode

        self.ctx = _context("--params-file", str(IIWA), *ros_args)
        self.node = ControllerNode(context=self.ctx)
        # not renamed by a remap meant for the controller
        self.probe = rclpy.create_node("probe", context=self.ctx, use_global_arguments=False)
        self.commands: list[float] = []
        self.probe.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                       lambda m: self.commands.append(time.monotonic()), 1000)
        self.pub = self.probe.create_publisher(JointState, "/joint_states", 1000)
        self.ex = make_executor("events", self.ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(self.probe)
        self.works = attach_deferred([self.node])  # as run() does: deferred work in the slack
        self.k = 0

    def spin_until(self, done, timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
            run_deferred(self.works, None)
        return done()

    def state(self) -> None:
        """The next state (stamps 1 ms apart), answered before returning."""
        self.k += 1
        msg = JointState(name=JOINTS, position=Q0, velocity=[0.0] * 7)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.k * 1_000_000,
                                                                1_000_000_000)
        n = len(self.commands)
        self.pub.publish(msg)
        assert self.spin_until(lambda: len(self.commands) > n, 5.0), "a state went unanswered"

    def close(self) -> None:
        self.ex.shutdown(timeout_sec=1.0)
        self.probe.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def rig(request):
    r = Rig(*getattr(request, "param", ()))
    try:
        assert r.spin_until(lambda: r.pub.get_subscription_count() > 0 and
                            r.node._cmd_pub.get_subscription_count() > 0)
        r.state()
        yield r
    finally:
        r.close()


@pytest.mark.parametrize("rig", [("-p", "stability_margin:=2.0")], indirect=True)  # checked
def test_a_switch_is_built_on_the_loop_thread_one_step_per_period_after_a_command(rig):
    """``ros2 param set``: the parameter thread hands the change over and waits; the loop
    thread validates, builds and checks the new law one step per state, each after that state's
    command went out, and applies it at the last; the service answers once it is in force."""
    node, core = rig.node, rig.node.core
    steps: list[tuple[threading.Thread, int]] = []
    accept_steps = core.accept_steps

    def recorded(changes):
        inner = accept_steps(changes)
        while True:
            steps.append((threading.current_thread(), core.stats["commands"]))
            try:
                next(inner)
            except StopIteration as done:
                return done.value
            yield

    core.accept_steps = recorded
    client = rig.probe.create_client(SetParameters, "/motion_controller/set_parameters")
    assert rig.spin_until(client.service_is_ready)
    fut = client.call_async(_string("controller", "pd_plus"))
    end = time.monotonic() + 10
    while not fut.done():  # a state at a time until the verdict
        assert core.law.name == ("pd_plus" if len(steps) and not rig.node._handed else
                                 "inverse_dynamics")
        rig.state()
        assert time.monotonic() < end, "no verdict"
    assert fut.result().results[0].successful
    assert core.law.name == "pd_plus"  # in force when the service answers
    # the build in parts (settings.build_steps): the validation, the ω and ζ, the gains, the
    # limits, the task settings (task_config_steps: 4), the law, the loops, the one loop's
    # spectral radius at each of the two delays, the end, the apply
    assert len(steps) == 13
    assert {t for t, _ in steps} == {threading.current_thread()}  # the loop's thread
    answered = [n for _, n in steps]  # the commands the controller had sent at each step
    assert all(b > a for a, b in zip(answered, answered[1:], strict=False)), answered
    rig.state()
    assert node.core.stats["commands"] == len(rig.commands)


def test_with_no_state_flowing_a_change_is_applied_by_the_watchdog_tick(rig):
    client = rig.probe.create_client(SetParameters, "/motion_controller/set_parameters")
    assert rig.spin_until(client.service_is_ready)
    for law in ("pd_gravity", "task_inverse_dynamics", "pid"):
        fut = client.call_async(_string("controller", law))
        assert rig.spin_until(fut.done, 5.0)
        assert fut.result().results[0].successful
        assert rig.node.core.law.name == law
    fut = client.call_async(_string("controller", "no_such_law"))
    assert rig.spin_until(fut.done, 5.0)
    res = fut.result().results[0]
    assert not res.successful and "pd_plus" in res.reason  # the list of the laws
    assert rig.node.core.law.name == "pid" and not rig.node._handed
    rig.state()


def test_services_follow_a_remapped_name_and_namespace_and_the_thread_stops_with_the_node():
    r = Rig("-r", "__node:=arm_ctl", "-r", "__ns:=/left")
    try:
        params = r.node._params
        assert r.node.get_fully_qualified_name() == "/left/arm_ctl"
        # hidden (a leading _), beside the node it serves, not renamed by the node's remap
        assert params.host.get_fully_qualified_name() == "/left/_arm_ctl_parameters"
        client = r.probe.create_client(SetParameters, "/left/arm_ctl/set_parameters")
        assert r.spin_until(client.service_is_ready)
        fut = client.call_async(_string("controller", "pd_plus"))
        assert r.spin_until(fut.done)
        assert fut.result().results[0].successful and r.node.core.law.name == "pd_plus"
        assert {n for n, _ in r.probe.get_service_names_and_types()
                if n.startswith("/left/_arm_ctl_parameters")} == set()  # no services of its own
        thread = params.thread
        assert thread.is_alive()
    finally:
        r.close()
    assert not thread.is_alive()


def test_a_change_accepted_before_the_last_one_was_applied_builds_on_it():
    """accept_parameters keeps the values it accepted: the next change is validated and built
    on top of them, applied or not yet."""
    core = ControllerCore(RobotModel.from_builtin("iiwa"), {})
    core.on_state(JOINTS, Q0, [0.0] * 7, 0.001)
    first = core.accept_parameters({"controller": "pid"})
    ki = [0.5] * 7
    second = core.accept_parameters({"ki": ki})
    assert second.built.law.name == "pid"  # not the inverse dynamics still in force
    assert core.law.name == "inverse_dynamics"
    core.apply_parameters(first)
    core.apply_parameters(second)
    assert core.law.name == "pid"
    np.testing.assert_array_equal(core.law.ki, ki)
    with pytest.raises(Exception, match="kv"):
        core.accept_parameters({"kv": [-1.0] * 7})
    assert core._values["ki"] == ki and "kv" not in {k for k, v in core._values.items()
                                                     if v == [-1.0] * 7}


def test_a_build_never_computes_on_the_models_data():
    """settings.build (the parameter thread's work) computes on a pin.Data of its own: the
    model's data, which the loop thread's law uses, is left as it was."""
    model = RobotModel.from_builtin("iiwa")
    qa = np.full(7, 0.3)
    pin.crba(model.model, model.data, qa)
    pin.framesForwardKinematics(model.model, model.data, qa)
    M, oMf = model.data.M.copy(), model.data.oMf[-1].homogeneous.copy()
    qb = np.array(Q0) + 0.2
    for law in ("pd_plus", "pid", "approximate_inverse_dynamics", "task_pd_gravity",
                "se3_inverse_dynamics"):
        built = settings.build(model, {"controller": law}, qb)
        assert built.law.data is not model.data
    np.testing.assert_array_equal(model.data.M, M)
    np.testing.assert_array_equal(model.data.oMf[-1].homogeneous, oMf)


def test_a_handed_change_the_loop_never_took_is_refused_and_never_applied_later():
    """The parameter thread's wait is bounded: a change whose steps the loop did not finish in
    time is refused (None), and a step run after that applies nothing."""
    from motion_control.ros.parameter_thread import HandedChange

    core = ControllerCore(RobotModel.from_builtin("iiwa"), {})
    core.on_state(JOINTS, Q0, [0.0] * 7, 0.001)
    applied = []
    handed = HandedChange(core.accept_steps({"controller": "pd_plus"}))
    assert not handed.step(applied.append)  # one step, then the loop stalls
    assert handed.wait(0.05) is None
    while not handed.step(applied.append):
        pass
    assert applied == [] and core.law.name == "inverse_dynamics"
    # a refused change: its reason, as the verdict
    handed = HandedChange(core.accept_steps({"controller": "pd_plus", "kv": [-1.0] * 7}))
    while not handed.step(applied.append):
        pass
    assert "kv" in handed.wait(1.0) and applied == []
    # and one the loop finishes: the change, applied once
    handed = HandedChange(core.accept_steps({"controller": "pd_plus"}))
    while not handed.step(applied.append):
        pass
    assert handed.wait(1.0) is applied[0] and applied[0].built.law.name == "pd_plus"


def test_a_step_that_fails_unexpectedly_refuses_the_change_and_the_hand_off_goes_on():
    from motion_control.ros.parameter_thread import HandedChange

    def broken():
        yield
        raise ZeroDivisionError("division by zero")

    applied = []
    handed = HandedChange(broken())
    assert not handed.step(applied.append)
    assert handed.step(applied.append)  # over: refused
    reason = handed.wait(1.0)
    assert "ZeroDivisionError" in reason and "nothing applied" in reason and applied == []
    assert handed.step(applied.append) and applied == []  # and done for good
