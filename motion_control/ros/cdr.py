"""The step path's two messages as CDR bytes: sensor_msgs/JointState (the sim's state, the
controller's input) and std_msgs/Float64MultiArray (the command), read from a raw subscription
and written for ``Publisher.publish(bytes)``. Messages only: no node, no spin.

rclpy converts every message between Python and C on each publish and each take: for these two
messages, in the two-process lockstep loop, that was ~30 µs of an iteration of ~170 µs (a bare
loop of the same shape went from 6,000 to 7,700 steps/s with its state and command read and
written as bytes). Here a state is written into a buffer made once (its stamp and three arrays
change), a command is packed in one call, and each is read with ``np.frombuffer`` and
``array.frombytes`` at offsets found from the lengths in the bytes.

The bytes are plain CDR (XCDR1), little endian, as ROS 2's DDS middlewares write them: a 4-byte
encapsulation header, then the fields in order; a uint32 length or count aligned to 4, a
string's bytes with their NUL, a float64 aligned to 8, alignment counted from the end of the
header, no alignment for an empty float64[]. Bytes in any other encoding (big endian, XCDR2)
are read by rclpy's ``deserialize_message`` instead: the same fields, at rclpy's cost. Malformed
bytes raise ``ValueError`` naming what is wrong.
"""

from __future__ import annotations

import array
import struct
import sys
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

#: the encapsulation header of plain CDR, little endian (the second byte: 1)
CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_LITTLE = sys.byteorder == "little"


def _align(p: int, n: int) -> int:
    """Offset p (in the bytes, header included) moved up to a multiple of n from the end of the
    4-byte header."""
    return 4 + ((p - 4 + n - 1) & -n)


def _u32(raw: bytes, p: int) -> tuple[int, int]:
    """(the uint32 at p aligned to 4, the offset after it); ValueError past the end."""
    p = _align(p, 4)
    if p + 4 > len(raw):
        raise ValueError(f"truncated at byte {p} of {len(raw)}")
    return _U32.unpack_from(raw, p)[0], p + 4


def _string(raw: bytes, p: int) -> tuple[str, int]:
    """(the string at p: a uint32 length counting its NUL, then its bytes; the offset after)."""
    length, p = _u32(raw, p)
    end = p + length
    if end > len(raw):
        raise ValueError(f"a string of {length} bytes at byte {p} runs past the end "
                         f"({len(raw)} bytes)")
    try:
        return raw[p:max(end - 1, p)].decode(), end
    except UnicodeDecodeError as exc:
        raise ValueError(f"a string at byte {p} is not UTF-8 ({exc.reason})") from None


def _doubles(raw: bytes, p: int) -> tuple[np.ndarray, int]:
    """(the float64[] at p as a read-only (count,) view of raw, the offset after it)."""
    count, p = _u32(raw, p)
    if count:
        p = _align(p, 8)
    end = p + 8 * count
    if end > len(raw):
        raise ValueError(f"{count} float64 at byte {p} run past the end ({len(raw)} bytes)")
    return np.frombuffer(raw, "<f8", count, p), end


def _encoded(raw: bytes) -> bool:
    """The bytes are plain little-endian CDR, read here (else by rclpy); ValueError when too
    short to be any message."""
    if len(raw) < 8:
        raise ValueError(f"{len(raw)} bytes are too few for a message")
    return raw[:2] == CDR_LE[:2] and _LITTLE


class StateFields(NamedTuple):
    """What the controller reads of a JointState: the stamp (s, ns), the names, and the
    positions and velocities ((k,) each, as the message has them)."""

    sec: int
    nanosec: int
    name: list[str]
    position: Sequence[float]
    velocity: Sequence[float]


class JointStateReader:
    """Reads StateFields from a JointState's CDR bytes. The frame_id and names are decoded once
    per distinct block of them: a sender's come with every state, the same each time (the
    block is self-delimiting, its lengths in it, so equal bytes are equal fields)."""

    def __init__(self) -> None:
        self._head = b""  # the bytes of frame_id and names last decoded (from byte 12)
        self._names: list[str] = []

    def __repr__(self) -> str:
        return f"JointStateReader(names {self._names})"

    def read(self, raw: bytes) -> StateFields:
        """The fields of raw (a serialized sensor_msgs/JointState); ValueError if malformed."""
        if not _encoded(raw):
            return _state_by_rclpy(raw)
        if len(raw) < 12:
            raise ValueError(f"truncated in the stamp ({len(raw)} bytes)")
        sec, nanosec = _STAMP.unpack_from(raw, 4)
        head = self._head
        if head and raw[12:12 + len(head)] == head:
            names, p = self._names, 12 + len(head)
        else:
            _, p = _string(raw, 12)  # header.frame_id
            count, p = _u32(raw, p)
            if count > len(raw):
                raise ValueError(f"{count} names cannot fit in {len(raw)} bytes")
            names = []
            for _ in range(count):
                s, p = _string(raw, p)
                names.append(s)
            self._head, self._names = raw[12:p], names
        position, p = _doubles(raw, p)
        velocity, p = _doubles(raw, p)
        return StateFields(sec, nanosec, names, position, velocity)


def _deserialize(raw: bytes, msg_type):
    """raw as a message of msg_type, by rclpy (any encoding it knows); ValueError if it is none."""
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(raw, msg_type)
    except Exception as exc:  # noqa: BLE001 - rclpy raises its own errors for bad bytes
        raise ValueError(f"rclpy cannot read it either ({exc})") from None


def _state_by_rclpy(raw: bytes) -> StateFields:
    """StateFields of bytes in an encoding other than plain little-endian CDR, by rclpy."""
    from sensor_msgs.msg import JointState

    m = _deserialize(raw, JointState)
    return StateFields(m.header.stamp.sec, m.header.stamp.nanosec, list(m.name), m.position,
                       m.velocity)


class JointStateWriter:
    """A JointState of fixed names and frame_id, its bytes made once: ``write`` fills in the
    stamp and the three arrays ((n,) each, n = len(names)) and returns the message's bytes."""

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        self.n = n = len(names)
        head = bytearray(CDR_LE) + _STAMP.pack(0, 0)
        _put_string(head, frame_id)
        _put_u32(head, len(names))
        for s in names:
            _put_string(head, s)
        self._offsets = []
        for _ in range(3):  # position, velocity, effort
            _put_u32(head, n)
            if n:
                head.extend(bytes(_align(len(head), 8) - len(head)))
            self._offsets.append(len(head))
            head.extend(bytes(8 * n))
        self._buf = head
        self._arrays = struct.Struct(f"<{n}d")

    def __repr__(self) -> str:
        return f"JointStateWriter({self.n} joints, {len(self._buf)} bytes)"

    def write(self, sec: int, nanosec: int, position: Sequence[float],
              velocity: Sequence[float], effort: Sequence[float]) -> bytes:
        """The message's bytes with this stamp and these arrays (n floats each)."""
        buf, pack = self._buf, self._arrays.pack_into
        _STAMP.pack_into(buf, 4, sec, nanosec)
        op, ov, oe = self._offsets
        pack(buf, op, *position)
        pack(buf, ov, *velocity)
        pack(buf, oe, *effort)
        return bytes(buf)


class CommandFields(NamedTuple):
    """What the sim reads of a Float64MultiArray: the label of its first dimension ("" when it
    has none) and its data."""

    label: str
    data: Sequence[float]


def read_command(raw: bytes) -> CommandFields:
    """The fields of raw (a serialized std_msgs/Float64MultiArray): the data as an
    array('d'); ValueError if malformed. (Offsets kept 4-aligned inline: this runs on every
    step, before the sim steps.)"""
    if not _encoded(raw):
        return _command_by_rclpy(raw)
    n = len(raw)
    dims = _U32.unpack_from(raw, 4)[0]
    if 12 * dims > n:
        raise ValueError(f"{dims} dimensions cannot fit in {n} bytes")
    label, p = "", 8
    for i in range(dims):  # each: label (a string), size, stride
        if p + 4 > n:
            raise ValueError(f"truncated at byte {p} of {n}")
        end = p + 4 + _U32.unpack_from(raw, p)[0]
        if end > n:
            raise ValueError(f"a label at byte {p} runs past the end ({n} bytes)")
        if i == 0:
            try:
                label = raw[p + 4:max(end - 1, p + 4)].decode()
            except UnicodeDecodeError as exc:
                raise ValueError(f"the label is not UTF-8 ({exc.reason})") from None
        p = end + (-end % 4) + 8
    if p + 8 > n:  # data_offset, then the data's count
        raise ValueError(f"truncated at byte {p} of {n}")
    count = _U32.unpack_from(raw, p + 4)[0]
    p += 8
    if count:
        p += -(p - 4) % 8
    end = p + 8 * count
    if end > n:
        raise ValueError(f"{count} float64 at byte {p} run past the end ({n} bytes)")
    data = array.array("d")
    data.frombytes(raw[p:end])
    return CommandFields(label, data)


def _command_by_rclpy(raw: bytes) -> CommandFields:
    """CommandFields of bytes in an encoding other than plain little-endian CDR, by rclpy."""
    from std_msgs.msg import Float64MultiArray

    m = _deserialize(raw, Float64MultiArray)
    return CommandFields(m.layout.dim[0].label if m.layout.dim else "", m.data)


#: (label bytes, floats) -> the Struct of a one-dimension Float64MultiArray of those lengths
_COMMANDS: dict[tuple[int, int], struct.Struct] = {}


def _command_struct(label_len: int, k: int) -> struct.Struct:
    """The layout of a one-dimension Float64MultiArray with a label of label_len bytes and k
    floats: header, dims (1), the label's length and bytes, its NUL and padding to 4, size,
    stride, data_offset, the count, padding to 8 when k > 0, the floats."""
    layout = _COMMANDS.get((label_len, k))
    if layout is None:
        after_label = 12 + label_len + 1
        pad = -(after_label - 4) % 4
        p = after_label + pad + 16
        pad8 = -(p - 4) % 8 if k else 0
        layout = struct.Struct(f"<4sII{label_len}s{1 + pad}xIIII{pad8}x{k}d")
        if len(_COMMANDS) > 64:
            _COMMANDS.clear()
        _COMMANDS[(label_len, k)] = layout
    return layout


def command_bytes(label: str, size: int, stride: int, data: np.ndarray) -> bytes:
    """A Float64MultiArray of one dimension (label, size, stride), data_offset 0 and data
    ((k,) float64), as bytes, packed in one call."""
    b = label.encode()
    values = data.tolist()
    return _command_struct(len(b), len(values)).pack(CDR_LE, 1, len(b) + 1, b, size, stride,
                                                      0, len(values), *values)


def _put_u32(buf: bytearray, x: int) -> None:
    buf.extend(bytes(_align(len(buf), 4) - len(buf)))
    buf.extend(_U32.pack(x))


def _put_string(buf: bytearray, s: str) -> None:
    b = s.encode()
    _put_u32(buf, len(b) + 1)
    buf.extend(b + b"\x00")
