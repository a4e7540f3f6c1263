"""``ros.wire`` reads the estimator's inputs from their CDR bytes: checked against rclpy's
own serializer and deserializer (the middleware's), for every frame_id length (each
padding before the first float64), odd values, both byte orders and bad bytes."""

import struct

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from fusion_poser_ros.ros import conversions as cv  # noqa: E402
from fusion_poser_ros.ros import wire  # noqa: E402


def imu_message(rng, frame_id: str) -> Imu:
    q = rng.normal(size=4)
    msg = cv.imu_message(float(rng.uniform(0, 2e9)), frame_id, q, rng.normal(size=3) * 20,
                         angular_velocity=rng.normal(size=3), orientation_variance=1e-4,
                         acceleration_variance=rng.normal(size=9).tolist())
    return msg


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True))


@pytest.mark.parametrize("n", range(0, 18))
def test_imu_as_rclpy_reads_it_for_every_padding(n):
    rng = np.random.default_rng(n)
    frame_id = "abcdefghijklmnopq"[:n]
    msg = imu_message(rng, frame_id)
    got = wire.imu(serialize_message(msg))
    stamp, q, a = cv.from_imu(msg)
    assert got.stamp == stamp and got.frame_id == frame_id
    assert same(got.quaternion, q) and same(got.vector, a)


@pytest.mark.parametrize("n", [0, 3, 8, 11])
def test_pose_stamped_as_rclpy_reads_it(n):
    rng = np.random.default_rng(100 + n)
    frame_id = "tracking_frame"[:n]
    msg = cv.pose_stamped(12.25, frame_id, rng.normal(size=3), rng.normal(size=4))
    got = wire.pose_stamped(serialize_message(msg))
    stamp, p, q = cv.from_pose_stamped(msg)
    assert got.stamp == stamp and got.frame_id == frame_id
    assert same(got.quaternion, q) and same(got.vector, p)


def test_nan_inf_and_unicode_pass_through_for_the_estimator_to_judge():
    msg = Imu()
    msg.header.frame_id = "imu_\u00e9"          # two UTF-8 bytes
    msg.orientation.x, msg.orientation.w = float("nan"), float("inf")
    msg.linear_acceleration.z = -0.0
    got = wire.imu(serialize_message(msg))
    assert got.frame_id == "imu_\u00e9"
    assert np.isnan(got.quaternion[1]) and np.isinf(got.quaternion[0])
    assert got.vector[2] == 0.0 and np.signbit(got.vector[2])


def big_endian(data: bytes, doubles: int) -> bytes:
    """The same message in big-endian plain CDR (encapsulation 0x0000)."""
    sec, nanosec, n = struct.unpack_from("<iII", data, 4)
    start = 16 + n
    offset = start + (-(start - 4) % 8)
    values = struct.unpack_from(f"<{doubles}d", data, offset)
    return (b"\x00\x00\x00\x00" + struct.pack(">iII", sec, nanosec, n) + data[16:offset]
            + struct.pack(f">{doubles}d", *values))


def test_big_endian_reads_as_rclpy_reads_it():
    msg = imu_message(np.random.default_rng(7), "imu_pelvis")
    data = big_endian(serialize_message(msg), 37)
    ref = deserialize_message(data, Imu)         # the middleware takes it too
    got = wire.imu(data)
    stamp, q, a = cv.from_imu(ref)
    assert got.stamp == stamp and got.frame_id == "imu_pelvis"
    assert same(got.quaternion, q) and same(got.vector, a)


def test_other_encapsulations_go_to_rclpy():
    msg = cv.pose_stamped(3.5, "tracking", [1, 2, 3], [1, 0, 0, 0])
    data = b"\x00\x07" + serialize_message(msg)[2:]   # not plain CDR: rclpy decides
    got = wire.pose_stamped(data)
    assert got.frame_id == "tracking" and got.stamp == 3.5


@pytest.mark.parametrize("cut", [0, 1, 10, 20, 40, 323])
def test_bytes_cut_short_are_a_value_error_naming_the_type(cut):
    data = serialize_message(imu_message(np.random.default_rng(1), "imu_head"))
    assert len(data) == 324            # 4 + 12 + 9 ("imu_head" and NUL) + 3 + 37 * 8
    with pytest.raises(ValueError, match="sensor_msgs/Imu"):
        wire.imu(data[:cut])


def test_a_frame_id_longer_than_the_message_is_refused():
    data = bytearray(serialize_message(cv.pose_stamped(1.0, "t", [0, 0, 0], [1, 0, 0, 0])))
    struct.pack_into("<I", data, 12, 10_000)
    with pytest.raises(ValueError, match="frame_id length 10000"):
        wire.pose_stamped(bytes(data))


def estimates():
    """Poses as the estimator outputs them: with a body, without, odd reasons."""
    from fusion_poser_ros.runtime.estimates import PoseEstimate, State

    rng = np.random.default_rng(3)
    q = rng.normal(size=(21, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    yield PoseEstimate(stamp=1765987654.123456789, frame=5, state=State.TRACKING, reason="",
                       positions=rng.normal(size=(21, 3)), orientations=q,
                       root_velocity=rng.normal(size=3), latency_ms=23.25)
    for n in range(4):          # every alignment of the strings before the arrays
        yield PoseEstimate(stamp=12.5 + n, frame=n, state=State.DEGRADED,
                           reason="imu/left_wrist/data stale 0.42 s \u00e9"[:30 + n],
                           positions=rng.normal(size=(21, 3)), orientations=q,
                           root_velocity=np.zeros(3), latency_ms=1e-3)
    yield PoseEstimate(stamp=0.0, frame=0, state=State.LOST, reason="no sample for 1.2 s")
    yield PoseEstimate(stamp=3.0, frame=90, state=State.WAITING, reason="")


@pytest.mark.parametrize("body_id", ["1", "left_player"])
def test_body_pose_bytes_are_the_message_conversions_builds(body_id):
    from fusion_poser_ros.msg import BodyPose

    for e in estimates():
        ref = cv.body_pose_message(e, body_id, "tracking")
        # as a subscriber gets it: through the middleware's own bytes (latency_ms float32)
        ref = deserialize_message(serialize_message(ref), BodyPose)
        got = deserialize_message(wire.body_pose(e, body_id, "tracking"), BodyPose)
        assert got == ref, e.state
        assert len(got.positions) == (21 if e.has_pose else 0)


@pytest.mark.parametrize("count", [1, 2, 23])
def test_tf_bytes_are_the_message_conversions_builds(count):
    from tf2_msgs.msg import TFMessage

    rng = np.random.default_rng(count)
    rows = []
    for i in range(count):               # frame names of every length mod 8 (each padding)
        q = rng.normal(size=4)
        rows.append(("body_1/" + "p" * (i % 9), "body_1/child" + "c" * (i % 7),
                     rng.normal(size=3), q / np.linalg.norm(q)))
    stamp = 1765987654.123456789
    ref = TFMessage(transforms=[cv.transform(stamp, *r) for r in rows])
    got = deserialize_message(wire.tf_message(stamp, rows), TFMessage)
    assert got == ref          # (not the bytes: rclpy leaves its padding uninitialised)
    assert len(got.transforms) == count


@pytest.mark.parametrize("n", range(0, 9))
def test_imu_bytes_are_the_message_conversions_builds(n):
    """The sensors' messages as the drivers and the mocap player publish them: every
    frame_id padding, known and unknown covariances, with and without angular velocity."""
    rng = np.random.default_rng(200 + n)
    frame_id = "imu_left_wrist"[:n + 5]
    stamp = float(rng.uniform(0, 2e9))
    q, a = rng.normal(size=4), rng.normal(size=3) * 20
    for extra in ({}, {"orientation_variance": 1e-4, "acceleration_variance": 0.04},
                  {"angular_velocity": rng.normal(size=3),
                   "acceleration_variance": rng.normal(size=9).tolist(),
                   "angular_velocity_variance": 2e-3}):
        ref = cv.imu_message(stamp, frame_id, q, a, **extra)
        got = deserialize_message(wire.imu_message(stamp, frame_id, q, a, **extra), Imu)
        assert got == ref, extra
        assert wire.imu(wire.imu_message(stamp, frame_id, q, a, **extra)).stamp == \
            cv.from_imu(ref)[0]


@pytest.mark.parametrize("n", [0, 3, 8, 11])
def test_pose_stamped_bytes_are_the_message_conversions_builds(n):
    from geometry_msgs.msg import PoseStamped

    rng = np.random.default_rng(300 + n)
    frame_id = "tracking_frame"[:n]
    p, q = rng.normal(size=3), rng.normal(size=4)
    ref = cv.pose_stamped(1765987654.123456789, frame_id, p, q)
    got = deserialize_message(wire.pose_stamped_message(1765987654.123456789, frame_id, p, q),
                              PoseStamped)
    assert got == ref


def test_written_stamps_and_shapes_are_checked_as_conversions_checks_them():
    with pytest.raises(ValueError, match="negative stamp -1"):
        wire.imu_message(-1.0, "imu_head", [1, 0, 0, 0], [0, 0, 9.8])
    with pytest.raises(ValueError, match="negative stamp -2"):
        wire.pose_stamped_message(-2.0, "tracking", [0, 0, 0], [1, 0, 0, 0])
    with pytest.raises(ValueError):
        wire.imu_message(1.0, "imu_head", [1, 0, 0], [0, 0, 9.8])
    with pytest.raises(ValueError, match="9 values"):
        wire.imu_message(1.0, "imu_head", [1, 0, 0, 0], [0, 0, 9.8], orientation_variance=[1, 2])


@pytest.mark.parametrize("n", [0, 1, 2, 3, 5])
def test_joint_state_bytes_are_the_message_the_node_built(n):
    """Every frame_id and name padding; the names of the body's URDF included."""
    from sensor_msgs.msg import JointState

    from fusion_poser_ros import body_model

    rng = np.random.default_rng(400 + n)
    frame_id = "body_1/body_root"[:n + 9]
    for names in (tuple(body_model.revolute_joint_names()), ("a", "bb", "ccc", "dddd")[:n]):
        angles = rng.normal(size=len(names))
        ref = JointState(header=cv.header(1765987654.25, frame_id))
        ref.name = list(names)
        ref.position = [float(a) for a in angles]
        got = deserialize_message(wire.joint_state_message(1765987654.25, frame_id, names,
                                                           angles), JointState)
        assert got == ref
    with pytest.raises(ValueError, match="2 positions for 3 names"):
        wire.joint_state_message(1.0, "f", ("a", "b", "c"), [0.0, 1.0])
