"""record_bag: the controller records the default topics from inside its process. What the bag
holds against what went over DDS (a real sim, controller and probe), and each kind of bad
input refused whole with the node running on (an in-process node)."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from test_bags import check_bag

from motion_control.bag import read_bag
from motion_control.core.controller import ANSWER_LABEL
from motion_control.core.errors import SettingsError

from ros_helpers import IIWA, System, fresh_domain

pytestmark = pytest.mark.timeout(180)

STEP_NS = 1_000_000  # the sim's time step, 1 ms


def ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_the_bag_holds_every_state_command_and_monitor_sample_of_a_lockstep_run(tmp_path):
    """A bag started with the controller, finished by a change that starts a second, finished
    in turn by the controller's stop: in each, every state from the first to the last (1 ms
    apart, none missing), its command with the probe's very values, a reference and an error
    per command (monitor_every 1); the second has the parameter event of the change that
    started it and diagnostics; each reads the same with mcap's own reader."""
    first, second = tmp_path / "first", tmp_path / "second"
    with System(tmp_path, ctl_args=["-p", f"record_bag:={first}"]) as system:
        system.wait_sim_time(1.5)
        res = system.set_params(record_bag=str(second))  # finishes the first
        assert res[0].successful, res[0].reason
        t = system.sim_time()
        system.wait_sim_time(t + 1.0)
        system.probe.spin_for(1.2)  # /diagnostics come at 1 Hz of wall time
        probe_cmds = dict(zip(system.command_labels, system.commands, strict=True))
        assert all(p.alive() for p in system.procs)
    # the second was finished by the controller's stop (SIGINT, a clean exit: System checks)
    stamps_of = {}
    compared = 0  # commands found both in a bag and at the probe
    for path in (first, second):
        check_bag(path)
        bag = read_bag(path)
        states = [deserialize_message(m.data, JointState) for m in bag.on("/joint_states")]
        stamps = np.array([ns(s) for s in states])
        assert len(stamps) > 500, len(stamps)
        # in the order taken; a state offered again (the lockstep sim's first, or after a
        # stall) is in twice, as it was on the topic
        assert np.all(np.diff(stamps) >= 0), "states out of order"
        stamps = np.unique(stamps)
        assert np.all(np.diff(stamps) == STEP_NS), "a state missing"
        stamps_of[path.name] = stamps
        commands = [deserialize_message(m.data, Float64MultiArray)
                    for m in bag.on("/effort_controller/commands")]
        labels = [c.layout.dim[0].label for c in commands]
        answered = [int(lb.removeprefix(ANSWER_LABEL)) for lb in labels
                    if lb.startswith(ANSWER_LABEL)]
        # each state has its answer (the last one's may have gone out after the bag ended)
        assert set(stamps[:-1]) <= set(answered), "a command of a recorded state is missing"
        for label, c in zip(labels, commands, strict=True):
            if label in probe_cmds:  # what the probe received over DDS, value for value
                assert list(c.data) == probe_cmds[label], label
                compared += 1
        for topic in ("/motion_controller/reference", "/motion_controller/error"):
            got = {ns(deserialize_message(m.data, JointState)) for m in bag.on(topic)}
            assert set(stamps[1:-1]) <= got, f"{topic}: a sample is missing"
        info = yaml.safe_load((path / "metadata.yaml").read_text())
        assert info["rosbag2_bagfile_information"]["custom_data"]["recorded_by"] == \
            "/motion_controller"
    # the probe matches the controller when discovery lets it (on a fresh machine, late in the
    # first bag: 162 of its commands seen in one CI run); the second bag is 1 s of sim time
    assert compared > 500, compared
    # the change that started the second bag is in it; the switch lost no state between them
    assert read_bag(second).on("/parameter_events") and read_bag(second).on("/diagnostics")
    assert stamps_of["second"][0] - stamps_of["first"][-1] == STEP_NS


def test_a_task_law_s_monitor_samples_are_in_the_bag_whether_read_or_not(tmp_path):
    """Under a task law the monitor topics are ~/task_reference and ~/task_error: one sample of
    each per command in the bag, though the probe reads neither."""
    from geometry_msgs.msg import PoseStamped

    bag_dir = tmp_path / "task"
    with System(tmp_path, ctl_args=["-p", "controller:=task_inverse_dynamics",
                                    "-p", f"record_bag:={bag_dir}"]) as system:
        system.wait_sim_time(1.0)
    check_bag(bag_dir)
    bag = read_bag(bag_dir)
    stamps = np.unique([ns(deserialize_message(m.data, JointState))
                        for m in bag.on("/joint_states")])
    assert len(stamps) > 500
    for topic, kind in (("/motion_controller/task_reference", PoseStamped),
                        ("/motion_controller/task_error", JointState)):
        got = {ns(deserialize_message(m.data, kind)) for m in bag.on(topic)}
        assert set(stamps[1:-1]) <= got, f"{topic}: a sample is missing"
    assert not bag.on("/motion_controller/reference")


@pytest.fixture
def node(tmp_path):
    """A controller node in this process, on a context of its own."""
    from motion_control.ros.controller_node import ControllerNode

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain(),
               args=["x", "--ros-args", "--params-file", str(IIWA)])
    n = ControllerNode(context=ctx)
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_a_bag_folder_that_exists_or_cannot_be_made_is_refused_whole(node, tmp_path):
    """Each refusal names record_bag and what to change; nothing is created or applied (an
    atomic set with a bad gain leaves no folder, and its monitor_every not applied); the node
    runs on and a good folder is then taken."""
    taken = tmp_path / "taken"
    taken.mkdir()
    cases = [
        ([Parameter("record_bag", value=str(taken))], f"record_bag: {taken} already exists"),
        ([Parameter("record_bag", value="/proc/no/such/bag")],
         "record_bag: cannot create /proc/no/such/bag"),
        ([Parameter("record_bag", value=str(tmp_path / "new")),
          Parameter("monitor_every", value=5), Parameter("kp", value=[1.0, 2.0])],
         "kp has 2 values"),
    ]
    for params, why in cases:
        res = node.set_parameters_atomically(params)
        assert not res.successful and why in res.reason, (params, res.reason)
        assert node.get_parameter("record_bag").value == ""
        assert node._bag is None and node.core.monitor_every == 10
    assert not (tmp_path / "new").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]
    good = tmp_path / "good"
    assert node.set_parameters_atomically([Parameter("record_bag", value=str(good))]).successful
    assert node._bag is not None and (good / "metadata.yaml").is_file()
    assert node.set_parameters_atomically([Parameter("record_bag", value="")]).successful
    assert node._bag is None
    check_bag(good)  # finished: summary, footer, metadata


def test_a_controller_started_with_a_bag_folder_that_exists_does_not_start(tmp_path):
    from motion_control.ros.controller_node import ControllerNode

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain(),
               args=["x", "--ros-args", "--params-file", str(IIWA),
                     "-p", f"record_bag:={tmp_path}"])
    try:
        with pytest.raises(SettingsError, match="record_bag: .* already exists"):
            ControllerNode(context=ctx)
    finally:
        rclpy.try_shutdown(context=ctx)


def test_a_bag_that_cannot_be_written_stops_recording_and_the_node_runs_on(node, tmp_path):
    """A write that fails (here the disk full, raised by the bag's writer) ends the recording
    once, with the reason kept and said; later messages are dropped, the node takes changes
    and finishes the bag without raising."""
    import time

    assert node.set_parameters_atomically(
        [Parameter("record_bag", value=str(tmp_path / "full"))]).successful
    bag = node._bag

    def full(topic, batch):
        raise OSError(28, "No space left on device")

    bag.writer.write_batch = full
    node._to_bag("/joint_states", b"\x00\x01\x00\x00")
    end = time.monotonic() + 5.0
    while not bag.failed and time.monotonic() < end:
        time.sleep(0.01)
    assert "No space left on device" in bag.failed
    node._to_bag("/joint_states", b"\x00\x01\x00\x00")  # dropped, not queued
    assert len(bag._queue) == 0
    assert node.set_parameters_atomically([Parameter("record_bag", value="")]).successful
    assert node._bag is None and node.set_parameters_atomically(
        [Parameter("monitor_every", value=3)]).successful
