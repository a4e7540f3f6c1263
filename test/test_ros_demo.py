"""The demo path end to end on a short real take: player -> estimator -> recorder over DDS,
the report, and the recorded bag evaluated offline giving the live numbers."""

import json
import math
import os
import secrets
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TAKE = "bandai1/data/dataset-1_walk_normal_001.bvh"


def test_demo_records_reports_and_the_bag_evaluates_the_same(tmp_path, data, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(1 + secrets.randbelow(200)))
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "log"))
    ros_home = tmp_path / "ros_home"      # where the live rig keeps its calibrations
    monkeypatch.setenv("ROS_HOME", str(ros_home))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    from fusion_poser_ros.ros import demo
    from fusion_poser_ros.ros.bags.bagfile import open_reader
    from fusion_poser_ros.ros.bags.evaluate import evaluate_bag

    out = tmp_path / "demo"
    doc = demo.run(out, take=str(data / TAKE))
    assert json.loads((out / "report.json").read_text())["take"] == doc["take"]
    assert (out / "report.md").read_text().startswith("# Live demo")
    assert (out / "skeletons.png").stat().st_size > 10_000
    live, off = doc["live"], doc["offline_same_samples"]
    assert live["frames"] > 120 and off["frames"] > 120          # 6.5 s at 30 Hz
    for key in ("mpjpe_mm", "global_mpjpe_mm", "angle_deg", "root_cm"):
        assert math.isfinite(live[key]), key
    # DDS adds nothing but timing: the same samples offline give the same accuracy, and
    # on the frames both have the same poses (live adds the take's end, which only its
    # clock reaches).
    assert abs(live["mpjpe_mm"] - off["mpjpe_mm"]) < 0.1 * off["mpjpe_mm"] + 2.0
    same = doc["same_frames"]
    assert same["live"]["frames"] > 0.9 * off["frames"]
    assert abs(same["live"]["mpjpe_mm"] - same["offline"]["mpjpe_mm"]) \
        < 0.02 * same["offline"]["mpjpe_mm"] + 0.5
    assert doc["sensors"]["head"]["rejected"] == 0
    # States are compared with the same samples offline, without the take's end.
    assert doc["states_before_the_end"].get("tracking", 0) > 100
    assert doc["states_offline_same_samples"].get("tracking", 0) > 100
    # The bag holds what the rig sent; evaluated offline it gives the live numbers
    # (within resampling: the bag's 72 Hz tracker is interpolated onto the model clock).
    # The demo calibrated on mocap data into its own folder; the live rig's is untouched.
    assert doc["calibration"]["ok"]
    assert [f.name for f in (out / "calibrations").iterdir()] == ["body_1.json"]
    assert not (ros_home / "fusion_poser_ros").exists()
    with open_reader(doc["bag"]) as reader:       # the latched URDF is recorded too
        assert "/body/robot_description" in {c.topic for c in reader.connections}
    # Every message the nodes published is in the bag, topic by topic (the recorder polls
    # from a thread of its own, outside the demo's executor: docs in ros/demo.py).
    kept = doc["bag_messages"]
    assert kept["complete"], kept["difference"]
    assert len(kept["topics"]) == 14 and all(c["published"] > 0 for c in kept["topics"].values())
    ev = evaluate_bag(doc["bag"], ROOT / "models" / "fusion_poser.onnx").summary()
    assert ev["frames"] > 120
    assert abs(ev["mpjpe_mm"] - live["mpjpe_mm"]) < 0.1 * live["mpjpe_mm"] + 2.0
    # The bag's order is the messages' arrival (received_timestamp), not the order the
    # demo's busy executor handed them to the estimator: the root, which suffers when a
    # backlog leaves the 72 Hz tracker behind the IMUs (DEGRADED, dead-reckoned), comes
    # out as for the same samples offline, whatever this machine's load did live.
    assert abs(ev["root_cm"] - off["root_cm"]) < 0.2 * off["root_cm"] + 1.0


def test_the_player_process_refuses_other_samples(tmp_path, data, monkeypatch):
    """The demo's player runs in a process of its own and synthesizes the take again: it
    must play exactly the samples the demo evaluates against, or refuse to start."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(1 + secrets.randbelow(200)))
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "log"))
    import pytest

    from fusion_poser_ros.mocap.sources import resolve_take
    from fusion_poser_ros.ros.player_process import PlayerProcess, events_digest
    from fusion_poser_ros.synth.playback import live_events
    from fusion_poser_ros.synth.settings import load_settings

    take = str(data / TAKE)
    mine = live_events(resolve_take(take), load_settings(), "realistic", 0)
    other = live_events(resolve_take(take), load_settings(), "realistic", 1)
    assert events_digest(mine) != events_digest(other)
    with pytest.raises(RuntimeError, match="other samples"):
        PlayerProcess(take, "realistic", 0, events_digest(other))
    player = PlayerProcess(take, "realistic", 0, events_digest(mine))
    try:
        assert {"/imu/head/data", "/imu/left_leg/data", "/head_tracker/pose"} <= set(player.topics)
        assert not player.started.is_set()      # nothing plays before "go"
    finally:
        player.close()
    assert player.done.is_set() and player.failed is None
