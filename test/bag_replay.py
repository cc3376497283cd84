"""Feed a golden bag's states, trajectories and law switches to a fresh controller process,
one state at a time (lockstep), and collect its commands."""

from __future__ import annotations

import bisect
from pathlib import Path

import numpy as np
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import SetParameters
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from motion_control.bag.reader import Bag

from ros_helpers import CONFIG, Probe, Proc, assert_clean_exit, fresh_domain

GOLDEN_PARAMS = CONFIG.parent / "test" / "data" / "iiwa_explicit_gains.yaml"  # as recorded


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def plan(bag: Bag):
    """The replay order: [('state', raw, stamp) | ('trajectory', raw) | ('parameters', [...])].

    A trajectory goes before the first state the recorder logged after it (its future stamp
    makes the exact point immaterial). A law switch goes right after the last ~/reference the
    controller published before the switch's parameter event: both come from the controller,
    so their publish times order them exactly.
    """
    states = [(m, deserialize_message(m.data, JointState)) for m in bag.on("/joint_states")]
    refs = [(m, deserialize_message(m.data, JointState))
            for m in bag.on("/motion_controller/reference")]
    ref_pub = [m.publish_time for m, _ in refs]
    after_stamp: dict[int, list] = {}  # state stamp -> actions to do once it is answered
    for m in bag.on("/parameter_events"):
        ev = deserialize_message(m.data, ParameterEvent)
        if not ev.node.endswith("motion_controller") or not ev.changed_parameters:
            continue
        k = bisect.bisect_left(ref_pub, m.publish_time) - 1
        key = stamp_ns(refs[k][1]) if k >= 0 else -1
        after_stamp.setdefault(key, []).append(("parameters", list(ev.changed_parameters)))
    trajs = [m for m in bag.on("/motion_controller/joint_trajectory")]
    out = list(after_stamp.pop(-1, []))
    ti = 0
    last = None
    for m, st in states:
        if stamp_ns(st) == last:
            continue  # a state the lockstep sim offered again: answered once, never twice
        last = stamp_ns(st)
        while ti < len(trajs) and trajs[ti].log_time < m.log_time:
            out.append(("trajectory", trajs[ti].data))
            ti += 1
        out.append(("state", m.data, stamp_ns(st)))
        out.extend(after_stamp.pop(stamp_ns(st), []))
    expected = {stamp_ns(r): np.array(r.effort) for _, r in refs}
    return out, expected


def replay(bag: Bag, tmp_path: Path, extra_args: tuple[str, ...] = (), limit: int | None = None):
    """Commands of a fresh controller per state stamp, and the recorded ones."""
    steps, expected = plan(bag)
    if limit is not None:
        steps = steps[:limit]
    domain = fresh_domain()
    probe = Probe(domain, "bag_replay")
    n = probe.node
    got: list[list[float]] = []
    n.create_subscription(Float64MultiArray, "/effort_controller/commands",
                          lambda m: got.append(list(m.data)), 1000)
    state_pub = n.create_publisher(JointState, "/joint_states", 10)
    traj_pub = n.create_publisher(JointTrajectory, "/motion_controller/joint_trajectory", 10)
    client = n.create_client(SetParameters, "/motion_controller/set_parameters")
    args = ["--ros-args", "--params-file", str(GOLDEN_PARAMS),
            *bag.custom_data["controller_args"].split(), "-p", "state_timeout:=60.0",
            *extra_args]
    ctl = Proc("controller", args, domain, tmp_path)
    commands: dict[int, np.ndarray] = {}
    try:
        probe.wait_for(lambda: state_pub.get_subscription_count() > 0
                       and traj_pub.get_subscription_count() > 0, 30, "the controller")
        probe.wait_for(client.service_is_ready, 30, "the parameter service")
        probe.spin_for(0.5)  # let discovery settle both ways before the first message
        for step in steps:
            kind = step[0]
            if kind == "trajectory":
                traj_pub.publish(step[1])
                probe.spin_for(0.05)
            elif kind == "parameters":
                res = probe.call(client, SetParameters.Request(parameters=step[1])).results
                assert all(r.successful for r in res), res
            else:
                before = len(got)
                state_pub.publish(step[1])
                probe.wait_for(lambda b=before: len(got) > b, 10, f"command for {step[2]}")
                commands[step[2]] = np.array(got[-1])
    finally:
        code = ctl.stop()
        out = ctl.output()
        probe.close()
    assert_clean_exit(ctl, code, out)
    return commands, expected, out
