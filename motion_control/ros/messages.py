"""Conversions between ROS messages and the pure types (messages only; no node, no rclpy spin)."""

from __future__ import annotations

import array

import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, Twist
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from motion_control.core.errors import TrajectoryError
from motion_control.core.task_trajectory import TaskPoint, unit_quaternion_matrix
from motion_control.core.trajectory import Point


def stamp_to_sec(stamp: Time | Duration) -> float:
    """A builtin_interfaces/Time (or Duration, or anything with ``sec`` and ``nanosec``, such as
    cdr.StateFields) as seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_to_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time (or anything with ``sec`` and ``nanosec``, such as
    cdr.StateFields) as integer nanoseconds (exact: the lockstep answer label)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class DiagnosticsMessage:
    """One node's /diagnostics message (a DiagnosticArray of one DiagnosticStatus), kept and
    refilled at each publish: the KeyValue of a key is made once and only its value changes.
    Made anew each time, the 30-odd KeyValues of the controller's status took ~60 µs of the
    ~220 µs a publish held the loop thread in-process (0.7 ms live)."""

    def __init__(self, name: str, hardware_id: str) -> None:
        self.msg = DiagnosticArray(status=[DiagnosticStatus(name=name, hardware_id=hardware_id)])
        self._kept: dict[str, KeyValue] = {}

    def __repr__(self) -> str:
        return f"DiagnosticsMessage({self.status.name!r}, {len(self._kept)} keys)"

    @property
    def status(self) -> DiagnosticStatus:
        return self.msg.status[0]

    def fill(self, level: bytes, message: str, values: dict[str, str]) -> DiagnosticStatus:
        """The status with this level, message and key → value (in that order); returned, and
        refilled by the next call."""
        kept = self._kept
        out = []
        for k, v in values.items():
            kv = kept.get(k)
            if kv is None:
                kv = kept[k] = KeyValue(key=k)
            kv.value = v
            out.append(kv)
        s = self.status
        s.level, s.message, s.values = level, message, out
        return s


#: message class -> its field names (get_fields_and_field_types copies a dict per call)
_FIELDS: dict[type, tuple[str, ...]] = {}


def _feed(h, value) -> None:
    """Feed a message's field values to the hash h, each tagged and length-prefixed, the same
    for the sender's message and the receiver's copy: a message field by field (names too), a
    float64[] (array('d')) or fixed-size array (numpy) as its bytes, a sequence element by
    element, anything else (numbers, strings) as its repr."""
    fields = _FIELDS.get(type(value))
    if fields is None and hasattr(value, "get_fields_and_field_types"):
        fields = _FIELDS[type(value)] = tuple(value.get_fields_and_field_types())
    if fields is not None:
        h.update(b"{")
        for f in fields:
            h.update(f.encode())
            _feed(h, getattr(value, f))
        h.update(b"}")
    elif isinstance(value, (array.array, np.ndarray)):
        raw = value.tobytes()
        kind = value.typecode if isinstance(value, array.array) else str(value.dtype)
        h.update(b"a" + kind.encode() + len(raw).to_bytes(8, "little") + raw)
    elif isinstance(value, (list, tuple)):
        h.update(b"[" + len(value).to_bytes(8, "little"))
        for x in value:
            _feed(h, x)
    else:
        r = repr(value).encode()
        h.update(b"v" + len(r).to_bytes(8, "little") + r)


def digest(msg) -> str:
    """16 hex digits of the SHA-256 of the message's field values: how ~/trajectory_status
    names the message it answers (sender and controller compute it from the same values; no
    clock, executor or log format involved). Not of the CDR bytes: their padding is not
    zeroed, so one message serializes to different bytes. Float arrays are hashed as their
    bytes: the repr of every value made a 1,000-point trajectory's digest ~30-50 ms of the
    controller's loop thread."""
    import hashlib

    h = hashlib.sha256()
    _feed(h, msg)
    return h.hexdigest()[:16]


def sec_to_stamp(t: float) -> Time:
    """Seconds as a builtin_interfaces/Time."""
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def trajectory_points(msg: JointTrajectory) -> list[Point]:
    """The message's points as Points (validation happens in trajectory.validate)."""
    return [Point(p.positions, p.velocities, p.accelerations,
                  stamp_to_sec(p.time_from_start)) for p in msg.points]


def pose_to_se3(pose: Pose, where: str = "pose") -> pin.SE3:
    """T of a geometry_msgs/Pose; TrajectoryError for non-finite or non-unit input."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z])
    if not np.isfinite(p).all():
        raise TrajectoryError(f"{where}: position {p.tolist()} is not finite")
    o = pose.orientation
    return pin.SE3(unit_quaternion_matrix([o.x, o.y, o.z, o.w], where), p)


def se3_to_pose(T: pin.SE3, pose: Pose) -> Pose:
    """Fill a geometry_msgs/Pose from T."""
    q = pin.Quaternion(T.rotation)
    pose.position.x, pose.position.y, pose.position.z = (float(x) for x in T.translation)
    pose.orientation.x, pose.orientation.y = float(q.x), float(q.y)
    pose.orientation.z, pose.orientation.w = float(q.z), float(q.w)
    return pose


def _twist(t: Twist) -> list[float]:
    return [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]


def task_points(msg: MultiDOFJointTrajectory) -> list[TaskPoint]:
    """The points of a MultiDOFJointTrajectory of one frame: transforms, and
    velocities/accelerations (empty: not given) as TaskPoints (validated later, whole)."""
    points = []
    for i, p in enumerate(msg.points):
        if len(p.transforms) != 1 or len(p.velocities) > 1 or len(p.accelerations) > 1:
            raise TrajectoryError(f"point {i}: {len(p.transforms)} transforms, "
                                  f"{len(p.velocities)} velocities, {len(p.accelerations)} "
                                  "accelerations; give 1 transform and 0 or 1 of the others")
        tr, r = p.transforms[0].translation, p.transforms[0].rotation
        points.append(TaskPoint(
            [tr.x, tr.y, tr.z], [r.x, r.y, r.z, r.w],
            _twist(p.velocities[0]) if p.velocities else (),
            _twist(p.accelerations[0]) if p.accelerations else (),
            stamp_to_sec(p.time_from_start)))
    return points
