"""BagRecorder polled by its own thread (the demo's recorder): its node in no executor, every
message of a fast best-effort stream and a latched topic in the bag, received times from
the middleware."""

import os
import secrets
import sys
import time

from fusion_poser_ros.ros.bags.bagfile import open_reader

N = 600


def test_polled_recorder_keeps_every_message_outside_the_executor(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(1 + secrets.randbelow(200)))
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "log"))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    from fusion_poser_ros.ros.bags.record import BagRecorder

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    try:
        talker = rclpy.create_node("talker", context=context)
        imu = talker.create_publisher(Imu, "imu/head/data", qos_profile_sensor_data)
        latched = talker.create_publisher(String, "body/robot_description", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(String(data="<robot/>"))          # before the recorder exists
        rec_node = rclpy.create_node("recorder", context=context)
        t0 = time.time_ns()
        recorder = BagRecorder(rec_node, tmp_path / "polled.mcap",
                               ["imu/head/data", "body/robot_description"],
                               poll_period_s=0.05)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(talker)                 # the recorder's node is in no executor
        deadline = time.monotonic() + 20.0
        while imu.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        assert imu.get_subscription_count() == 1, recorder.waiting_for
        assert recorder.alive()
        for i in range(N):                        # 2 kHz: many per polling round
            msg = Imu()
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1, i * 1000
            imu.publish(msg)
            if i % 20 == 0:
                executor.spin_once(timeout_sec=0.0)
            time.sleep(0.0005)
        path = recorder.close()
        t1 = time.time_ns()
        assert not recorder.alive()
        executor.shutdown()
        for n in (talker, rec_node):
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert recorder.counts == {"/imu/head/data": N, "/body/robot_description": 1}
    with open_reader(path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        stamps = [t for c, t, _ in reader.messages() if c.topic == "/imu/head/data"]
    assert counts == recorder.counts
    # Receive times from the middleware, in order, within the test's own wall window.
    assert all(t0 <= t <= t1 for t in stamps)
    assert stamps == sorted(stamps)
