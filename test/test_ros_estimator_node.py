"""The estimator node as a real process, fed by a real take over DDS with faults injected.

Loopback only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a random ROS_DOMAIN_ID per
module; every wait is on matched endpoints or on messages, never a fixed sleep.
"""

import json
import math
import secrets
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from ros_nodes import ROOT, Listener, node_process, wait_for

TAKE = "bandai1/data/dataset-1_walk_normal_001.bvh"   # 6.5 s, tiled by the harness


class EstimatorListener(Listener):
    """BodyPose and diagnostics of the node under test, in this process (own context)."""

    def __init__(self):
        from diagnostic_msgs.msg import DiagnosticArray
        from fusion_poser_ros.msg import BodyPose
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String

        super().__init__(f"fp_test_listener_{secrets.token_hex(3)}")
        self.poses, self.diags, self.urdfs = [], [], []
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.node.create_subscription(String, "/body/robot_description",
                                      lambda m: self.urdfs.append(m.data), latched)
        self.pose_sub = self.node.create_subscription(BodyPose, "/body/pose",
                                                      self.poses.append, 1000)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 100)
        self.spin()

    def wait_matched(self, timeout=30.0):
        """Until the node's BodyPose publisher is matched: nothing it says is missed."""
        assert wait_for(lambda: self.pose_sub.get_publisher_count() >= 1, timeout), \
            "the estimator's body/pose never matched the listener"

    def call(self, service, timeout=20.0):
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=timeout), f"{service} not offered"
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert future.done(), f"{service}: no answer"
        return future.result()


def start_estimator(env, tmp, *params):
    return node_process(env, "estimator_node", "-p",
                        f"calibration_dir:={tmp / 'calibrations'}", *params)


def run_rig(env, tmp, plan, name="plan"):
    path = tmp / f"{name}.json"
    path.write_text(json.dumps(plan))
    r = subprocess.run([sys.executable, str(ROOT / "test" / "ros_harness.py"), str(path)],
                       env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def stop(proc):
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f"node did not stop on SIGINT:\n{out[-3000:]}")
    return proc.returncode, out


def kill_all(procs, listener) -> None:
    """Whatever a test left running (it failed before stopping its nodes), and its listener."""
    for p in procs:
        if p.poll() is None:
            p.kill()
    listener.close()


def states(poses):
    return [(p.state, p.state_reason) for p in poses]


def summary(poses) -> str:
    """Runs of (state, reason start): what the node did, for a failure message."""
    import itertools

    runs = [(k, len(list(g))) for k, g in itertools.groupby(
        (p.state, p.state_reason[:50]) for p in poses)]
    return "\n".join(f"{n:4d} x state {s} {r}" for (s, r), n in runs[:60])


def diag_values(diags, name_suffix):
    """key -> value of the newest status whose name ends with name_suffix."""
    for arr in reversed(diags):
        for s in arr.status:
            if s.name.endswith(name_suffix):
                return {kv.key: kv.value for kv in s.values}
    return {}


@pytest.fixture(scope="module")
def faulty_session(ros_env, tmp_path_factory, data):
    tmp = tmp_path_factory.mktemp("estimator_node")
    listener = EstimatorListener()
    proc = start_estimator(ros_env, tmp)
    try:
        listener.wait_matched()
        plan = {"take": str(data / TAKE), "duration_s": 13.0, "faults": {
            "bad_quaternions": [{"sensor": "head", "at": 3.0, "kind": "nan"},
                                {"sensor": "head", "at": 3.2, "kind": "zero"},
                                {"sensor": "left_leg", "at": 3.4, "kind": "non_unit"}],
            "duplicates": [{"sensor": "pelvis", "at": 2.5}],
            "malformed": [{"sensor": "right_wrist", "at": 3.6},
                          {"sensor": "head_tracker", "at": 3.7}],
            "out_of_order": [{"sensor": "right_leg", "at": 2.7}],
            "silence": [{"sensor": "left_wrist", "from": 4.5, "to": 6.5},
                        {"sensor": "head_tracker", "from": 8.0, "to": 8.6}],
            "clock_jump": {"at": 10.5, "by": -9.0}}}
        sent = run_rig(ros_env, tmp, plan)
        # The last poses come a lookahead after the last sample; then one diagnostics round.
        n = len(listener.diags)
        assert wait_for(lambda: len(listener.diags) >= n + 2, 5.0)
        rc, out = stop(proc)
    except BaseException:
        proc.kill()
        listener.close()
        print(proc.communicate()[0][-3000:])    # the node's log, shown with the failure
        raise
    yield {"poses": list(listener.poses), "diags": list(listener.diags), "sent": sent,
           "rc": rc, "log": out, "tmp": tmp}
    listener.close()


def test_node_tracks_and_never_publishes_nan(faulty_session):
    poses = faulty_session["poses"]
    assert faulty_session["rc"] == 0, faulty_session["log"][-3000:]
    assert len(poses) > 200, faulty_session["log"][-3000:]
    with_pose = [p for p in poses if len(p.positions)]
    assert len(with_pose) > 150, summary(poses)
    for p in with_pose:
        xyz = np.array([[v.x, v.y, v.z] for v in p.positions])
        q = np.array([[v.x, v.y, v.z, v.w] for v in p.orientations])
        assert np.isfinite(xyz).all() and np.isfinite(q).all()
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
        assert len(p.joint_names) == 21 and p.header.frame_id == "tracking"
    codes = [s for s, _ in states(poses)]
    assert codes.count(2) > 100, summary(poses)        # TRACKING most of the time
    assert 1 in codes                                  # it calibrated by itself first


def test_silent_sensor_degrades_then_lost_then_recovers(faulty_session):
    seq = states(faulty_session["poses"])
    deg = [i for i, (s, r) in enumerate(seq) if s == 3 and "left_wrist" in r and "stale" in r]
    # Only the wrist lost (at the very end every input falls silent and all are lost).
    lost = [i for i, (s, r) in enumerate(seq)
            if s == 4 and "imu/left_wrist/data lost" in r and "imu/head/data lost" not in r]
    assert deg and lost, seq[::10]
    assert deg[0] < lost[0]
    run = [i for i in lost if i - lost[0] < 60]            # the silence, not the end
    assert 0.7 < (run[-1] - run[0] + 1) / 30.0 < 1.5      # silent 2 s, lost after 1 s
    assert any(s == 2 for s, _ in seq[run[-1]:]), "never recovered after the wrist came back"


def test_tracker_dropout_keeps_the_pose_degraded(faulty_session):
    poses = faulty_session["poses"]
    hits = [p for p in poses if p.state == 3 and "head_tracker/pose" in p.state_reason]
    assert hits, states(poses)[::10]
    assert all(len(p.positions) == 21 for p in hits)   # the pose goes on from the IMUs
    assert any("dead-reckoned" in p.state_reason for p in hits)


def test_bad_samples_and_clock_jump_are_counted(faulty_session):
    diags = faulty_session["diags"]
    head = diag_values(diags, ": head")
    leg = diag_values(diags, ": left_leg")
    pelvis = diag_values(diags, ": pelvis")
    right_leg = diag_values(diags, ": right_leg")
    main = diag_values(diags, "body 1")
    assert int(head.get("rejected_non_finite", 0)) >= 1, head
    assert int(head.get("rejected_non_unit_quaternion", 0)) >= 1, head
    assert int(leg.get("rejected_non_unit_quaternion", 0)) >= 1, leg
    dup = sum(int(v) for k, v in pelvis.items() if k.startswith("rejected_"))
    assert dup >= 1, pelvis
    assert int(right_leg.get("reordered", 0)) + sum(
        int(v) for k, v in right_leg.items() if k.startswith("rejected_")) >= 1, right_leg
    assert int(main["timeline_resets"]) >= 1, main
    # Cut-short CDR bytes on an IMU topic and on the head pose: dropped, counted, warned
    # once each naming the topic; the node went on (below).
    assert faulty_session["sent"]["malformed"] == 2
    assert int(main["malformed_messages"]) == 2, main
    for topic in ("imu/right_wrist/data", "head_tracker/pose"):
        assert f"{topic}: a malformed message was dropped" in faulty_session["log"]
    # Tracking resumed on the new timeline after the jump back.
    poses = faulty_session["poses"]
    t = np.array([p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec for p in poses])
    back = np.flatnonzero(np.diff(t) < -5.0)
    assert back.size == 1, "poses should follow the stamps back once (9 s)"
    assert sum(p.state == 2 for p in poses[back[0] + 1:]) > 30


def test_restart_reloads_calibration_and_services(faulty_session, ros_env, data):
    tmp = faulty_session["tmp"]
    saved = tmp / "calibrations" / "body_1.json"
    assert saved.is_file(), faulty_session["log"][-2000:]
    listener = EstimatorListener()
    proc = start_estimator(ros_env, tmp)
    listener.wait_matched()
    result = {}

    def services():
        wait_for(lambda: any(p.state == 2 for p in listener.poses), 20.0)
        result["reset"] = listener.call("/estimator/reset_heading")
        result["calibrate"] = listener.call("/estimator/calibrate")

    caller = threading.Thread(target=services)
    try:
        caller.start()
        run_rig(ros_env, tmp, {"take": str(data / TAKE), "duration_s": 6.0}, "short")
        caller.join(timeout=30)
        rc, out = stop(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        listener.close()
    assert rc == 0 and "loaded the calibration" in out, out[-3000:]
    codes = [p.state for p in listener.poses]
    first_pose = next(i for i, p in enumerate(listener.poses) if len(p.positions))
    assert 1 not in codes[:first_pose], "calibrated again instead of using the saved one"
    assert result["reset"].success, result["reset"].message
    assert "heading realigned" in result["reset"].message
    assert result["calibrate"].success, result["calibrate"].message
    assert "quality" in result["calibrate"].message
    # The URDF has the bones of the calibration (measured by the network, saved with it).
    from fusion_poser_ros import body_model
    from fusion_poser_ros.runtime.calibration import bones_from_state

    bones = bones_from_state(json.loads(saved.read_text()))
    assert bones is not None
    assert listener.urdfs and listener.urdfs[-1] == body_model.urdf_xml(bones)


@pytest.mark.parametrize("params,needle", [
    (["-p", "calibraton_dir:=calibrations"], "unknown parameter(s) calibraton_dir"),
    (["-p", "tick_period_s:=fast"], "parameter tick_period_s"),
    (["-p", "body_id:=a/b"], "parameter body_id"),
    (["-p", "head_tracker_source:=vrpn"], "head_tracker_source"),
])
def test_malformed_parameters_are_refused(ros_env, tmp_path, params, needle):
    proc = start_estimator(ros_env, tmp_path, *params)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2 and needle in out, out[-2000:]


def test_unknown_config_key_is_refused(ros_env, tmp_path):
    cfg = (ROOT / "config" / "estimator.yaml").read_text()
    bad = tmp_path / "estimator.yaml"
    bad.write_text(cfg.replace("smoothing_alpha:", "smoothing_alpah:"))
    (tmp_path / "models").mkdir()
    proc = start_estimator(ros_env, tmp_path, "-p", f"config:={bad}",
                           "-p", f"model:={ROOT / 'models' / 'fusion_poser.onnx'}")
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "smoothing_alpah" in out, out[-2000:]


def test_calibration_file_is_plain_data(faulty_session):
    state = json.loads((faulty_session["tmp"] / "calibrations" / "body_1.json").read_text())
    assert set(state["offsets_wxyz"]) == {"head", "pelvis", "left_wrist", "right_wrist",
                                          "left_leg", "right_leg"}
    assert math.isfinite(state["phi_rad"]) and 1.0 < state["standing_height_m"] < 2.2


@pytest.mark.parametrize("one_process", [False, True], ids=["a process each", "one process"])
def test_two_bodies_side_by_side_in_namespaces(ros_env, tmp_path, data, one_process):
    """Two estimators, body ids a and b, in namespaces (relative topic names): separate
    poses, TF roots body_a/body_root and body_b/body_root, separate calibration files.
    Started as two processes under /p1 and /p2, or as one process serving both
    (``--bodies a,b``: namespaces /body_a and /body_b, one DDS participant)."""
    from fusion_poser_ros.msg import BodyPose
    from tf2_msgs.msg import TFMessage

    if one_process:
        spaces = {"a": "body_a", "b": "body_b"}
        procs = [subprocess.Popen(
            [sys.executable, "-m", "fusion_poser_ros.ros.estimator_node", "--bodies", "a,b",
             "--ros-args", "-p", f"calibration_dir:={tmp_path / 'calibrations'}"],
            env=ros_env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True)]
    else:
        spaces = {"a": "p1", "b": "p2"}
        procs = [start_estimator(ros_env, tmp_path, "-r", f"__ns:=/{ns}", "-p", f"body_id:={b}")
                 for b, ns in spaces.items()]
    listener = Listener("fp_test_two_bodies")
    node = listener.node
    got = {"a": [], "b": []}
    roots = set()
    for ns in spaces.values():
        node.create_subscription(BodyPose, f"/{ns}/body/pose",
                                 lambda m, ns=ns: got[m.body_id].append(ns), 1000)
    node.create_subscription(TFMessage, "/tf", lambda m: roots.update(
        t.child_frame_id for t in m.transforms if t.child_frame_id.endswith("body_root")), 100)
    listener.spin()
    try:
        run_rig(ros_env, tmp_path, {"take": str(data / TAKE), "duration_s": 4.0,
                                    "namespaces": [f"/{ns}" for ns in spaces.values()]}, "two")
        assert wait_for(lambda: len(got["a"]) > 60 and len(got["b"]) > 60, 5.0), \
            {k: len(v) for k, v in got.items()}
        outs = [stop(p) for p in procs]
    finally:
        kill_all(procs, listener)
    assert all(rc == 0 for rc, _ in outs), [o[-2000:] for _, o in outs]
    assert set(got["a"]) == {spaces["a"]} and set(got["b"]) == {spaces["b"]}
    assert {"body_a/body_root", "body_b/body_root"} <= roots
    assert {p.name for p in (tmp_path / "calibrations").glob("*.json")} == {
        "body_a.json", "body_b.json"}


@pytest.mark.parametrize("bodies, needle", [
    ("a,a", "distinct body ids"), ("", "distinct body ids"), ("a,b/c", "parameter body_id")])
def test_bad_bodies_are_refused(ros_env, tmp_path, bodies, needle):
    proc = subprocess.Popen(
        [sys.executable, "-m", "fusion_poser_ros.ros.estimator_node", "--bodies", bodies,
         "--ros-args", "-p", f"calibration_dir:={tmp_path / 'calibrations'}"],
        env=ros_env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2 and needle in out, out[-2000:]


def test_bodies_argument_is_taken_before_ros_args():
    from fusion_poser_ros.ros.estimator_node import bodies_argument

    assert bodies_argument(["prog", "--bodies", "1,2", "--ros-args", "-p", "x:=1"]) == (
        ["1", "2"], ["prog", "--ros-args", "-p", "x:=1"])
    assert bodies_argument(["prog", "--bodies=7"]) == (["7"], ["prog"])
    # After --ros-args it is not ours (rclpy would refuse it): left alone.
    assert bodies_argument(["prog", "--ros-args", "--bodies", "1"]) == (
        None, ["prog", "--ros-args", "--bodies", "1"])
    with pytest.raises(ValueError, match="expected body ids"):
        bodies_argument(["prog", "--bodies"])


@pytest.mark.parametrize("chain", [True, "static_room"])
def test_head_tracker_from_a_tf_chain(ros_env, tmp_path, data, chain):
    """head_tracker_source tf: the pose of 'hmd' composed through tracking -> room -> hmd,
    as VRPN, Vive and OpenXR bridges publish it, tracks like the PoseStamped topic; the
    fixed tracking -> room edge may come from /tf_static (docs/ros.md)."""
    listener = EstimatorListener()
    proc = start_estimator(ros_env, tmp_path, "-p", "head_tracker_source:=tf",
                           "-p", "head_tracker_frame:=hmd")
    try:
        # 5 s: a calibration that restarts once while the TF chain comes up (~1 s) still
        # leaves ~100 tracked poses for the 60 asked (4 s left 60 in one CI run).
        run_rig(ros_env, tmp_path, {"take": str(data / TAKE), "duration_s": 5.0,
                                    "tracker_tf": chain}, "tf")
        assert wait_for(lambda: sum(p.state == 2 for p in listener.poses) > 60, 5.0), \
            summary(listener.poses)
        rc, out = stop(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        listener.close()
    assert rc == 0, out[-2000:]
    heads = np.array([[p.positions[4].x, p.positions[4].y, p.positions[4].z]
                      for p in listener.poses if p.state == 2])
    assert np.isfinite(heads).all() and 1.3 < np.median(heads[:, 2]) < 1.9


def test_a_node_behind_skips_stale_poses(ros_env, tmp_path, data):
    """Inputs taken only every 0.3 s wait up to 0.3 s in the node's queue, like a node
    behind on a busy machine: with max_queue_delay_s 0.1 the frames completed by samples
    that waited longer get no pose (counted in /diagnostics), the others are published;
    with 0 every pose is published; one executor callback per message (poll period 0)
    tracks as well."""
    from diagnostic_msgs.msg import DiagnosticArray
    from fusion_poser_ros.msg import BodyPose

    runs = {"late": ("0.3", "0.1"), "late_kept": ("0.3", "0.0"), "callbacks": ("0.0", "0.1")}
    procs = [start_estimator(ros_env, tmp_path, "-r", f"__ns:=/{ns}", "-p", f"body_id:={ns}",
                             "-p", f"input_poll_period_s:={poll}",
                             "-p", f"max_queue_delay_s:={delay}")
             for ns, (poll, delay) in runs.items()]
    listener = Listener("fp_test_behind")
    got: dict[str, list] = {ns: [] for ns in runs}
    diags: dict[str, dict] = {}

    def on_diag(msg):
        for s in msg.status:
            if s.hardware_id in runs and ":" not in s.name[len("fusion_poser: body "):]:
                diags[s.hardware_id] = {kv.key: kv.value for kv in s.values}

    for ns in runs:
        listener.node.create_subscription(
            BodyPose, f"/{ns}/body/pose",
            lambda m: got[m.body_id].append((m.state, m.state_reason)), 1000)
    listener.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    listener.spin()
    try:
        run_rig(ros_env, tmp_path, {"take": str(data / TAKE), "duration_s": 6.0,
                                    "namespaces": [f"/{ns}" for ns in runs]}, "behind")
        assert wait_for(lambda: all(int(diags.get(ns, {}).get("poses_published", 0)) > 0
                                    for ns in runs), 5.0), diags
        time.sleep(1.5)                 # one more diagnostics round after the last pose
        outs = [stop(p) for p in procs]
    finally:
        kill_all(procs, listener)
    assert all(rc == 0 for rc, _ in outs), [o[-2000:] for _, o in outs]
    # TRACKING only: every run ends DEGRADED then LOST when the rig stops.
    tracked = {ns: sum(s == 2 for s, _ in got[ns]) for ns in runs}
    skipped = {ns: int(diags[ns]["poses_skipped_behind"]) for ns in runs}
    assert skipped["late_kept"] == 0, skipped
    assert tracked["late_kept"] > 100 and tracked["callbacks"] > 100, tracked
    # Most samples wait over 0.1 s of the 0.3 s between two polls: their poses are
    # skipped; the fresh ones are published, tracking.
    assert skipped["late"] > 40, skipped
    assert 5 < tracked["late"] < tracked["late_kept"] - 40, tracked


def test_inputs_node_has_a_name_of_its_own(ros_env, tmp_path):
    """Started as launch starts it (-r __node:=<name>), the node that takes the inputs is
    <name>_inputs, not a second <name>."""
    proc = start_estimator(ros_env, tmp_path, "-r", "__node:=est_launch", "-r", "__ns:=/n1")
    listener = Listener("fp_test_names")
    listener.spin()
    try:
        want = {("est_launch", "/n1"), ("est_launch_inputs", "/n1")}
        assert wait_for(lambda: want <= set(listener.node.get_node_names_and_namespaces()),
                        30.0), listener.node.get_node_names_and_namespaces()
        names = [n for n, ns in listener.node.get_node_names_and_namespaces() if ns == "/n1"]
        assert sorted(names) == ["est_launch", "est_launch_inputs"], names
        rc, out = stop(proc)
    finally:
        kill_all([proc], listener)
    assert rc == 0, out[-2000:]


def test_the_poller_wakes_less_often_only_while_every_input_is_silent():
    from fusion_poser_ros.ros import estimator_node as en

    assert en.poll_period(0.005, 0.0) == 0.005                  # streaming: as configured
    assert en.poll_period(0.005, en.IDLE_AFTER_S - 1e-3) == 0.005
    assert en.poll_period(0.005, en.IDLE_AFTER_S) == en.IDLE_POLL_PERIOD_S
    assert en.poll_period(0.005, math.inf) == en.IDLE_POLL_PERIOD_S   # never heard of
    assert en.poll_period(0.3, math.inf) == 0.3                # never more often than asked
