"""Bags: rosbag2's MCAP layout read back two ways, kill -9 safety, bad bags, replay, report."""

from __future__ import annotations

import io
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from motion_control.bag import BagError, BagWriter, read_bag
from motion_control.bag.definitions import full_text
from motion_control.cli.record import message_class

from bag_replay import replay
from ros_helpers import BIN, Probe, Proc, Session, assert_clean_exit, fresh_domain, ros_env

pytestmark = pytest.mark.timeout(240)

DATA = Path(__file__).resolve().parent / "data"
GOLDEN = sorted(p for p in DATA.iterdir() if (p / "metadata.yaml").is_file())


def independent_read(mcap_path: Path):
    """The plain mcap reader + rclpy deserialisation with the type named by the schema."""
    out = []
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            msg = deserialize_message(message.data, message_class(schema.name))
            out.append((channel.topic, schema.name, message.log_time, message.publish_time,
                        msg))
        summary = reader.get_summary()
    return out, summary


def check_bag(path: Path) -> None:
    bag = read_bag(path)
    assert not bag.truncated
    theirs, summary = independent_read(bag.mcap_path)
    ours = [(m.topic, m.type, m.log_time, m.publish_time,
             deserialize_message(m.data, message_class(m.type))) for m in bag.messages]
    assert ours == theirs  # same messages, same order, same times
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == [bag.mcap_path.name] == [f["path"] for f in
                                                                    info["files"]]
    assert info["message_count"] == len(ours) == info["files"][0]["message_count"]
    for t in info["topics_with_message_count"]:
        md = t["topic_metadata"]
        assert t["message_count"] == sum(1 for m in ours if m[0] == md["name"])
        assert md["serialization_format"] == "cdr" and md["type"] == bag.topics[md["name"]]
    times = [m[2] for m in ours]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    assert summary.statistics.message_count == len(ours)
    with open(bag.mcap_path, "rb") as f:
        header = make_reader(f).get_header()
    assert header.profile == "ros2"
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr" and "offered_qos_profiles" in ch.metadata
    for sc in summary.schemas.values():
        assert sc.encoding == "ros2msg" and sc.data.decode() == full_text(sc.name)
    assert all(c.compression == "zstd" for c in summary.chunk_indexes)


def test_written_bag_reads_back_identically_both_ways(tmp_path):
    out = tmp_path / "unit"
    with BagWriter(out, custom_data={"k": "v"}) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState",
                    [{"history": "keep_last", "depth": 10}], "RIHS01_x")
        w.add_topic("/cmd", "std_msgs/msg/Float64MultiArray")
        for k in range(3000):
            js = JointState(name=["a", "b"], position=[k * 1e-3, -1.0], velocity=[0.0, 1.0])
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
            w.write("/joint_states", serialize_message(js), 10**9 + k * 10**6,
                    10**9 + k * 10**6 - 5)
            if k % 3 == 0:
                w.write("/cmd", serialize_message(Float64MultiArray(data=[float(k)])),
                        10**9 + k * 10**6 + 1)
    check_bag(out)
    bag = read_bag(out)
    assert bag.custom_data == {"k": "v"} and len(bag.on("/cmd")) == 1000
    first = deserialize_message(bag.on("/joint_states")[7].data, JointState)
    assert first.position[0] == pytest.approx(0.007)
    assert "MSG: std_msgs/Header" in bag.definitions["sensor_msgs/msg/JointState"]
    with pytest.raises(FileExistsError):
        BagWriter(out)


def test_the_batch_writer_writes_the_bytes_mcaps_own_writer_writes():
    """Issue 12: McapWriter appends a batch of messages at a time (~1 µs a message where
    mcap.Writer takes ~4). For the same calls (schemas and channels registered mid-run, batches
    of 0-40 messages of 0-400 bytes, log times not always increasing, chunks finished when full,
    a metadata record) it must write the very file the library writes."""
    import random

    from mcap.writer import CompressionType, Writer

    from motion_control.bag.mcap_writer import McapWriter

    def drive(w, batched: bool) -> bytes:
        rng = random.Random(7)
        sequence: dict[int, int] = {}
        w.start(profile="ros2", library="motion_control")
        channels = [w.register_channel("/a", "cdr", w.register_schema("a/msg/A", "ros2msg",
                                                                      b"float64 x"), {"k": "v"})]
        t = 10**9
        for k in range(300):
            if k in (40, 200):  # a large schema: it alone fills most of a chunk
                schema = w.register_schema(f"b/msg/B{k}", "ros2msg", bytes(12_000))
                channels.append(w.register_channel(f"/b{k}", "cdr", schema, {}))
            channel = rng.choice(channels)
            batch = []
            for _ in range(rng.randint(0, 40)):
                t += rng.randint(-500_000, 1_000_000)
                batch.append((rng.randbytes(rng.randint(0, 400)), t, t - rng.randint(0, 99)))
            if batched:
                w.add_messages(channel, batch)
            for data, log, pub in [] if batched else batch:
                w.add_message(channel, log_time=log, data=data, publish_time=pub,
                              sequence=sequence.get(channel, 0))
                sequence[channel] = sequence.get(channel, 0) + 1
        w.add_metadata("rosbag2", {"serialized_metadata": "x: 1"})
        w.finish()
        return w

    theirs, ours = io.BytesIO(), io.BytesIO()
    drive(Writer(theirs, chunk_size=16 * 1024, compression=CompressionType.ZSTD), False)
    mine = drive(McapWriter(ours, 16 * 1024), True)
    assert mine.chunk_count > 50 and mine.message_count > 5_000  # many chunks, many messages
    assert ours.getvalue() == theirs.getvalue()


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.name)
def test_golden_bags_are_consistent(path):
    check_bag(path)
    assert sum(f.stat().st_size for g in GOLDEN for f in g.iterdir()) < 1_000_000


# --------------------------------------------------------------------------- recorder process
def numbered_publisher(probe: Probe):
    pub = probe.node.create_publisher(Float64MultiArray, "/numbers", 1000)
    return pub


def publish_numbers(probe, pub, start, count, rate=1000.0):
    period = 1.0 / rate
    t = time.monotonic()
    for k in range(start, start + count):
        pub.publish(Float64MultiArray(data=[float(k)] * 4))
        t += period
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if k % 50 == 0:
            probe.executor.spin_once(timeout_sec=0)


def recorded_numbers(path: Path) -> list[int]:
    return [int(deserialize_message(m.data, Float64MultiArray).data[0])
            for m in read_bag(path).on("/numbers")]


def start_recorder(tmp_path, domain, out):
    rec = Proc("record", ["-o", str(out), "--quiet", "/numbers"], domain, tmp_path)
    return rec


def test_record_stops_cleanly_on_sigint_loses_nothing_and_keeps_the_publishers_time(tmp_path):
    """Every message, in order, and a clean stop. Issue 12: the recorder takes in batches, with
    each message's info, so a message's publish time is the writer's source timestamp: the very
    stamp another reader (here, the probe's own subscription) is handed with the same message.
    Before, it was the time the recorder's callback ran. The log time, the middleware's
    reception, is not before it."""
    domain = fresh_domain()
    probe = Probe(domain)
    pub = numbered_publisher(probe)
    sources: dict[int, int] = {}

    def on_number(msg, info) -> None:
        sources[int(msg.data[0])] = info["source_timestamp"]

    probe.node.create_subscription(Float64MultiArray, "/numbers", on_number, 2000)
    out = tmp_path / "clean"
    rec = start_recorder(tmp_path, domain, out)
    try:
        probe.wait_for(lambda: pub.get_subscription_count() > 1, 30, "the recorder")
        probe.spin_for(0.5)
        publish_numbers(probe, pub, 0, 2000)
        probe.wait_for(lambda: len(sources) == 2000, 10, "the probe's 2000 numbers")
        probe.spin_for(0.5)
        code = rec.stop(signal.SIGINT)
    finally:
        rec.stop()
        probe.close()
    assert_clean_exit(rec, code, rec.output())
    assert recorded_numbers(out) == list(range(2000))  # every one, in order
    msgs = read_bag(out).on("/numbers")
    assert [m.publish_time for m in msgs] == [sources[k] for k in range(2000)]
    assert all(m.log_time >= m.publish_time for m in msgs)
    check_bag(out)


def _policies(pid: int) -> dict[str, int]:
    """Each thread's scheduling policy (``/proc``'s field 41) by thread name, the main thread
    as "main"."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as f:
            text = f.read()
        name = "main" if int(tid) == pid else text[text.index("(") + 1:text.rindex(")")]
        out[name] = int(text[text.rindex(")") + 2:].split()[38])
    return out


def test_record_priority_idle_lowers_the_recording_loop_only_and_still_records_all(tmp_path):
    """``--priority idle``: the recording loop (the main thread) at SCHED_IDLE, the
    middleware's threads (started before) at SCHED_OTHER; every message recorded, and a clean
    stop. The default leaves every thread at SCHED_OTHER."""
    domain = fresh_domain()
    probe = Probe(domain)
    pub = numbered_publisher(probe)
    out = tmp_path / "idle"
    rec = Proc("record", ["-o", str(out), "--quiet", "--priority", "idle", "/numbers"], domain,
               tmp_path)
    plain = Proc("record", ["-o", str(tmp_path / "plain"), "--quiet", "/numbers"], domain,
                 tmp_path)
    try:
        probe.wait_for(lambda: pub.get_subscription_count() > 1, 30, "both recorders")
        probe.spin_for(0.5)
        idle, normal = _policies(rec.popen.pid), _policies(plain.popen.pid)
        publish_numbers(probe, pub, 0, 1000)
        probe.spin_for(0.5)
        code = rec.stop(signal.SIGINT)
    finally:
        rec.stop()
        plain.stop()
        probe.close()
    assert idle.pop("main") == os.SCHED_IDLE, idle
    assert idle and set(idle.values()) == {os.SCHED_OTHER}, idle  # the middleware's threads
    assert set(normal.values()) == {os.SCHED_OTHER}, normal
    assert_clean_exit(rec, code, rec.output())
    assert recorded_numbers(out) == list(range(1000))


def test_a_recorder_that_falls_behind_by_a_whole_queue_says_so(capsys, tmp_path):
    """The recorder's queues hold DEPTH messages each between two takes; more than that and
    the oldest go (keep-last). A take that finds a queue full says that messages may be lost,
    once per topic, and records the newest DEPTH. (The real Recorder on a node of this
    process, nothing spun; the publisher in the same process.)"""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from motion_control.cli import record

    ctx = Context()
    rclpy.init(context=ctx, domain_id=fresh_domain())
    node = Node("recorder", context=ctx)
    capsys.readouterr()  # what came before
    try:
        with BagWriter(tmp_path / "behind") as writer:
            rec = record.Recorder(node, writer, ["/numbers"])
            pub = node.create_publisher(Float64MultiArray, "/numbers", 10)
            end = time.monotonic() + 10  # matched when a first message comes through
            while not rec.counts.get("/numbers") and time.monotonic() < end:
                rec.discover()
                pub.publish(Float64MultiArray(data=[-2.0]))
                time.sleep(0.05)
                rec.take()
            assert rec.counts.get("/numbers"), "the recorder never matched the publisher"
            extra = 50
            for k in range(record.DEPTH + extra):
                pub.publish(Float64MultiArray(data=[float(k)]))
            time.sleep(0.2)
            assert rec.take() == record.DEPTH
            assert rec.full == {"/numbers": 1}
            pub.publish(Float64MultiArray(data=[-1.0]))
            time.sleep(0.2)
            assert rec.take() == 1  # not full: no second warning
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    err = capsys.readouterr().err
    assert err.count("its queue of 5000 messages was full") == 1, err
    assert "fell behind" in err
    got = [k for k in recorded_numbers(tmp_path / "behind") if k != -2]
    assert got == [*range(extra, record.DEPTH + extra), -1]  # the newest DEPTH, in order


def test_the_recorder_subscribes_only_once_the_nodes_it_sees_stop_changing():
    """Issue 12: a participant discovered while the recorder's readers already take data can
    stall them for 333 ms (Fast DDS's port health check, in the discovery thread), and the
    messages of that stall are lost. So record first waits for discovery to settle: the nodes it
    sees unchanged for SETTLE_QUIET s. A node that joins during the wait (another process, its
    node made ~1 s into the wait) restarts it: it is among the nodes seen when the wait ends,
    which is a quiet period after that node came up. The stop request ends the wait at once."""
    import threading

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from motion_control.cli import record

    domain = fresh_domain()
    # the joiner's participant first, then ours: this process has made many participants by
    # now, and its high participant id is beyond a new participant's initial peers, so the
    # joiner alone would find ours only at its next 3 s announcement (CI: a joiner slow to
    # start was not found within the 4 s quiet). Ours, made after, announces itself at once
    # to the low ids, the joiner's among them.
    code = ("import time, rclpy; rclpy.init(); print('init', flush=True); time.sleep(1.0); "
            "n = rclpy.create_node('late_joiner'); print('up', flush=True); time.sleep(60)")
    joiner = subprocess.Popen([sys.executable, "-c", code], env=ros_env(domain),
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    inited, up = threading.Event(), []

    def read() -> None:
        if joiner.stdout.readline().strip() == "init":
            inited.set()
            if joiner.stdout.readline().strip() == "up":
                up.append(time.monotonic())

    reader = threading.Thread(target=read)
    ctx = Context()
    node = None
    try:
        reader.start()
        assert inited.wait(30), "the joiner's rclpy never came up"
        rclpy.init(context=ctx, domain_id=domain)
        node = Node("recorder", context=ctx)
        start = time.monotonic()  # the joiner's node comes ~1 s into the wait
        # quiet for 4 s: more than Fast DDS's 3 s announcement period
        seen = record.wait_for_discovery(node, quiet=4.0, limit=30.0)
        ended = time.monotonic()
        reader.join(10)
        assert up and up[0] > start, "the late node never came up"
        assert ("/", "late_joiner") in seen, seen
        # the wait restarted when the late node was seen (after it came up), then stayed quiet
        # for 4 s; a wait that ignores changes would end 4 s after its start
        assert ended - up[0] >= 4.0 - 0.25, (ended - start, up[0] - start)

        class Stop:
            requested = True

        assert record.wait_for_discovery(node, Stop(), quiet=60.0, limit=60.0) == set()
    finally:
        joiner.kill()
        joiner.wait(10)
        reader.join(10)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_recorder_killed_mid_run_keeps_all_but_the_last_chunk(tmp_path):
    from motion_control.bag.writer import CHUNK_SIZE

    domain = fresh_domain()
    probe = Probe(domain)
    pub = numbered_publisher(probe)
    out = tmp_path / "killed"
    rec = start_recorder(tmp_path, domain, out)
    try:
        probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the recorder")
        probe.spin_for(0.5)
        publish_numbers(probe, pub, 0, 6000, rate=3000.0)
        probe.spin_for(0.3)
        rec.stop(signal.SIGKILL)
    finally:
        rec.stop()
        probe.close()
    bag = read_bag(out)
    assert bag.truncated
    got = recorded_numbers(out)
    assert got == list(range(len(got)))  # a clean prefix, in order
    per_message = len(serialize_message(Float64MultiArray(data=[0.0] * 4))) + 31  # + record
    assert 6000 - len(got) <= CHUNK_SIZE // per_message + 1, len(got)
    assert len(got) > 0


def test_replay_publishes_with_the_original_timing(tmp_path):
    src = GOLDEN[0]
    bag = read_bag(src)
    n_states = len(bag.on("/joint_states"))
    span = (bag.on("/joint_states")[-1].log_time - bag.on("/joint_states")[0].log_time) * 1e-9
    domain = fresh_domain()
    probe = Probe(domain)
    got: list[float] = []
    probe.node.create_subscription(JointState, "/joint_states",
                                   lambda m: got.append(time.monotonic()), 1000)
    # --wait 30: the subject is timing, not discovery (which took 3.5 s under load, 5 runs in 12)
    p = subprocess.Popen([str(BIN / "replay"), str(src), "--topics", "/joint_states",
                          "--rate", "0.5", "--wait", "30"], env=ros_env(domain),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        probe.wait_for(lambda: p.poll() is not None and len(got) >= n_states, 60,
                       "replay to finish")
    except AssertionError as exc:
        if p.poll() is None:
            p.kill()
        out, err = p.communicate(timeout=10)
        raise AssertionError(f"{exc}; replay exit {p.returncode}, received {len(got)} of "
                             f"{n_states}; stdout {out!r} stderr {err!r}") from None
    finally:
        if p.poll() is None:
            p.kill()
        out, err = p.communicate(timeout=10)
        probe.close()
    assert p.returncode == 0 and err == "", err
    assert len(got) == n_states
    # half speed: twice as long (never faster; a loaded machine may make it a little slower)
    # never faster; slower only by load (an upper bound is a wall-clock judgement: generous)
    assert 0.9 * span / 0.5 < got[-1] - got[0] < 3.0 * span / 0.5, (got[-1] - got[0], span)



def test_replay_alone_says_it_had_no_subscriber_and_a_ctrl_c_ends_its_wait(tmp_path):
    """Nobody subscribes: after --wait s one line names the topic and the replay publishes
    anyway (exit 0); a Ctrl-C during a long wait ends it at once, exit 0, nothing printed."""
    args = [str(BIN / "replay"), str(GOLDEN[0]), "--topics", "/joint_states", "--rate", "20"]
    r = subprocess.run([*args, "--wait", "0.5"], capture_output=True, text=True, timeout=60,
                       env=ros_env(fresh_domain()))
    assert r.returncode == 0, r.stderr
    assert "no subscriber on /joint_states after 0.5 s" in r.stderr and "--wait" in r.stderr
    assert "published 700 messages" in r.stdout
    domain = fresh_domain()
    p = subprocess.Popen([*args, "--wait", "120"], env=ros_env(domain),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watcher = Probe(domain)  # sees the replay's writer (a graph query: it subscribes to nothing)
    try:
        watcher.wait_for(lambda: watcher.node.count_publishers("/joint_states") > 0, 30,
                         "the replay's publisher")
        time.sleep(0.5)  # into the wait that follows
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        watcher.close()
        if p.poll() is None:  # a failed wait above: no replay left behind
            p.kill()
            p.communicate(timeout=10)
    assert p.returncode == 0 and time.monotonic() - t0 < 10, (p.returncode, err)
    assert err == "" and "published" not in out, (out, err)


def test_replay_and_record_stop_cleanly_on_ctrl_c_mid_publish(tmp_path):
    """SIGINT while replay publishes in a loop and record writes: exit 0, no traceback, no
    FATAL (rclpy's own handler invalidated the context under the publish call)."""
    with Session(tmp_path) as session:
        rec = session.start("record", "-o", str(tmp_path / "bag"), "--quiet", "/joint_states")
        # timed (20x), not --fast: --fast's back-pressure stalled under load when both readers
        # joined mid-stream (4 runs in 10 with two CPU burners; see README, replay)
        rep = session.start("replay", str(GOLDEN[0]), "--loop", "--rate", "20")
        got: list[int] = []
        session.probe.node.create_subscription(JointState, "/joint_states",
                                               lambda m: got.append(1), 1000)
        try:
            session.probe.wait_for(lambda: len(got) > 2000, 60, "replay publishing")
        except AssertionError as exc:
            raise AssertionError(f"{exc}: {len(got)} states; replay: {rep.output()[-1500:]}; "
                                 f"record: {rec.output()[-500:]}") from None
        assert rep.stop(signal.SIGINT) == 0 and rec.stop(signal.SIGINT) == 0
    check_bag(tmp_path / "bag")

# --------------------------------------------------------------------------- bad bags
def test_bad_bags_give_clear_errors_and_no_traceback(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "x_0.mcap").write_bytes(b"not an mcap file at all")
    trunc = tmp_path / "trunc"
    trunc.mkdir()
    src = read_bag(GOLDEN[0]).mcap_path.read_bytes()
    (trunc / "trunc_0.mcap").write_bytes(src[:5])
    cases = {empty: "not a bag", junk: "bad magic", trunc: "bad magic",
             tmp_path / "missing": "neither a bag folder"}
    for path, why in cases.items():
        with pytest.raises(BagError, match=why):
            read_bag(path)
        for tool in ("replay", "report"):
            r = subprocess.run([str(BIN / tool), str(path)], capture_output=True, text=True,
                               timeout=60, env=ros_env(fresh_domain()))
            assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr, \
                (tool, r.stderr)
    # a bag holding bytes that are no message of their topic's type (a raw recorder keeps
    # what a bad publisher sent): report skips them, says how many, and reports the rest
    garbled = tmp_path / "garbled"
    with BagWriter(garbled) as w:
        golden = read_bag(GOLDEN[0])
        for topic, type_name in golden.topics.items():
            w.add_topic(topic, type_name)
        for m in golden.messages:
            w.write(m.topic, m.data, m.log_time, m.publish_time)
        w.write("/joint_states", b"\x00\x01\x00\x00\xff\xff\xff\x7f", m.log_time)
        # readable, but what the controller refuses: too few positions, a NaN; and 1e308
        first = deserialize_message(golden.on("/joint_states")[0].data, JointState)
        n = len(first.name)
        for position in ([0.0] * (n - 2), [math.nan] * n, [1e308] * n):
            bad = JointState(name=list(first.name), position=position, velocity=[0.0] * n)
            bad.header.stamp = first.header.stamp
            w.write("/joint_states", serialize_message(bad), m.log_time)
    r = subprocess.run([str(BIN / "report"), str(garbled), "-o", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120, env=ros_env(fresh_domain()))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "1 message(s) on /joint_states are not readable as sensor_msgs/msg/JointState: " \
        "skipped" in r.stderr, r.stderr
    assert "no plots: a value in the bag is too large to plot" in r.stderr, r.stderr
    assert (tmp_path / "out" / "report.md").is_file()
    assert ".png" not in r.stdout and not list((tmp_path / "out").glob("*.png")), r.stdout
    half = tmp_path / "half"
    half.mkdir()
    (half / "half_0.mcap").write_bytes(src[: len(src) // 2])
    bag = read_bag(half)
    assert bag.truncated and 0 < len(bag.messages) < len(read_bag(GOLDEN[0]).messages)


def test_unknown_message_type_is_refused_by_replay(tmp_path, monkeypatch):
    import motion_control.bag.writer as writer_mod

    out = tmp_path / "alien"
    monkeypatch.setattr(writer_mod, "full_text", lambda t: "float64 x\n")
    with BagWriter(out) as w:
        w.add_topic("/alien", "alien_msgs/msg/Thing")
        w.write("/alien", b"\x00\x01\x00\x00" + b"\x00" * 8, 1)
    r = subprocess.run([str(BIN / "replay"), str(out)], capture_output=True, text=True,
                       timeout=60, env=ros_env(fresh_domain()))
    assert r.returncode == 2 and "alien_msgs/msg/Thing" in r.stderr and \
        "not installed" in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------------------ replay into a controller
@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.name)
def test_fresh_controller_reproduces_the_recorded_commands(path, tmp_path):
    """Lockstep is deterministic, so the same states, trajectory and switch give the same
    commands to rounding: 1e-9 N m is asserted (they agree to ~1e-12)."""
    bag = read_bag(path)
    commands, expected, log = replay(bag, tmp_path)
    common = sorted(set(commands) & set(expected))
    assert len(common) > 500
    diff = max(np.abs(commands[s] - expected[s]).max() for s in common)
    assert diff < 1e-9, diff
    moving = max(np.abs(expected[s] - expected[common[0]]).max() for s in common)
    assert moving > 1.0  # the commands did change over the run: the check has teeth
    if "then" in path.name:
        assert "law pid -> pd_plus" in log


def test_replay_check_fails_when_a_gain_changes(tmp_path):
    bag = read_bag(DATA / "inverse_dynamics")
    commands, expected, _ = replay(bag, tmp_path, ("-p", "natural_frequency:=21.0"), limit=400)
    common = sorted(set(commands) & set(expected))
    diff = max(np.abs(commands[s] - expected[s]).max() for s in common)
    assert diff > 1e-3, diff


# --------------------------------------------------------------------------- report
def test_report_writes_plots_and_a_table_per_law(tmp_path):
    from motion_control.cli.report import make_report

    out, table = make_report(DATA / "pid_then_pd_plus", tmp_path / "rep")
    for name in ("joints.png", "error.png", "torque.png", "report.md"):
        assert (out / name).stat().st_size > 1000 or name == "report.md"
    rows = [r for r in table.splitlines() if r.startswith("| p")]
    assert [r.split("|")[1].strip() for r in rows] == ["pid", "pd_plus"]
    md = (out / "report.md").read_text()
    assert [r.split("|")[1].strip() for r in md.splitlines() if r.startswith("| p")] == \
        ["pid", "pd_plus"]  # the file holds the same per-law rows, not just the bag's name
    buf = io.BytesIO((out / "joints.png").read_bytes())
    assert buf.read(8) == b"\x89PNG\r\n\x1a\n"


def _copy_bag(src: Path, dst: Path, delay: dict[str, float], custom: bool = True) -> Path:
    """The bag ``src`` written again with each topic in ``delay`` received that many seconds
    later (log and publish time), in time order, as a recorder that matched it late would."""
    from motion_control.bag.writer import BagWriter

    bag = read_bag(src)
    with BagWriter(dst, custom_data=dict(bag.custom_data) if custom else {}) as w:
        for topic, ty in bag.topics.items():
            w.add_topic(topic, ty)
        shifted = [(m.log_time + int(delay.get(m.topic, 0.0) * 1e9),
                    m.publish_time + int(delay.get(m.topic, 0.0) * 1e9), m)
                   for m in bag.messages]
        for log, pub, m in sorted(shifted, key=lambda x: x[0]):
            w.write(m.topic, m.data, log, pub)
    return dst


def test_report_places_a_switch_by_the_controller_stamp_not_by_when_it_was_received(tmp_path):
    """issue 14: a /parameter_events received 2.5 s late (the bag is 0.7 s long) moved the
    switch, or dropped it. The switch to pd_plus sits where the controller's own stamp says
    (0.451 s of sim time): pid's integral stops there, and the table is the same."""
    from motion_control.cli.report import make_report

    _, table = make_report(DATA / "pid_then_pd_plus", tmp_path / "a")
    late = _copy_bag(DATA / "pid_then_pd_plus", tmp_path / "late", {"/parameter_events": 2.5})
    _, late_table = make_report(late, tmp_path / "b")
    assert late_table == table
    rows = [[c.strip() for c in r.split("|")[1:-1]] for r in table.splitlines()[2:]]
    assert [r[0] for r in rows] == ["pid", "pd_plus"]
    event = [m for m in read_bag(DATA / "pid_then_pd_plus").messages
             if m.topic == "/parameter_events"]
    from rcl_interfaces.msg import ParameterEvent

    ev = deserialize_message(event[-1].data, ParameterEvent)
    assert float(rows[1][2]) == pytest.approx(ev.stamp.sec + ev.stamp.nanosec * 1e-9, abs=1.5e-3)
    # the durations add up to the run: no time lost between segments
    assert float(rows[0][3]) + float(rows[1][3]) == pytest.approx(0.698, abs=0.01)


def test_record_all_topics_stops_by_itself_after_max_duration(tmp_path):
    domain = fresh_domain()
    probe = Probe(domain)
    pub = numbered_publisher(probe)
    out = tmp_path / "all"
    rec = Proc("record", ["-a", "-d", "3", "-o", str(out), "--quiet"], domain, tmp_path)
    try:
        t0 = time.monotonic()
        probe.wait_for(lambda: pub.get_subscription_count() > 0, 30, "the recorder (-a)")
        publish_numbers(probe, pub, 0, 300)
        probe.wait_for(lambda: not rec.alive(), 20, "record to stop after --max-duration")
        assert time.monotonic() - t0 < 15
    finally:
        code = rec.stop()
        probe.close()
    assert code == 0, rec.output()
    got = recorded_numbers(out)
    assert got == list(range(len(got))) and len(got) >= 290  # discovery may cost the first few
    check_bag(out)
    # it says when /numbers began (its first message), once
    starts = [line for line in rec.output().splitlines() if "recording from +" in line]
    assert [s.split(":")[0] for s in starts if "/numbers" in s] == ["[record] /numbers"]
