"""The step path's CDR bytes (motion_control.ros.cdr) against rclpy's own serialization: what
the reader reads of rclpy's bytes, and what rclpy reads of the writers' bytes."""

from __future__ import annotations

import random
import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from motion_control.ros.cdr import (
    JointStateReader,
    JointStateWriter,
    command_bytes,
    read_command,
)


def random_state(rng: random.Random) -> JointState:
    """A JointState of 0-8 names (ASCII and not, 0-19 characters), arrays of other lengths
    than the names too (empty included), a frame_id and any stamp."""
    k = rng.randrange(9)
    m = JointState(
        name=["".join(rng.choice("ab_1é") for _ in range(rng.randrange(20))) for _ in range(k)],
        position=[rng.uniform(-9, 9) for _ in range(rng.choice([0, k, rng.randrange(9)]))],
        velocity=[rng.uniform(-9, 9) for _ in range(rng.choice([0, k, rng.randrange(9)]))],
        effort=[rng.uniform(-9, 9) for _ in range(rng.randrange(3))])
    m.header.frame_id = "f" * rng.randrange(7)
    m.header.stamp.sec, m.header.stamp.nanosec = rng.randrange(-5, 2**31), rng.randrange(10**9)
    return m


def test_the_reader_reads_what_rclpy_wrote():
    rng, reader = random.Random(7), JointStateReader()
    for _ in range(2000):
        m = random_state(rng)
        s = reader.read(serialize_message(m))
        assert (s.sec, s.nanosec) == (m.header.stamp.sec, m.header.stamp.nanosec)
        assert s.name == list(m.name)
        assert s.position.tolist() == m.position.tolist()
        assert s.velocity.tolist() == m.velocity.tolist()


def test_the_reader_takes_new_names_when_they_change():
    reader = JointStateReader()
    for names in (["a", "b"], ["a", "c"], ["a", "b", "c"], ["a"], ["a", "b"]):
        m = JointState(name=names, position=[1.0] * len(names), velocity=[2.0] * len(names))
        assert reader.read(serialize_message(m)).name == names


def test_rclpy_reads_what_the_state_writer_wrote():
    rng = random.Random(8)
    for _ in range(300):
        k = rng.randrange(9)
        names = ["".join(rng.choice("ab_1é") for _ in range(rng.randrange(20))) for _ in range(k)]
        w = JointStateWriter(names)
        for _ in range(3):  # written again into the same buffer
            q, v, tau = ([rng.uniform(-9, 9) for _ in range(k)] for _ in range(3))
            sec, ns = rng.randrange(2**31), rng.randrange(10**9)
            m = deserialize_message(w.write(sec, ns, q, v, tau), JointState)
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == (sec, ns)
            assert m.header.frame_id == "" and m.name == names
            assert (m.position.tolist(), m.velocity.tolist(), m.effort.tolist()) == (q, v, tau)


def test_commands_both_ways():
    rng = random.Random(9)
    for _ in range(1000):
        c = Float64MultiArray(data=[rng.uniform(-9, 9) for _ in range(rng.randrange(9))])
        c.layout.dim = [MultiArrayDimension(label="l" * rng.randrange(12), size=rng.randrange(9),
                                            stride=rng.randrange(9))
                        for _ in range(rng.randrange(3))]
        c.layout.data_offset = rng.randrange(3)
        got = read_command(serialize_message(c))
        assert got.label == (c.layout.dim[0].label if c.layout.dim else "")
        assert got.data.tolist() == c.data.tolist()
        label = f"answer:{rng.randrange(10**13)}"
        data = np.array([rng.uniform(-9, 9) for _ in range(rng.randrange(9))])
        m = deserialize_message(command_bytes(label, 7, 5, data), Float64MultiArray)
        d = m.layout.dim
        assert [(x.label, x.size, x.stride) for x in d] == [(label, 7, 5)]
        assert m.layout.data_offset == 0 and m.data.tolist() == data.tolist()


def _big_endian_state(m: JointState) -> bytes:
    """m as big-endian CDR (encapsulation 0x0000), which rclpy's reader takes as well."""
    out = bytearray(b"\x00\x00\x00\x00")

    def align(n):
        out.extend(bytes(-(len(out) - 4) % n))

    def u32(x):
        align(4)
        out.extend(struct.pack(">I", x))

    def string(s):
        b = s.encode()
        u32(len(b) + 1)
        out.extend(b + b"\x00")

    out.extend(struct.pack(">iI", m.header.stamp.sec, m.header.stamp.nanosec))
    string(m.header.frame_id)
    u32(len(m.name))
    for s in m.name:
        string(s)
    for xs in (m.position, m.velocity, m.effort):
        u32(len(xs))
        if len(xs):
            align(8)
        out.extend(struct.pack(f">{len(xs)}d", *xs))
    return bytes(out)


def test_big_endian_bytes_are_read_by_rclpy():
    rng, reader = random.Random(10), JointStateReader()
    for _ in range(200):
        m = random_state(rng)
        raw = _big_endian_state(m)
        assert deserialize_message(raw, JointState) == m  # the bytes are right
        s = reader.read(raw)
        assert (s.sec, s.nanosec, s.name) == (m.header.stamp.sec, m.header.stamp.nanosec,
                                              list(m.name))
        assert list(s.position) == list(m.position) and list(s.velocity) == list(m.velocity)


@pytest.mark.parametrize("kind", ["state", "command"])
def test_cut_or_corrupt_bytes_raise_value_error(kind):
    """Every cut short of the last field read, and counts or lengths past the end, raise
    ValueError (the nodes refuse it, naming it); never an IndexError or garbage: bytes read
    at all are read as rclpy reads them."""
    if kind == "state":
        m = JointState(name=["j1", "joint_2"], position=[1.0, 2.0], velocity=[3.0, 4.0])
        raw, read, msg_type = serialize_message(m), JointStateReader().read, JointState
        needed = raw.index(struct.pack("<d", 4.0)) + 8  # the reader stops after velocity

        def fields(x):
            return (x.header.stamp.sec, x.header.stamp.nanosec, list(x.name),
                    x.position.tolist(), x.velocity.tolist())
    else:
        c = Float64MultiArray(data=[1.0, 2.0])
        c.layout.dim = [MultiArrayDimension(label="answer:12", size=2, stride=2)]
        raw, read, msg_type = serialize_message(c), read_command, Float64MultiArray
        needed = len(raw)

        def fields(x):
            return (x.layout.dim[0].label, x.data.tolist())
    assert read(raw[:needed])  # the whole of it reads
    for cut in range(needed):
        with pytest.raises(ValueError):
            read(raw[:cut])
    refused = 0
    for at in range(4, needed - 3, 4):  # each aligned word as a huge count or length
        bad = raw[:at] + b"\xff\xff\xff\x7f" + raw[at + 4:]
        try:
            got = read(bad)
        except ValueError:
            refused += 1
            continue
        # the word was a value (a stamp, a size, part of a float): read as rclpy reads it
        ours = [x.tolist() if hasattr(x, "tolist") else x for x in got]
        # (compared as reprs: exact for floats, and a NaN the word made equals its twin)
        assert repr(tuple(ours)) == repr(fields(deserialize_message(bad, msg_type))), at
    assert refused >= 3  # at least the lengths or counts of a string, the names or dims, data


def test_a_name_that_is_not_utf8_raises_value_error():
    raw = bytearray(serialize_message(JointState(name=["ab"], position=[0.0], velocity=[0.0])))
    i = raw.index(b"ab\x00")
    raw[i] = 0xFF
    with pytest.raises(ValueError, match="UTF-8"):
        JointStateReader().read(bytes(raw))
