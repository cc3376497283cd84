"""SimCore in-process: the lockstep and realtime protocol around a real pybullet World, and
which URDF the parameters load (the process tests keep the DDS side)."""

from __future__ import annotations

import array

import numpy as np
import pytest

from motion_control.core.robots import BUILTIN_ROBOTS
from sim_bridge.core import ANSWER_LABEL, SAFE_LABEL, STARTUP_REOFFER, SimCore, load_world

from conftest import Log

Q0 = list(BUILTIN_ROBOTS["iiwa"].home)




class Node:
    """What the node does for the core: publish (here: record) the offered state."""

    def __init__(self, mode="lockstep", **values) -> None:
        self.log = Log()
        self.world, self.what, self.tmp = load_world(
            {"initial_positions": Q0, **values}, self.log)
        self.offers: list[tuple[int, bool]] = []  # (state time in ns, re-offer)
        self.readers = 1
        self.t = 10.0
        self.core = SimCore(self.world, {"mode": mode, **values}, self.log, self.offer,
                            lambda: self.readers, clock=lambda: self.t)

    def offer(self, reoffer: bool) -> None:
        self.offers.append((self.world.time_ns, reoffer))
        self.core.offered(reoffer)

    def answer(self, tau=None, stamp_ns=None) -> None:
        ns = self.world.time_ns if stamp_ns is None else stamp_ns
        self.core.on_command(f"{ANSWER_LABEL}{ns}", [0.0] * 7 if tau is None else tau)

    def close(self) -> None:
        self.world.close()


@pytest.fixture
def node():
    n = Node()
    yield n
    n.close()


def started(n: Node) -> Node:
    """Past the handshake: state 0 offered, answered, offered again and answered (1 step)."""
    n.core.start()
    n.answer()
    n.answer()
    return n


def test_lockstep_shows_its_first_state_twice_and_steps_only_on_the_answer(node):
    node.core.start()
    assert node.offers == [(0, False)]
    node.t += STARTUP_REOFFER * 0.5  # no answer for a while: never stepped
    assert node.world.steps == 0
    node.answer([1.0] * 7)
    # the first answer re-offers state 0: its controller sees the duplicate, knows the plant
    # waits for it (a reader that matched between two copies sent at once would not)
    assert node.world.steps == 0 and node.offers == [(0, False), (0, True)]
    assert node.core.reoffers == 0 and node.core.late_answers == 0
    node.answer([1.0] * 7)  # the answer to the re-offer: the same command takes the step
    assert node.world.steps == 1 and node.offers[-1] == (1_000_000, False)
    node.answer()
    assert node.world.steps == 2 and node.offers[-1] == (2_000_000, False)


def test_a_late_answer_to_a_past_state_is_ignored(node):
    started(node)
    node.answer(stamp_ns=0)  # answers state 0 again, the sim is at state 1
    assert node.world.steps == 1 and node.core.late_answers == 1


def test_the_watchdogs_safe_command_reoffers_the_state_and_never_steps(node):
    started(node)
    n = len(node.offers)
    node.core.on_command(SAFE_LABEL, [5.0] * 7)
    assert node.world.steps == 1 and node.core.reoffers == 1
    assert node.offers[n:] == [(1_000_000, True)]


def test_without_an_answer_the_state_is_reoffered_after_the_timeouts(node):
    node.core.start()
    node.t += STARTUP_REOFFER * 0.9
    node.core.check_lockstep()
    assert len(node.offers) == 1  # not yet
    node.t += STARTUP_REOFFER * 0.2
    node.core.check_lockstep()  # before any command: a fresh offer, as the first
    assert node.offers[1:] == [(0, False)]
    node.answer()
    node.answer()
    node.t += node.core.lockstep_timeout + 0.1
    node.core.check_lockstep()  # a controller went quiet: warn, offer again, do not step
    assert node.world.steps == 1 and node.offers[-1] == (1_000_000, True)
    assert ("warning", "no command within lockstep_timeout = 2.0 s: paused, offering the state"
            " again until a controller answers") in node.log.lines
    node.answer()
    assert node.world.steps == 2 and ("info", "commands are back: lockstep resumes") in \
        node.log.lines


def test_a_lost_answer_to_the_handshakes_reoffer_is_offered_again_at_the_startup_pace(node):
    node.core.start()
    node.answer()  # the first answer: state 0 offered again, not stepped
    n = len(node.offers)
    node.t += STARTUP_REOFFER * 1.1
    node.core.check_lockstep()  # that answer was lost: offered again after 0.5 s, no warning
    assert node.offers[n:] == [(0, True)] and node.world.steps == 0
    assert not any(lv == "warning" for lv, _ in node.log.lines)
    node.answer()
    assert node.world.steps == 1


@pytest.mark.parametrize("data", [[], [1.0] * 3, [float("nan")] * 7, [1.0] * 70])
def test_a_bad_command_is_rejected_and_never_applied(node, data):
    node.core.start()
    node.core.on_command("", data)
    assert node.world.steps == 0 and node.core.rejected == 1
    assert any(lv == "warning" and "command rejected, not applied" in m
               for lv, m in node.log.lines)


@pytest.mark.parametrize("data, words", [
    (array.array("d", [0.0] * 6), "command has 6 values; expected 7"),
    (array.array("d", [0.0, 1.0, float("inf"), 0.0, 0.0, 0.0, 0.0]),
     "non-finite value at index 2"),
    ([1e308] * 7, "non-finite value (values overflow)"),
    (np.full((7, 1), np.nan), "non-finite value at index 0"),
])
def test_a_bad_command_is_named_in_the_warning(node, data, words):
    node.core.start()
    node.core.on_command("", data)
    assert node.world.steps == 0 and node.core.rejected == 1
    assert any(lv == "warning" and words in m for lv, m in node.log.lines), node.log.lines


def test_wait_for_subscribers_holds_the_first_step_until_enough_readers():
    n = Node(wait_for_subscribers=2)
    try:
        n.core.start()
        n.answer()
        assert n.world.steps == 0  # one reader: still waiting
        n.readers = 2
        n.answer()
        assert n.world.steps == 0 and n.offers[-1] == (0, True)  # the handshake's re-offer
        n.answer()
        assert n.world.steps == 1
    finally:
        n.close()


def test_realtime_holds_the_last_command_then_zero_torque_after_command_timeout():
    n = Node(mode="realtime")
    try:
        n.core.start()
        n.core.tick_realtime()  # no command yet: brakes (the arm does not move)
        q_brake = n.world.state()[0].copy()
        np.testing.assert_allclose(q_brake, Q0, atol=1e-9)
        n.core.on_command("", [1.0] * 7)
        n.core.tick_realtime()
        assert n.world.applied == [1.0] * 7
        assert n.core.diagnostics()["zero_torque_spells"] == "0"
        n.t += n.core.command_timeout + 0.01
        n.core.tick_realtime()
        n.core.tick_realtime()
        assert n.world.applied == [0.0] * 7
        assert ("warning", "no command for 0.1 s: zero torque") in n.log.lines
        d = n.core.diagnostics()  # one spell of two periods, counted for /diagnostics
        assert (d["zero_torque_spells"], d["zero_torque_steps"]) == ("1", "2")
        n.core.on_command("", [1.0] * 7)
        n.core.tick_realtime()
        n.t += n.core.command_timeout + 0.01
        n.core.tick_realtime()
        assert n.core.diagnostics()["zero_torque_spells"] == "2"  # a second spell
    finally:
        n.close()


def test_the_actuators_saturate_at_the_urdf_limits_and_a_message_array_is_a_command():
    """τ_applied = clamp(τ, ±τ_max) per joint, τ_max from the URDF (the iiwa's: 300 N·m each),
    for a command given as a Float64MultiArray's array('d'), a list or an array alike."""
    import array

    n = Node(mode="realtime")
    try:
        limit = n.world.effort_limit
        assert limit.tolist() == [300.0] * 7
        rng = np.random.default_rng(3)
        for _ in range(20):
            tau = rng.uniform(-600.0, 600.0, 7)
            for given in (array.array("d", tau.tolist()), tau.tolist(), tau):
                n.world.step_checked(n.world.check_command(given))
                np.testing.assert_array_equal(n.world.applied, np.clip(tau, -limit, limit))
        assert n.world.check_command(np.ones((1, 7))) == [1.0] * 7  # any shape of 7 values
    finally:
        n.close()


def test_the_urdf_comes_from_robot_description_then_urdf_path_then_robot(tmp_path):
    from motion_control.core.robots import builtin_urdf_path

    xarm = builtin_urdf_path("xarm6")
    w, what, tmp = load_world({"robot_description": xarm.read_text()}, Log())
    assert what == "robot_description" and w.n == 6
    w.close()
    tmp.cleanup()
    w, what, _ = load_world({"urdf_path": str(xarm), "robot": "panda"}, Log())
    assert w.n == 6 and what.endswith("xarm6_robot.urdf")
    w.close()
    with pytest.raises(ValueError, match="unknown robot 'nope'"):
        load_world({"robot": "nope"}, Log())
    with pytest.raises(ValueError, match="robot_description is not a URDF"):
        load_world({"robot_description": "<robot"}, Log())
    from motion_control.core.errors import SettingsError

    with pytest.raises(SettingsError, match="mode must be one of 'lockstep', 'realtime'"):
        load_world({"mode": "fast"}, Log())


def test_pybullets_native_warnings_reach_the_log_once_in_words(capfd):
    """The xarm6 URDF's bad inertias made pybullet's C code print "Bad inertia tensor" lines
    straight to the terminal, twice per link. Now: one WARN through the node's logger naming
    the links (those the model's own check finds invalid), nothing on stdout or stderr; a
    valid URDF gives no warning."""
    import pinocchio as pin

    from motion_control.core.model import physically_valid
    from motion_control.core.robots import builtin_urdf_path

    log = Log()
    w, _, _ = load_world({"robot": "xarm6"}, log)
    w.close()
    model = pin.buildModelFromUrdf(str(builtin_urdf_path("xarm6")))
    invalid = [f.name for f in model.frames if f.type == pin.FrameType.BODY
               and not physically_valid(model.inertias[f.parentJoint].inertia)]
    warnings = [m for level, m in log.lines if level == "warning"]
    assert len(warnings) == 1 and invalid, (warnings, invalid)
    assert all(link in warnings[0] for link in invalid) and "zero rotational" in warnings[0]
    out, err = capfd.readouterr()
    assert "inertia" not in out + err and "b3Warning" not in out + err
    log = Log()
    load_world({"robot": "iiwa"}, log)[0].close()
    assert not [m for level, m in log.lines if level == "warning"]
