"""`fusion-poser live` as a real process: a six-IMU text board on a pseudo-terminal and a
head tracker topic in, tracked poses out (the venv's route to launch/live.launch.py)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
TAKE = "bandai1/data/dataset-1_walk_normal_001.bvh"
SITES = ("head", "pelvis", "left_wrist", "right_wrist", "left_leg", "right_leg")


@pytest.fixture
def env(ros_env):
    return ros_env


def live_yaml(tmp_path, port: str, **changes) -> Path:
    doc = {"body_id": "7", "tracking_frame": "tracking",
           "estimator_config": str(ROOT / "config" / "estimator.yaml"),
           "head_tracker": {"source": "topic", "topic": "head_tracker/pose"},
           "drivers": [{"name": "board", "port": port, "baud": 115200, "protocol": "text",
                        "sensors": {i: {"site": s} for i, s in enumerate(SITES)}}]}
    doc.update(changes)
    path = tmp_path / "live.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def start_live(env, cfg, tmp_path):
    return subprocess.Popen([sys.executable, "-m", "fusion_poser_ros.cli", "live", "--config",
                             str(cfg), "--calibration-dir", str(tmp_path / "cal")],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


@pytest.mark.parametrize("head_topic", ["head_tracker/pose", "vive/hmd"])
def test_live_rig_tracks_from_a_serial_board(env, tmp_path, data, head_topic):
    """Also with the head pose on another topic than the estimator YAML's: live remaps
    it, and the remap reaches the node that takes the estimator's inputs."""
    import rclpy
    from fusion_poser_ros.msg import BodyPose
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor

    from fusion_poser_ros.drivers.text_lines import format_line
    from fusion_poser_ros.mocap.sources import resolve_take
    from fusion_poser_ros.ros import conversions as cv
    from fusion_poser_ros.synth.playback import TRACKER, live_events
    from fusion_poser_ros.synth.settings import load_settings

    ev = live_events(resolve_take(str(data / TAKE)), load_settings())
    master, slave = os.openpty()
    port = os.ttyname(slave)
    proc = start_live(env, live_yaml(tmp_path, port, head_tracker={
        "source": "topic", "topic": head_topic}), tmp_path)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("fp_test_live", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    poses = []
    node.create_subscription(BodyPose, "/body/pose", poses.append, 1000)
    head = node.create_publisher(PoseStamped, "/" + head_topic, 10)
    try:
        deadline = time.monotonic() + 30
        while head.get_subscription_count() < 1 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            assert proc.poll() is None, proc.communicate()[0][-3000:]
        assert head.get_subscription_count() >= 1, "the estimator did not subscribe"
        wall0 = time.monotonic()
        for i in range(ev.num_events):
            t = float(ev.stamps[i] - ev.stamps[0])
            while time.monotonic() - wall0 < t:
                ex.spin_once(timeout_sec=0.002)
            k = int(ev.sensor[i])
            if k < TRACKER:          # the board's own microsecond clock, 5 s into its day
                os.write(master, format_line(int(5e6 + t * 1e6), k, ev.orientation[i],
                                             ev.vector[i]).encode())
            else:
                now = node.get_clock().now().nanoseconds * 1e-9
                head.publish(cv.pose_stamped(now, "tracking", ev.vector[i], ev.orientation[i]))
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=20)[0]
        node.destroy_node()
        ex.shutdown()
        rclpy.shutdown(context=ctx)
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, out[-3000:]
    tracked = [p for p in poses if p.state == BodyPose.TRACKING]
    assert len(tracked) > 60, [(p.state, p.state_reason) for p in poses][::10]
    assert all(p.body_id == "7" for p in poses)
    xyz = np.array([[v.x, v.y, v.z] for p in tracked for v in p.positions])
    assert np.isfinite(xyz).all()
    assert (tmp_path / "cal" / "body_7.json").is_file()


def test_live_refuses_a_bad_rig_file(env, tmp_path):
    cfg = live_yaml(tmp_path, "/dev/null", bodyid="2")
    proc = start_live(env, cfg, tmp_path)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 2 and "bodyid" in out, out[-2000:]


def test_live_refuses_topics_the_estimator_does_not_read(env, tmp_path):
    cfg = live_yaml(tmp_path, "/dev/null")
    doc = yaml.safe_load(cfg.read_text())
    doc["drivers"][0]["sensors"][0]["topic"] = "imu/helmet/data"
    cfg.write_text(yaml.safe_dump(doc))
    proc = start_live(env, cfg, tmp_path)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 2 and "imu/helmet/data" in out, out[-2000:]
    assert f"{cfg}: the drivers publish other topics" in out, out[-2000:]   # names the file
