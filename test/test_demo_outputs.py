"""`fusion-poser demo --teleop --vmc --bvh`: the outputs turned on by flags in the demo's
own composition, on a short real take; a VMC config that cannot be used leaves the VMC
output off, said why, and the rest runs."""

import os
import secrets
import sys

import numpy as np
from ros_nodes import UdpReceiver

from fusion_poser_ros import skeleton
from fusion_poser_ros.mocap import bvh

TAKE = "bandai1/data/dataset-1_walk_normal_001.bvh"


def test_demo_turns_each_output_on(tmp_path, data, monkeypatch, capsys):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(1 + secrets.randbelow(200)))
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "log"))
    monkeypatch.setenv("ROS_HOME", str(tmp_path / "ros_home"))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    from fusion_poser_ros.cli import main

    receiver = UdpReceiver()
    packets = receiver.packets
    # The gates wide open: on a loaded 2-core machine the demo's estimator is often DEGRADED
    # (late inputs), and the gates are tested elsewhere (test_teleop, test_ros_teleop).
    teleop = tmp_path / "teleop.yaml"
    teleop.write_text("max_pose_age_s: 30.0\nmax_degraded_s: 30.0\n")
    vmc = tmp_path / "vmc.yaml"
    vmc.write_text(f"port: {receiver.port}\n")
    out = tmp_path / "demo"
    try:
        rc = main(["demo", "--take", str(data / TAKE), "--out", str(out), "--no-bag",
                   "--teleop", str(teleop), "--vmc", str(vmc), "--bvh", str(out / "demo.bvh")])
    finally:
        receiver.close()
    assert rc == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "teleop targets on /teleop/head/pose" in text and "(engaged)" in text
    assert f"VMC to 127.0.0.1:{vmc.read_text().split()[1]}" in text
    import json

    doc = json.loads((out / "report.json").read_text())
    poses = doc["states"].get("tracking", 0) + doc["states"].get("degraded", 0)
    assert poses > 60, doc["states"]
    # Three targets and one VMC bundle per pose with a body (engaged from the start), but
    # for poses the outputs' 10-deep subscriptions dropped while this machine lagged.
    teleop_sent, vmc_sent = (doc["outputs"][k] for k in ("teleop_targets_published",
                                                         "vmc_sent"))
    # (``poses`` is what the monitor received: its own 10-deep subscription may drop a few
    # that the outputs got.)
    most = 1.05 * poses + 2
    assert teleop_sent % 3 == 0 and 0.6 * poses <= teleop_sent / 3 <= most
    assert 0.6 * poses <= vmc_sent <= most and len(packets) == vmc_sent
    raw = bvh.read_bvh((out / "demo.bvh").read_text(), "demo.bvh", 1.0, "y")
    assert raw.joint_names == list(skeleton.JOINTS) and raw.num_frames >= poses
    pos, _ = skeleton.forward_kinematics(raw.local_rotations, raw.offsets, raw.root_positions,
                                         raw.parents)
    lengths = np.linalg.norm(pos[:, 1:] - pos[:, skeleton.PARENTS[1:]], axis=-1)
    assert np.ptp(lengths, axis=0).max() < 1e-5          # rigid bones


def test_an_unusable_vmc_config_leaves_the_output_off(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(1 + secrets.randbelow(200)))
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "log"))
    import rclpy

    from fusion_poser_ros.ros.demo import _output_nodes

    bad = tmp_path / "vmc.yaml"
    bad.write_text("host: no-such-host.invalid\n")
    rclpy.init()
    try:
        assert _output_nodes(None, str(bad)) == []
    finally:
        rclpy.try_shutdown()
    assert "VMC output off: VMC host 'no-such-host.invalid' does not resolve" in \
        capsys.readouterr().out
