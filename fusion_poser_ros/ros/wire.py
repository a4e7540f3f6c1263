"""The estimator's messages in their serialized (CDR) form: inputs read, BodyPose and TF
written.

Six IMUs at 60 Hz and a head tracker at 72 Hz are ~430 messages a second per body. rclpy
builds a Python object per message (its constructor checks every field in Python), and
that cost more of the input thread than the estimator's own per-sample work
(docs/ros.md, "Cheap per body"). The subscriptions take the raw bytes instead, and this
module reads the few fields the estimator uses with one ``numpy.frombuffer``; BodyPose
(21 joints) and the TF of each pose go out as bytes written here for the same reason, and
so do the sensors' messages where the serial drivers and the mocap player publish them
(~75 us a message as an object, ~15 as bytes, on the same cores as the estimator).

Plain CDR (XCDR1, what rmw_fastrtps and rmw_cyclonedds put on the wire for ROS 2 types):
a 4-byte encapsulation header (0x00 0x01 little endian, 0x00 0x00 big endian), then the
fields in order, each aligned to its size from the end of the header. Any other
encapsulation is handed to rclpy's own deserializer, so nothing valid is refused.
"""

from __future__ import annotations

import functools
import struct
from typing import NamedTuple

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Imu

from .. import skeleton
from .conversions import NO_DATA_COVARIANCE, covariance, from_imu, from_pose_stamped, stamp_parts

_ENDIAN = {b"\x00\x01": "<", b"\x00\x00": ">"}   # plain CDR little / big endian
_HEADER = 4                                          # the encapsulation header


class Stamped(NamedTuple):
    """The fields of one input message the estimator takes (core conventions)."""

    stamp: float          # header.stamp, seconds
    frame_id: str         # header.frame_id
    quaternion: np.ndarray  # (w, x, y, z) as sent (unnormalised; the estimator checks it)
    vector: np.ndarray    # Imu: linear_acceleration; PoseStamped: position


def _header(data: bytes, what: str) -> tuple[str, float, str, int] | None:
    """(byte order, stamp, frame_id, offset of the first field after the header), or None
    for an encapsulation this reader does not handle."""
    order = _ENDIAN.get(bytes(data[:2]))
    if order is None:
        return None
    if len(data) < _HEADER + 12:
        raise ValueError(f"{what}: {len(data)} bytes, too short for a header")
    sec, nanosec, n = struct.unpack_from(order + "iII", data, _HEADER)
    start = _HEADER + 12
    if n == 0 or start + n > len(data):
        raise ValueError(f"{what}: header.frame_id length {n} does not fit in "
                         f"{len(data)} bytes")
    frame_id = bytes(data[start:start + n - 1]).decode("utf-8", "replace")  # n counts NUL
    offset = start + n
    offset += -(offset - _HEADER) % 8                  # float64 alignment
    return order, sec + nanosec * 1e-9, frame_id, offset


def _doubles(data: bytes, order: str, offset: int, count: int, what: str) -> np.ndarray:
    if offset + 8 * count > len(data):
        raise ValueError(f"{what}: {len(data)} bytes, truncated (needs "
                         f"{offset + 8 * count})")
    return np.frombuffer(data, np.dtype(order + "f8"), count, offset)


def _deserialized(data: bytes, msg_type, what: str):
    """Another encapsulation than plain CDR: rclpy's deserializer, its error a ValueError."""
    try:
        return deserialize_message(bytes(data), msg_type)
    except RuntimeError as e:             # rclpy's RMWError: not a valid message
        raise ValueError(f"{what}: {len(data)} bytes that do not deserialize "
                         f"({str(e).split(',')[0]})") from None


def _read(data: bytes, what: str, count: int, q_at: int, v_at: int, fallback) -> Stamped:
    """A message of ``count`` float64 after its header, the quaternion (x, y, z, w) at
    ``q_at`` and the vector at ``v_at``; ``fallback()`` for another encapsulation."""
    head = _header(data, what)
    if head is None:
        return fallback()
    order, stamp, frame_id, offset = head
    v = _doubles(data, order, offset, count, what)
    q = v[q_at:q_at + 4]
    return Stamped(stamp, frame_id, np.array([q[3], q[0], q[1], q[2]]),
                   np.array(v[v_at:v_at + 3]))


def imu(data: bytes) -> Stamped:
    """A serialized sensor_msgs/Imu: stamp, frame_id, orientation (w, x, y, z) and
    linear_acceleration. ValueError (naming the field) if it is malformed."""
    def by_rclpy() -> Stamped:
        msg = _deserialized(data, Imu, "sensor_msgs/Imu")
        stamp, q, a = from_imu(msg)
        return Stamped(stamp, msg.header.frame_id, q, a)
    # orientation (4), orientation_covariance (9), angular_velocity (3) and its covariance
    # (9), linear_acceleration (3) and its covariance (9)
    return _read(data, "sensor_msgs/Imu", 37, 0, 25, by_rclpy)


def pose_stamped(data: bytes) -> Stamped:
    """A serialized geometry_msgs/PoseStamped: stamp, frame_id, orientation (w, x, y, z)
    and position. ValueError (naming the field) if it is malformed."""
    def by_rclpy() -> Stamped:
        msg = _deserialized(data, PoseStamped, "geometry_msgs/PoseStamped")
        stamp, p, q = from_pose_stamped(msg)
        return Stamped(stamp, msg.header.frame_id, q, p)
    return _read(data, "geometry_msgs/PoseStamped", 7, 3, 0, by_rclpy)   # position, orientation


# --------------------------------------------------------------------------- messages out


class _Writer:
    """Plain CDR, little endian, the way the middleware writes it (fields aligned to their
    size from the end of the encapsulation header)."""

    def __init__(self):
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        self.buf += bytes(-(len(self.buf) - _HEADER) % n)

    def pack(self, fmt: str, *values) -> None:
        self.align(struct.calcsize(fmt[1]))
        self.buf += struct.pack(fmt, *values)

    def string(self, text: str) -> None:
        data = text.encode("utf-8")
        self.pack("<I", len(data) + 1)
        self.buf += data + b"\x00"

    def doubles(self, values: np.ndarray) -> None:
        self.align(8)
        self.buf += np.ascontiguousarray(values, dtype="<f8").tobytes()


@functools.cache
def _joint_names() -> bytes:
    """BodyPose.joint_names' bytes after its count, which is 4-aligned (as each string)."""
    w = _Writer()
    for n in skeleton.JOINTS:
        w.string(n)
    return bytes(w.buf[_HEADER:])


def body_pose(estimate, body_id: str, frame_id: str) -> bytes:
    """fusion_poser_ros/BodyPose of a ``runtime.PoseEstimate``, serialized: the same
    message as ``conversions.body_pose_message`` (a test holds them equal), for 1/15 of
    its cost (Python message objects are built field by field)."""
    w = _Writer()
    w.pack("<iI", *stamp_parts(estimate.stamp))
    w.string(frame_id)
    w.string(str(body_id))
    w.pack("<B", int(estimate.state))
    w.string(estimate.reason)
    if estimate.has_pose:
        n = len(skeleton.JOINTS)
        w.pack("<I", n)
        w.buf += _joint_names()
        w.pack("<I", n)
        w.doubles(estimate.positions)
        w.pack("<I", n)
        w.doubles(np.asarray(estimate.orientations)[:, [1, 2, 3, 0]])   # (x, y, z, w)
        w.doubles(estimate.root_velocity)
    else:
        w.pack("<III", 0, 0, 0)
        w.doubles(np.zeros(3))
    w.pack("<f", float(estimate.latency_ms))
    return bytes(w.buf)


def _header_out(stamp: float, frame_id: str) -> _Writer:
    w = _Writer()
    w.pack("<iI", *stamp_parts(stamp))
    w.string(frame_id)
    w.align(8)
    return w


def imu_message(stamp: float, frame_id: str, orientation_wxyz, linear_acceleration,
                angular_velocity=None, orientation_variance=None,
                acceleration_variance=None, angular_velocity_variance=None) -> bytes:
    """sensor_msgs/Imu, serialized: the message ``conversions.imu_message`` builds from the
    same arguments (a test holds them equal), for a fifth of its cost."""
    w = _header_out(stamp, frame_id)
    qw, qx, qy, qz = np.asarray(orientation_wxyz, dtype=np.float64).reshape(4).tolist()
    if angular_velocity is None:
        gyro, gyro_cov = [0.0, 0.0, 0.0], list(NO_DATA_COVARIANCE)
    else:
        gyro = np.asarray(angular_velocity, dtype=np.float64).reshape(3).tolist()
        gyro_cov = covariance(angular_velocity_variance)
    acc = np.asarray(linear_acceleration, dtype=np.float64).reshape(3).tolist()
    w.buf += struct.pack("<37d", qx, qy, qz, qw, *covariance(orientation_variance), *gyro,
                         *gyro_cov, *acc, *covariance(acceleration_variance))
    return bytes(w.buf)


def pose_stamped_message(stamp: float, frame_id: str, position, orientation_wxyz) -> bytes:
    """geometry_msgs/PoseStamped, serialized: the message ``conversions.pose_stamped``
    builds (a test holds them equal)."""
    w = _header_out(stamp, frame_id)
    p = np.asarray(position, dtype=np.float64).reshape(3).tolist()
    qw, qx, qy, qz = np.asarray(orientation_wxyz, dtype=np.float64).reshape(4).tolist()
    w.buf += struct.pack("<7d", *p, qx, qy, qz, qw)
    return bytes(w.buf)


@functools.lru_cache(maxsize=8)
def _names(names: tuple[str, ...]) -> bytes:
    """A string sequence, its count first: inside it nothing is aligned to more than 4, so
    the block is the same wherever it starts 4-aligned."""
    w = _Writer()
    w.pack("<I", len(names))
    for n in names:
        w.string(n)
    return bytes(w.buf[_HEADER:])


def joint_state_message(stamp: float, frame_id: str, names: tuple[str, ...],
                        positions) -> bytes:
    """sensor_msgs/JointState with names and positions only (no velocity or effort, as
    robot_state_publisher reads it), serialized: the message the estimator node built
    from the same values (a test holds them equal), without a Python float per angle."""
    w = _Writer()
    w.pack("<iI", *stamp_parts(stamp))
    w.string(frame_id)
    w.align(4)
    w.buf += _names(tuple(names))
    values = np.asarray(positions, dtype=np.float64).reshape(-1)
    if len(values) != len(names):
        raise ValueError(f"JointState: {len(values)} positions for {len(names)} names")
    w.pack("<I", len(values))
    w.doubles(values)
    w.pack("<II", 0, 0)          # velocity, effort: empty
    return bytes(w.buf)


def tf_message(stamp: float, transforms) -> bytes:
    """tf2_msgs/TFMessage, serialized: ``transforms`` (parent, child, translation (3,),
    rotation (w, x, y, z)) all at ``stamp``; the message ``conversions.transform`` builds
    (a test holds them equal), without a Python object per field."""
    sec, nanosec = stamp_parts(stamp)
    w = _Writer()
    w.pack("<I", len(transforms))
    for parent, child, translation, rotation in transforms:
        w.pack("<iI", sec, nanosec)
        w.string(parent)
        w.string(child)
        q = np.asarray(rotation, dtype=np.float64).reshape(4)
        w.doubles(np.concatenate([np.asarray(translation, dtype=np.float64).reshape(3),
                                  q[[1, 2, 3, 0]]]))
    return bytes(w.buf)
