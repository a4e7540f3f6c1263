"""Core values <-> ROS messages: the one module where quaternion order flips.

Inside the core quaternions are numpy (w, x, y, z); geometry_msgs/Quaternion is (x, y, z, w).
Every node, driver and bag tool converts through the functions here.
Times: float seconds <-> builtin_interfaces/Time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point,
    Pose,
    PoseStamped,
    Quaternion,
    TransformStamped,
    Vector3,
)
from sensor_msgs.msg import Imu
from std_msgs.msg import Header

# --------------------------------------------------------------------------- time


def stamp_parts(t: float) -> tuple[int, int]:
    """Seconds (>= 0) as builtin_interfaces/Time's (sec, nanosec), nanoseconds rounded."""
    ns = int(round(float(t) * 1e9))
    if ns < 0:
        raise ValueError(f"negative stamp {t} s cannot be a builtin_interfaces/Time")
    return ns // 1_000_000_000, ns % 1_000_000_000


def to_time(t: float) -> Time:
    """Seconds (>= 0) as builtin_interfaces/Time (nanoseconds rounded)."""
    sec, nanosec = stamp_parts(t)
    return Time(sec=sec, nanosec=nanosec)


def from_time(stamp) -> float:
    """builtin_interfaces/Time (or anything with sec and nanosec) as float seconds."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def header(t: float, frame_id: str) -> Header:
    return Header(stamp=to_time(t), frame_id=frame_id)


# --------------------------------------------------------------------------- quaternions


def to_quaternion(q_wxyz) -> Quaternion:
    """Core (w, x, y, z) -> geometry_msgs/Quaternion (x, y, z, w)."""
    w, x, y, z = (float(v) for v in np.asarray(q_wxyz, dtype=np.float64).reshape(4))
    return Quaternion(x=x, y=y, z=z, w=w)


def from_quaternion(q) -> np.ndarray:
    """geometry_msgs/Quaternion -> core (w, x, y, z), unnormalised (callers check it)."""
    return np.array([q.w, q.x, q.y, q.z], dtype=np.float64)


def to_point(p) -> Point:
    x, y, z = (float(v) for v in np.asarray(p, dtype=np.float64).reshape(3))
    return Point(x=x, y=y, z=z)


def to_vector3(v) -> Vector3:
    x, y, z = (float(c) for c in np.asarray(v, dtype=np.float64).reshape(3))
    return Vector3(x=x, y=y, z=z)


def from_xyz(v) -> np.ndarray:
    """geometry_msgs Point / Vector3 -> (3,) array."""
    return np.array([v.x, v.y, v.z], dtype=np.float64)


# --------------------------------------------------------------------------- sensor_msgs/Imu


# REP-145: a covariance whose first element is -1 says the field holds no data.
NO_DATA_COVARIANCE = (-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def covariance(value: float | Sequence[float] | None) -> list[float]:
    """A REP-145 covariance from a variance (diagonal), nine values, or None (unknown: zeros)."""
    if value is None:
        return [0.0] * 9
    if np.isscalar(value):
        v = float(value)          # type: ignore[arg-type]
        return [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]
    out = [float(c) for c in value]  # type: ignore[union-attr]
    if len(out) != 9:
        raise ValueError(f"a covariance has 9 values, got {len(out)}")
    return out


def imu_message(t: float, frame_id: str, orientation_wxyz, linear_acceleration,
                angular_velocity=None, orientation_variance=None,
                acceleration_variance=None, angular_velocity_variance=None) -> Imu:
    """sensor_msgs/Imu as REP-145: orientation in the sensor's world frame (ENU),
    linear_acceleration as the accelerometer measures it (gravity included).

    Variances (rad^2, (m/s^2)^2, (rad/s)^2): a scalar for the diagonal, nine values, or None
    for unknown (all zeros). No angular velocity: its covariance[0] is -1 (REP-145).
    """
    msg = Imu(header=header(t, frame_id))
    msg.orientation = to_quaternion(orientation_wxyz)
    msg.orientation_covariance = covariance(orientation_variance)
    msg.linear_acceleration = to_vector3(linear_acceleration)
    msg.linear_acceleration_covariance = covariance(acceleration_variance)
    if angular_velocity is None:
        msg.angular_velocity_covariance = list(NO_DATA_COVARIANCE)
    else:
        msg.angular_velocity = to_vector3(angular_velocity)
        msg.angular_velocity_covariance = covariance(angular_velocity_variance)
    return msg


def from_imu(msg: Imu) -> tuple[float, np.ndarray, np.ndarray]:
    """(stamp s, orientation (w, x, y, z), linear acceleration (3,)) of a sensor_msgs/Imu."""
    return (from_time(msg.header.stamp), from_quaternion(msg.orientation),
            from_xyz(msg.linear_acceleration))


# --------------------------------------------------------------------------- poses and TF


def pose_stamped(t: float, frame_id: str, position, orientation_wxyz) -> PoseStamped:
    return PoseStamped(header=header(t, frame_id),
                       pose=Pose(position=to_point(position),
                                 orientation=to_quaternion(orientation_wxyz)))


def from_pose_stamped(msg: PoseStamped) -> tuple[float, np.ndarray, np.ndarray]:
    """(stamp s, position (3,), orientation (w, x, y, z))."""
    return (from_time(msg.header.stamp), from_xyz(msg.pose.position),
            from_quaternion(msg.pose.orientation))


def transform(t: float, parent: str, child: str, translation, rotation_wxyz
              ) -> TransformStamped:
    msg = TransformStamped(header=header(t, parent), child_frame_id=child)
    tr = msg.transform.translation
    tr.x, tr.y, tr.z = (float(v) for v in np.asarray(translation, dtype=np.float64).reshape(3))
    msg.transform.rotation = to_quaternion(rotation_wxyz)
    return msg


def from_transform(msg: TransformStamped) -> tuple[float, str, str, np.ndarray, np.ndarray]:
    """(stamp s, parent, child, translation (3,), rotation (w, x, y, z))."""
    return (from_time(msg.header.stamp), msg.header.frame_id, msg.child_frame_id,
            from_xyz(msg.transform.translation), from_quaternion(msg.transform.rotation))


def finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


# --------------------------------------------------------------------------- our messages


def body_pose_message(estimate, body_id: str, frame_id: str):
    """fusion_poser_ros/BodyPose of a ``runtime.PoseEstimate`` (arrays empty without a pose)."""
    from fusion_poser_ros.msg import BodyPose

    from .. import skeleton

    msg = BodyPose(header=header(estimate.stamp, frame_id), body_id=str(body_id))
    msg.state = int(estimate.state)
    msg.state_reason = estimate.reason
    msg.latency_ms = float(estimate.latency_ms)
    if estimate.has_pose:
        msg.joint_names = list(skeleton.JOINTS)
        msg.positions = [to_point(p) for p in estimate.positions]
        msg.orientations = [to_quaternion(q) for q in estimate.orientations]
        msg.root_velocity = to_vector3(estimate.root_velocity)
    return msg


def from_body_pose(msg) -> tuple[float, int, np.ndarray, np.ndarray]:
    """(stamp s, state, positions (J, 3), orientations (J, 4) w, x, y, z) of a BodyPose."""
    pos = np.array([[p.x, p.y, p.z] for p in msg.positions], dtype=np.float64).reshape(-1, 3)
    q = np.array([[o.w, o.x, o.y, o.z] for o in msg.orientations],
                 dtype=np.float64).reshape(-1, 4)
    return from_time(msg.header.stamp), int(msg.state), pos, q


def sensor_status_message(health, frame_id: str, topic: str):
    """fusion_poser_ros/SensorStatus of a ``runtime.SensorHealth``."""
    from fusion_poser_ros.msg import SensorStatus

    return SensorStatus(name=health.name, topic=topic, frame_id=frame_id,
                        rate_hz=float(health.rate_hz), age_s=float(health.age_s),
                        received=int(health.accepted), rejected=int(health.rejected))
