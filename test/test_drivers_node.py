"""The live rig settings, and the serial_driver node as a real process on a pty."""

import math
import os
import random
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from fusion_poser_ros import config, skeleton
from fusion_poser_ros import rotations as rot
from fusion_poser_ros.drivers.settings import load_live_settings, topic_mismatches
from fusion_poser_ros.drivers.text_lines import format_line

REPO = Path(__file__).resolve().parents[1]
SITES = skeleton.SENSOR_SITES

# ----------------------------------------------------------------- settings


def write_live(tmp_path, drivers, **top):
    doc = {"body_id": "1", "drivers": drivers, **top}
    path = tmp_path / "live.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def board(port="/dev/ttyACM9", name="board", sites=SITES, **extra):
    return {"name": name, "port": port, "protocol": "text",
            "sensors": {i: {"site": s} for i, s in enumerate(sites)}, **extra}


def test_shipped_live_yaml_loads_and_matches_the_estimator():
    from fusion_poser_ros.runtime.settings import load_estimator_settings

    live = load_live_settings()
    assert sorted(live.site_topics()) == sorted(SITES)
    assert topic_mismatches(live, load_estimator_settings(live.estimator_path())) == []


@pytest.mark.parametrize("drivers,top,message", [
    ([board(protocl="text")], {}, "drivers[0]: unknown key 'protocl'"),
    ([board()], {"head_trackr": {}}, "unknown key 'head_trackr'"),
    ([board(sites=SITES[:5])], {}, "no sensor for site(s) right_leg"),
    ([board(), board(name="b2", port="/dev/x", sites=["head"])], {},
     "drivers[1].sensors.0: site 'head' already served by drivers[0].sensors.0"),
    ([board(sites=SITES[:5] + ("right_knee",))], {}, "sensors.5.site: 'right_knee'"),
    ([{**board(sites=SITES[:5]), "protocol": "xbus"}, board(name="b2", sites=["right_leg"])],
     {}, "protocol xbus has one sensor, id 0"),
    ([board(protocol="can")], {}, "drivers[0].protocol: expected one of"),
    ([board(orientation_stddev_deg=-1.0)], {}, "orientation_stddev_deg: must be >= 0"),
    ([board(name="my-board")], {}, "not a valid ROS node name"),
    ([board()], {"head_tracker": {"source": "vicon"}}, "head_tracker.source"),
])
def test_bad_live_files_are_refused_naming_file_and_key(tmp_path, drivers, top, message):
    path = write_live(tmp_path, drivers, **top)
    with pytest.raises(config.ConfigError) as e:
        load_live_settings(path)
    assert str(path) in str(e.value) and message in str(e.value)


def test_defaults_and_variances(tmp_path):
    live = load_live_settings(write_live(tmp_path, [board(orientation_stddev_deg=2.0,
                                                          acceleration_stddev_mps2=0.1)]))
    d = live.driver("board")
    assert d.sensor_ids()[3].topic_name == "imu/right_wrist/data"
    assert d.sensor_ids()[3].frame == "imu_right_wrist"
    assert d.orientation_variance == pytest.approx(math.radians(2.0) ** 2)
    assert d.acceleration_variance == pytest.approx(0.01)
    assert live.estimator_path() == tmp_path / "estimator_low_latency.yaml"
    # The file read, in the declared source field (config.source_field), not a file key.
    assert live.source == str(tmp_path / "live.yaml") and "source" not in config.to_dict(live)
    with pytest.raises(config.ConfigError, match=r"live\.yaml: no driver named 'nope'"):
        live.driver("nope")


def test_direct_parameters_become_a_checked_entry():
    from fusion_poser_ros.ros.serial_driver_node import settings_from_parameters

    d = settings_from_parameters({"port": "/dev/ttyUSB3", "protocol": "text",
                                  "sites": ["left_leg", "right_leg"], "sensor_ids": [4, 7],
                                  "baud": 921600, "orientation_stddev_deg": 1}, "legs")
    assert {k: v.site for k, v in d.sensor_ids().items()} == {4: "left_leg", 7: "right_leg"}
    assert d.baud == 921600 and d.orientation_stddev_deg == 1.0 and d.name == "legs"
    for values, key in [({"port": "p", "protocol": "xbus", "site": "head", "baud": "fast"},
                         "'baud'"),
                        ({"port": "p", "protocol": "xbus"}, "'sites'"),
                        ({"port": "p", "protocol": "text", "sites": ["head"],
                          "sensor_ids": [1, 2]}, "'sensor_ids'"),
                        ({"config": "x.yaml", "port": "p"}, "'port'"),
                        ({"port": "p", "protocol": "xbus", "site": "nose"}, "sensors.0.site")]:
        with pytest.raises(config.ConfigError, match=key):
            settings_from_parameters(values, "n")


# ----------------------------------------------------------------- the node, as a process


@pytest.fixture(scope="module")
def ros():
    """A private rclpy context on a random domain, loopback discovery only."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    domain = random.randint(1, 232)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(domain), ROS_LOG_DIR=str(REPO / "build" / "ros_log"),
               AMENT_PREFIX_PATH=sys.prefix)
    saved = {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    yield env, ctx
    rclpy.shutdown(context=ctx)
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


class Listener:
    def __init__(self, ctx, topics, status_topic):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import Imu

        self.node = Node(f"listener_{os.getpid()}_{random.randint(0, 99999)}", context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.msgs = {t: [] for t in topics}
        self.status = []
        for t in topics:
            self.node.create_subscription(Imu, t, self.msgs[t].append, QoSProfile(depth=100))
        self.node.create_subscription(DiagnosticArray, status_topic, self.status.append, 10)

    def spin_until(self, done, timeout_s, each=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if each is not None:
                each()
            self.executor.spin_once(timeout_sec=0.02)
            if done():
                return True
        return False

    def matched(self):
        return all(self.node.count_publishers(t) > 0 for t in self.msgs)

    def last_status(self):
        if not self.status:
            return None
        s = self.status[-1].status[0]
        return s.level, {kv.key: kv.value for kv in s.values}

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def start_node(env, tmp_path, *params, remap=None):
    cmd = [sys.executable, "-m", "fusion_poser_ros.ros.serial_driver_node", "--ros-args"]
    if remap:
        cmd += ["-r", f"__node:={remap}"]
    for p in params:
        cmd += ["-p", p]
    log = open(tmp_path / "node.log", "w")
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=REPO)


def stop_node(proc, tmp_path):
    proc.send_signal(signal.SIGTERM)
    try:
        rc = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the node did not exit on SIGTERM") from None
    log = (tmp_path / "node.log").read_text()
    assert rc == 0, log
    assert "Traceback" not in log, log
    return log


def xyzw(msg):
    q = msg.orientation
    return np.array([q.w, q.x, q.y, q.z])


def vec(v):
    return np.array([v.x, v.y, v.z])


def test_text_board_with_six_sensors_from_live_yaml(ros, tmp_path):
    env, ctx = ros
    master, slave = os.openpty()
    port = os.ttyname(slave)
    cfg = write_live(tmp_path, [board(port=port, orientation_stddev_deg=2.0,
                                      acceleration_stddev_mps2=0.1, reopen_s=0.2)])
    quats = {i: rot.from_axis_angle(np.array([1.0, 2.0, 3.0]), 0.3 * i) for i in range(6)}
    topics = [f"imu/{s}/data" for s in SITES]
    listener = Listener(ctx, topics, "/board/status")
    t0 = listener.node.get_clock().now().nanoseconds * 1e-9
    proc = start_node(env, tmp_path, f"config:={cfg}", "driver:=board")
    try:
        assert listener.spin_until(listener.matched, 20), "node's publishers never appeared"
        board_t = [0]

        def write_batch():
            board_t[0] += 20_000
            lines = b"$FPIMU,1,0,1,0,0,0,0,0,9.81*00\r\n"        # bad checksum, every batch
            for i in range(6):
                kind = "F" if i == 5 else "S"                  # sensor 5: free, at rest
                acc = [0.0, 0.0, 0.0] if kind == "F" else [0.1 * i, -0.2, 9.81]
                lines += format_line(board_t[0], i, quats[i], acc, kind).encode()
            os.write(master, lines)

        def done():
            st = listener.last_status()
            return (all(listener.msgs[t] for t in topics) and st is not None
                    and int(st[1].get("parser.bad_checksum", 0)) > 0)

        assert listener.spin_until(done, 20, each=write_batch), (tmp_path / "node.log").read_text()
        t1 = listener.node.get_clock().now().nanoseconds * 1e-9
        for i, site in enumerate(SITES):
            msg = listener.msgs[f"imu/{site}/data"][-1]
            assert msg.header.frame_id == f"imu_{site}"
            q = xyzw(msg)
            assert min(np.abs(q - quats[i]).max(), np.abs(q + quats[i]).max()) < 1e-5
            if i < 5:
                np.testing.assert_allclose(vec(msg.linear_acceleration), [0.1 * i, -0.2, 9.81],
                                           atol=1e-4)
            else:   # REP-145: free acceleration at rest published as +9.81 up, sensor frame
                acc = vec(msg.linear_acceleration)
                np.testing.assert_allclose(rot.rotate(quats[5], acc), [0, 0, 9.81], atol=1e-4)
            np.testing.assert_allclose(np.array(msg.orientation_covariance).reshape(3, 3),
                                       np.eye(3) * math.radians(2.0) ** 2, rtol=1e-9)
            np.testing.assert_allclose(np.array(msg.linear_acceleration_covariance)
                                       .reshape(3, 3), np.eye(3) * 0.01, rtol=1e-9)
            assert msg.angular_velocity_covariance[0] == -1.0
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            assert t0 - 1.0 < stamp <= t1
        level, values = listener.last_status()
        assert values["port_open"] == "True" and values["protocol"] == "text"
    finally:
        log = stop_node(proc, tmp_path)
        listener.close()
        os.close(master)
        os.close(slave)
    assert "text on" in log


def xbus_message(mid, data):
    body = bytes([0xFF, mid, len(data)]) + data
    return b"\xfa" + body + bytes([(-sum(body)) & 0xFF])


def mtdata2_free(q_wxyz, counter, free=True):
    """An Xbus MTData2 message (LLCP layout): quaternion + FreeAcceleration (zero)."""
    data = (struct.pack(">HB", 0x1020, 2) + struct.pack(">H", counter)
            + struct.pack(">HB", 0x1060, 4) + struct.pack(">I", 1000 + 100 * counter)
            + struct.pack(">HB", 0x2010, 16) + struct.pack(">4f", *q_wxyz))
    if free:
        data += struct.pack(">HB", 0x4030, 12) + struct.pack(">3f", 0.0, 0.0, 0.0)
    return xbus_message(0x36, data)


def test_status_counts_errors_apart_from_harmless_messages():
    """Configuration replies and GNSS-only messages are notes: the status does not call
    them bad data. Errors are named with their counts; a diagnosis makes the status WARN."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from fusion_poser_ros.drivers.xbus import XbusParser
    from fusion_poser_ros.ros.serial_driver_node import status_summary

    parser = XbusParser()
    replies = xbus_message(0x3E, b"") + xbus_message(0x31, b"") + xbus_message(0x11, b"")
    q = rot.from_axis_angle(np.array([1.0, 0, 0]), 0.3)
    assert len(parser.feed(replies + mtdata2_free(q, 1))) == 1
    assert status_summary(True, "open", 0.0, parser.counters.errors(),
                          parser.diagnosis()) == (DiagnosticStatus.OK, "streaming")
    corrupt = bytearray(mtdata2_free(q, 2))
    corrupt[-1] ^= 0xFF
    parser.feed(bytes(corrupt) * 2 + mtdata2_free(q, 3))
    level, message = status_summary(True, "open", 0.0, parser.counters.errors(), None)
    assert (level, message) == (DiagnosticStatus.OK, "streaming (2 errors so far: checksum 2)")
    # A device that sends no acceleration: WARN, saying which output to enable.
    for k in range(4, 30):
        parser.feed(mtdata2_free(q, k, free=False))
    level, message = status_summary(True, "open", 5.0, parser.counters.errors(),
                                    parser.diagnosis())
    assert level == DiagnosticStatus.WARN
    assert message.startswith("open, no samples: MTData2 carries orientation but no "
                              "acceleration: enable Acceleration")


def test_xbus_port_that_disappears_and_returns(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus

    env, ctx = ros
    link = tmp_path / "ttyXSENS"
    master, slave = os.openpty()
    link.symlink_to(os.ttyname(slave))
    listener = Listener(ctx, ["imu/pelvis/data"], "/xsens_test/status")
    proc = start_node(env, tmp_path, f"port:={link}", "protocol:=xbus", "site:=pelvis",
                      "baud:=921600", "reopen_s:=0.2", remap="xsens_test")
    msgs = listener.msgs["imu/pelvis/data"]
    counter = [0]
    try:
        assert listener.spin_until(listener.matched, 20)
        q1 = rot.from_axis_angle(np.array([1.0, 0, 0]), np.pi / 2)   # sensor y axis up

        def write(q):
            def each():
                counter[0] += 1
                os.write(master, mtdata2_free(q, counter[0] % 65536))
            return each

        assert listener.spin_until(lambda: msgs, 20, each=write(q1))
        m = msgs[-1]
        np.testing.assert_allclose(xyzw(m), q1, atol=1e-6)
        np.testing.assert_allclose(vec(m.linear_acceleration), [0, 9.81, 0], atol=1e-5)
        assert list(m.orientation_covariance) == [0.0] * 9          # unknown: zeros
        # Unplugged: the device node goes away.
        os.close(master)
        os.close(slave)
        link.unlink()
        assert listener.spin_until(
            lambda: (listener.last_status() or (0, {}))[1].get("port_open") == "False", 10)
        assert listener.last_status()[0] == DiagnosticStatus.ERROR
        assert proc.poll() is None                                   # still running
        # Plugged back in (a new device node behind the same name).
        master, slave = os.openpty()
        link.symlink_to(os.ttyname(slave))
        q2 = rot.from_axis_angle(np.array([0, 0, 1.0]), 1.0)
        n_before = len(msgs)
        assert listener.spin_until(
            lambda: len(msgs) > n_before and np.allclose(xyzw(msgs[-1]), q2, atol=1e-6), 20,
            each=write(q2))
        np.testing.assert_allclose(vec(msgs[-1].linear_acceleration), [0, 0, 9.81], atol=1e-5)
        # Its output reconfigured without acceleration: the status says what to enable.
        n_status = len(listener.status)

        def diagnosed():
            st = listener.last_status()
            return (len(listener.status) > n_status + 1 and st is not None
                    and "enable Acceleration" in st[1].get("diagnosis", ""))

        def write_quaternion_only():
            counter[0] += 1
            os.write(master, mtdata2_free(q2, counter[0] % 65536, free=False))

        assert listener.spin_until(diagnosed, 20, each=write_quaternion_only)
        level, values = listener.last_status()
        assert level == DiagnosticStatus.WARN
        assert listener.status[-1].status[0].message.startswith("open, no samples: MTData2")
        assert values["clock_wrap_source"].startswith("default")
    finally:
        stop_node(proc, tmp_path)
        listener.close()
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.mark.parametrize("params,key", [
    (["port:=/dev/null", "protocol:=xbus", "site:=head", "baud:=fast"], "'baud'"),
    (["port:=/dev/null", "protocl:=xbus", "site:=head"], "unknown parameter(s) protocl"),
])
def test_malformed_parameters_stop_the_node_naming_the_key(ros, tmp_path, params, key):
    env, _ = ros
    proc = start_node(env, tmp_path, *params)
    rc = proc.wait(timeout=30)
    log = (tmp_path / "node.log").read_text()
    assert rc == 2 and key in log and "Traceback" not in log, log
