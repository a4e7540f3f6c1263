"""The streaming estimator (runtime/) on a real take, with faults injected.

The model is a real ONNX network: a ridge regression fitted on windows made by the training
pipeline (``bodyframe.body_frame_features``) from CMU 02_01, written by ``tiny_onnx``
(the export of model/ is exercised by its own tests and in ``test_exported_model``).
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import tiny_onnx

from fusion_poser_ros import bodyframe as bf
from fusion_poser_ros import config, skeleton
from fusion_poser_ros import rotations as rot
from fusion_poser_ros.evaluation import metrics as M
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.runtime import replay, samples
from fusion_poser_ros.runtime.estimator import Estimator, ModelMismatchError, State
from fusion_poser_ros.runtime.settings import load_estimator_settings, rig_mismatches
from fusion_poser_ros.synth import noise
from fusion_poser_ros.synth.sensors import synthesize
from fusion_poser_ros.synth.settings import load_settings

SITES = skeleton.SENSOR_SITES
WRIST = SITES.index("left_wrist")
TRACKER = len(SITES)


@pytest.fixture(scope="module")
def synth():
    return load_settings()


@pytest.fixture(scope="module")
def est_settings():
    """The configured estimator, publishing the (tiny) model's pose as it is (no rigid
    skeleton, no output filter): these tests are about inputs, states and eq. 7-11; the
    skeleton and the filter are test_rigid_body's and test_output_filter's (mirror
    averaging, on in the shipped config, is tested on its own)."""
    s = load_estimator_settings()
    return s.replaced(skeleton=dataclasses.replace(s.skeleton, positions="network"),
                      output_filter=dataclasses.replace(s.output_filter, enabled=False),
                      mirror_average=False)


@pytest.fixture(scope="module")
def take(data):
    ref = sources.classify(str(data / "cmu.tar.xz"), "cmu/bvh_mb2/02/02_01.bvh")
    return sources.load_take(ref)


@pytest.fixture(scope="module")
def streams(take, synth):
    s = synthesize(take, synth, "realistic", noise.rng_for(0, take.take_id))
    # Preconditions of the fault tests: no tracker dropout of its own, a real yaw offset.
    assert s.tracker_valid.all() and abs(s.errors.imu_world_yaw) > 0.2
    return s


@pytest.fixture(scope="module")
def model(take, synth, tmp_path_factory):
    train = [synthesize(take, synth, "realistic", noise.rng_for(seed, take.take_id))
             for seed in range(1, 5)]
    x, y = tiny_onnx.training_windows(train, synth.window_offsets, synth.calibration_s)
    w, b = tiny_onnx.fit_ridge(x, y, lam=30.0)
    return tiny_onnx.write_model(tmp_path_factory.mktemp("model") / "ridge.onnx", w, b,
                                 synth.rate_hz, synth.window_offsets)


@pytest.fixture()
def est(est_settings, model):
    return Estimator(est_settings, model=model)


def feed(est, streams, events=None):
    """Every sample of ``streams`` through ``est`` as every replay pushes them (its
    ``samples.SampleTable``); all outputs. ``events`` (stamp, sensor, frame[, overrides])
    instead: edited timelines and junk values (that no table holds), pushed one by one."""
    if events is None:
        return samples.feed(est, samples.from_streams(streams)) + est.pop()
    acc = streams.specific_force
    out = []
    for ev in events:
        stamp, sensor, i = ev[:3]
        extra = ev[3] if len(ev) > 3 else {}
        if sensor < TRACKER:
            est.push_imu(SITES[sensor], stamp, extra.get("q", streams.orientation[i, sensor]),
                         extra.get("a", acc[i, sensor]))
        else:
            est.push_tracker(stamp, extra.get("p", streams.tracker_position[i]),
                             extra.get("q", streams.tracker_orientation[i]))
        out.extend(est.pop())
    return out + est.pop()


def events_of(streams, drop=None):
    """Sample events as a list; drop(sensor, frame) -> True removes a sample (silence)."""
    ev = list(zip(*[a.tolist() for a in replay.sample_events(streams)], strict=True))
    return [e for e in ev if not (drop and drop(e[1], e[2]))]


def steady_profile(synth):
    """The realistic sensor errors without packet loss or tracker dropouts."""
    return dataclasses.replace(synth.profile("realistic"), packet_loss=0.0,
                               tracker_dropouts_per_min=0.0)


def still_streams(base, yaw: float, synth, seed: int):
    """``base`` turned to face ``yaw`` (rad), through ``steady_profile``'s sensors."""
    turn = rot.from_yaw(np.array(yaw))
    still = dataclasses.replace(base, positions=rot.rotate(turn, base.positions),
                                rotations=rot.multiply(turn, base.rotations))
    return synthesize(still, synth, steady_profile(synth), np.random.default_rng(seed))


def assert_finite(outputs):
    for o in outputs:
        assert isinstance(o.state, State)
        if o.has_pose:
            for a in (o.positions, o.orientations, o.body_positions, o.body_orientations,
                      o.root_position, o.root_velocity):
                assert np.isfinite(a).all()
            np.testing.assert_allclose(np.linalg.norm(o.orientations, axis=-1), 1.0, atol=1e-9)
        else:
            assert o.state in (State.WAITING, State.CALIBRATING, State.LOST)


def states(outputs):
    return [o.state for o in outputs]


def first(outputs, state):
    return next(i for i, o in enumerate(outputs) if o.state == state)


# ---------------------------------------------------------------------- configuration


def test_config_matches_the_synthesized_rig(est_settings, synth):
    assert rig_mismatches(est_settings, synth) == []
    assert est_settings.calibration.duration_s == synth.calibration_s


def test_config_errors_name_file_and_key(tmp_path):
    text = (config.CONFIG_DIR / "estimator.yaml").read_text()
    bad = tmp_path / "estimator.yaml"
    bad.write_text(text.replace("smoothing_alpha:", "smoothing_alfa:"))
    with pytest.raises(config.ConfigError, match=r"estimator.yaml: unknown key 'smoothing_alfa'"):
        load_estimator_settings(bad)
    bad.write_text(text.replace("pose: nominal", "pose: star"))
    with pytest.raises(config.ConfigError, match=r"calibration.pose"):
        load_estimator_settings(bad)


# ---------------------------------------------------------------------- a real take


def test_real_take_waiting_calibrating_tracking(est, streams, synth):
    s = copy.copy(streams)
    s.tracker_valid = streams.tracker_valid.copy()
    s.tracker_valid[:12] = False                      # the headset comes on 0.4 s late
    pred, truth = replay.run_take(est, s, calibrate="live")
    trace = [st for _, st, _ in pred.trace]
    # States only move forward: waiting -> calibrating -> tracking (or degraded).
    order = {State.WAITING: 0, State.CALIBRATING: 1, State.TRACKING: 2, State.DEGRADED: 2}
    ranks = [order[State(v)] for v in trace]
    assert ranks == sorted(ranks) and ranks[0] == 0 and ranks[-1] == 2
    assert State.CALIBRATING in trace
    waiting = [r for _, st, r in pred.trace if st == State.WAITING]
    assert all("head_tracker/pose" in r for r in waiting)
    assert pred.num_frames > 20 and np.isfinite(pred.positions).all()
    assert est.calibration.ok
    # Poses are stamped on the model clock, frame by frame, a lookahead behind the input.
    assert np.all(np.diff(pred.frames) == 1)
    assert np.all(pred.latency_ms >= 1000 * max(synth.window_offsets) / synth.rate_hz)
    # The fitted model reproduces its take; eq. 9-11 put it in the tracking frame.
    assert M.mpjpe_mm(pred.body_positions, truth.body_positions) < 25.0
    assert M.angle_deg(pred.body_orientations, truth.body_orientations) < 10.0
    assert M.root_cm(pred.root_position, truth.root_position) < 6.0
    assert M.global_mpjpe_mm(pred.positions, truth.positions) < 80.0
    health = {h.name: h for h in est.sensors()}
    assert set(health) == set(SITES) | {"head_tracker"}
    assert health["head_tracker"].accepted == int(s.tracker_valid.sum())
    assert health["left_wrist"].accepted == int(s.imu_valid[:, WRIST].sum())
    assert all(h.rejected == 0 for h in health.values())


def head_of(streams, n: int):
    """The first n frames of synthesized streams (a short take)."""
    per_frame = ("times", "orientation", "free_acc", "specific_force", "tracker_position",
                 "tracker_orientation", "imu_valid", "tracker_valid", "imu_times",
                 "tracker_times")
    truth = dataclasses.replace(streams.truth, positions=streams.truth.positions[:n],
                                rotations=streams.truth.rotations[:n])
    return dataclasses.replace(streams, truth=truth,
                               **{k: getattr(streams, k)[:n] for k in per_frame})


def test_calibrate_first_covers_the_whole_take(est_settings, model, streams, synth):
    """Eval mode: calibrate on the take's sensors, then replay it from its first frame."""
    lookahead = max(synth.window_offsets)
    for n in (streams.num_frames, 20):                  # 20 frames: shorter than a calibration
        est = Estimator(est_settings, model=model)
        pred, truth = replay.run_take(est, head_of(streams, n))
        assert est.calibration.ok and min(n, 30) - 1 <= est.calibration.frames <= 30
        # The last frame may wait for samples that never come (the recording ends).
        assert pred.frames[0] <= 1 and n - 2 - lookahead <= pred.frames[-1] <= n - 1 - lookahead
        assert np.all(np.diff(pred.frames) == 1)
        assert State.CALIBRATING not in [st for _, st, _ in pred.trace]
        history = -min(synth.window_offsets)
        np.testing.assert_array_equal(pred.padded, pred.frames < history)
        assert np.isfinite(pred.positions).all()
        full = ~pred.padded                           # windows as training makes them
        if full.any():
            assert M.mpjpe_mm(pred.body_positions[full], truth.body_positions[full]) < 25.0


def test_calibration_recovers_the_heading_offset(est_settings, model, take, synth):
    for seed in (0, 3):
        s = synthesize(take, synth, "realistic", noise.rng_for(seed, take.take_id))
        est = Estimator(est_settings, model=model)
        replay.run_take(est, s)
        rep = est.calibration
        assert rep.ok and rep.pose == "nominal" and rep.frames == 30
        err = np.degrees(np.angle(np.exp(1j * (np.radians(rep.phi_deg)
                                               - s.errors.imu_world_yaw))))
        assert abs(err) < 1.5, (seed, rep.phi_deg)
        assert 0.5 < rep.quality <= 1.0 and rep.heading_spread_deg < 2.0
        # Standing height (for models that take it): the tracker's height, user upright.
        assert rep.standing_height_m == pytest.approx(
            np.median(s.tracker_position[:30, 2]), abs=0.02)


@pytest.mark.parametrize("heading", bf.HEADINGS)
def test_inputs_are_the_training_inputs(est_settings, model, take, synth, heading, tmp_path):
    """Nominal stamps and clean sensors: each window fed to the model is the training one,
    in the body frame of the heading (eq. 9) the model's metadata names."""
    if heading != bf.DEFAULT_HEADING:
        model = tiny_onnx.constant_model(tmp_path / f"{heading}.onnx", synth.rate_hz,
                                         synth.window_offsets, np.zeros((21, 3)),
                                         meta={"heading": heading})
    s = synthesize(take, synth, "clean")
    est = Estimator(est_settings, model=model)
    assert est.heading == heading
    est.keep_inputs = True
    events = list(zip(*replay.sample_events(s, stamps="nominal"), strict=True))
    outputs = [o for o in feed(est, s, events) if o.has_pose]
    x, _ = bf.body_frame_features(s, calibration_s=synth.calibration_s, heading=heading)
    other, _ = bf.body_frame_features(s, calibration_s=synth.calibration_s,
                                      heading=next(h for h in bf.HEADINGS if h != heading))
    assert np.abs(other - x).max() > 1e-3          # the two definitions differ on this take
    win, centres = bf.windows(x, synth.window_offsets)
    ref = dict(zip(centres.tolist(), win, strict=True))
    checked = 0
    for o in outputs:
        if o.frame in ref:
            np.testing.assert_allclose(o.window, ref[o.frame], atol=1e-9)
            checked += 1
    assert checked >= 40


def test_a_window_reaching_before_the_take_is_padded_as_training_pads(est_settings, take,
                                                                       synth, tmp_path):
    """A window longer than the calibration (45 frames back against 30): the first poses'
    windows reach before the timeline's start; the estimator pads them with its first
    frame, and the shards pad theirs the same way (``bf.windows(pad_before=)``)."""
    offs = [-45, -20, -4, 0, 2]
    s = synthesize(take, synth, "clean")
    x, y = tiny_onnx.training_windows([s], offs, synth.calibration_s)
    w, b = tiny_onnx.fit_ridge(x, y, lam=30.0)
    path = tiny_onnx.write_model(tmp_path / "wide.onnx", w, b, synth.rate_hz, offs)
    est = Estimator(est_settings.replaced(window_offsets=offs), model=path)
    est.keep_inputs = True
    events = list(zip(*replay.sample_events(s, stamps="nominal"), strict=True))
    outputs = [o for o in feed(est, s, events) if o.has_pose]
    feats, _ = bf.body_frame_features(s, calibration_s=synth.calibration_s)
    pad = 45 - round(synth.calibration_s * synth.rate_hz)        # as synth.shards pads
    win, centres = bf.windows(feats, offs, pad_before=pad)
    ref = dict(zip(centres.tolist(), win, strict=True))
    padded = [o for o in outputs if o.padded and o.frame in ref]
    assert len(padded) >= 10
    for o in padded + [o for o in outputs if not o.padded][:20]:
        np.testing.assert_allclose(o.window, ref[o.frame], atol=1e-9)


def test_tpose_calibration_and_user_moved(est_settings, model, synth):
    """A held T-pose calibrates sensor-to-bone offsets; moving during it fails, named."""
    from test_sensors import make_take

    fps, n = 60.0, 240
    local = rot.identity((n, skeleton.NUM_JOINTS))
    root = np.tile([0.3, -0.2, 0.98], (n, 1))
    base = make_take(local, root, fps, take_id="user/tpose")
    s = still_streams(base, 0.7, synth, seed=5)           # facing 40 deg left
    prof = steady_profile(synth)
    cfg = copy.deepcopy(est_settings)
    cfg.calibration.pose = "tpose"
    cfg.calibration.max_motion_deg = 10.0
    cfg.calibration.max_tracker_motion_m = 0.05
    est = Estimator(cfg, model=model)
    replay.run_take(est, s)
    rep = est.calibration
    assert rep.ok and rep.pose == "tpose" and max(rep.motion_deg.values()) < 10
    err = np.angle(np.exp(1j * (np.radians(rep.phi_deg) - s.errors.imu_world_yaw)))
    assert abs(np.degrees(err)) < 2.0
    # The measured offsets put every calibrated bone back into the T-pose (within noise).
    bones = est._calib.bones(s.orientation[:30])                 # noqa: SLF001
    ang = np.degrees(rot.angle_between(bones, bf.tpose_bones(0.7)[None]))
    assert np.median(ang) < 4.0
    # The same calibration over a walk: the user moved.
    est = Estimator(cfg, model=model)
    walk = synthesize(load_take_02_01(), synth, prof, np.random.default_rng(5))
    out = replay.run_take(est, walk)[0]
    assert not est.calibration.ok and "user moved" in est.calibration.reason
    assert out.num_frames == 0
    assert any("calibration failed: user moved" in r for _, _, r in out.trace)


def test_npose_calibration_measures_the_offsets(est_settings, model, synth):
    """Arms down, palms in (N-pose) with an unknown sensor strapping: calibrated bones come
    back as the N-pose, wrists included."""
    from test_sensors import make_take

    fps, n = 60.0, 240
    local = rot.identity((n, skeleton.NUM_JOINTS))
    local[:, skeleton.JOINT_INDEX["LeftArm"]] = rot.from_rotvec(np.array([-np.pi / 2, 0, 0]))
    local[:, skeleton.JOINT_INDEX["RightArm"]] = rot.from_rotvec(np.array([np.pi / 2, 0, 0]))
    base = make_take(local, np.tile([0.0, 0.5, 0.98], (n, 1)), fps, take_id="user/npose")
    s = still_streams(base, -1.2, synth, seed=11)
    cfg = copy.deepcopy(est_settings)
    cfg.calibration.pose = "npose"
    cfg.calibration.max_motion_deg = 10.0
    est = Estimator(cfg, model=model)
    replay.run_take(est, s)
    rep = est.calibration
    assert rep.ok and rep.pose == "npose", rep.reason
    bones = est._calib.bones(s.orientation[:30])                 # noqa: SLF001
    ang = np.degrees(rot.angle_between(bones, bf.npose_bones(-1.2)[None]))
    assert np.median(ang) < 4.0
    # The T-pose assumption on the same data puts the wrists 90 deg off.
    wrists = [skeleton.SENSOR_SITES.index(w) for w in ("left_wrist", "right_wrist")]
    ang_t = np.degrees(rot.angle_between(bones[:, wrists], bf.tpose_bones(-1.2)[None, wrists]))
    assert np.median(ang_t) > 80


def load_take_02_01():
    from fusion_poser_ros.paths import data_dir

    ref = sources.classify(str(data_dir() / "cmu.tar.xz"), "cmu/bvh_mb2/02/02_01.bvh")
    return sources.load_take(ref)


def test_sensor_missing_during_calibration(est, streams):
    ev = events_of(streams, drop=lambda k, i: k == WRIST and 10 <= i < 16)
    out = feed(est, streams, ev)
    assert any("sensor missing: imu/left_wrist/data" in o.reason for o in out)
    assert est.calibrated and est.calibration.ok     # restarted, then done
    assert any(o.has_pose for o in out)
    assert_finite(out)


# ---------------------------------------------------------------------- faults


def test_bad_samples_are_rejected_counted_and_change_nothing(est_settings, model, streams):
    base = feed(Estimator(est_settings, model=model), streams)
    ev = events_of(streams)
    q_ok = streams.orientation[20, 0]
    bad = [
        {"q": [math.nan, 0, 0, 1]}, {"q": [0.0, 0, 0, 0]}, {"q": q_ok * 1.5},
        {"a": [0.0, math.inf, 0.0]}, {"a": [0.0, 0.0, 1e4]}, {"q": [1, 2]},
        {"q": None}, {"q": "w"},
    ]
    injected = []
    for j, e in enumerate(ev):
        injected.append(e)
        if e[1] == 0 and e[2] % 10 == 5:                # a bad head IMU sample now and then
            b = bad[(e[2] // 10) % len(bad)]
            injected.append((e[0] + 0.004, 0, e[2], b))
        if e[1] == TRACKER and e[2] == 40:
            injected.append((e[0] + 0.002, TRACKER, 40, {"p": [math.nan, 0, 1.6]}))
            injected.append((math.nan, TRACKER, 40, {}))
        del j
    est = Estimator(est_settings, model=model)
    out = feed(est, streams, injected)
    assert_finite(out)
    poses = [o for o in out if o.has_pose]
    ref = [o for o in base if o.has_pose]
    assert len(poses) == len(ref)
    for a, b in zip(poses, ref, strict=True):
        np.testing.assert_array_equal(a.positions, b.positions)
    h = {s.name: s for s in est.sensors()}
    head = h["head"].rejected_by_reason
    assert head["non_finite"] >= 3 and head["non_unit_quaternion"] >= 2
    assert head.get("out_of_range", 0) >= 1
    assert h["head_tracker"].rejected_by_reason == {"non_finite": 1, "bad_stamp": 1}
    assert h["head"].received == h["head"].accepted + h["head"].rejected


def test_out_of_order_and_duplicate_stamps(est_settings, model, streams):
    base = [o for o in feed(Estimator(est_settings, model=model), streams) if o.has_pose]
    ev = events_of(streams)
    # Swap pairs of consecutive left-wrist samples (delivered out of order), repeat some,
    # and deliver one sample half a second late.
    wrist = [j for j, e in enumerate(ev) if e[1] == WRIST]
    for a in wrist[20:60:10]:
        b = next(j for j in wrist if j > a)
        ev[a], ev[b] = ev[b], ev[a]
    dup = [ev[j] for j in wrist[30:70:10]]
    late = ev[wrist[40]]
    out_ev = []
    for e in ev:
        out_ev.append(e)
        if e in dup:
            out_ev.append(e)
        if e[1] == WRIST and e[2] == late[2] + 15:
            out_ev.append(late)
    est = Estimator(est_settings, model=model)
    out = [o for o in feed(est, streams, out_ev) if o.has_pose]
    h = {s.name: s for s in est.sensors()}["left_wrist"]
    assert h.reordered == 4
    assert h.rejected_by_reason == {"duplicate": 4, "too_late": 1}
    # Samples put back in order give the same poses, to within the interpolation across a
    # sample that had not arrived yet when a frame was computed (a few mm at most).
    assert len(out) == len(base)
    diff = [np.abs(a.body_positions - b.body_positions).max()
            for a, b in zip(out, base, strict=True)]
    assert max(diff) < 5e-3 and min(diff) == 0.0


def test_silent_sensor_degraded_then_lost_then_recovers(est, streams):
    ev = events_of(streams, drop=lambda k, i: k == WRIST and 35 <= i < 68)
    out = feed(est, streams, ev)
    assert_finite(out)
    post = out[first(out, State.TRACKING):]
    seq = states(post)
    d, lost = first(post, State.DEGRADED), first(post, State.LOST)
    assert d < lost
    assert "imu/left_wrist/data stale" in post[d].reason
    assert "imu/left_wrist/data lost" in post[lost].reason
    assert post[d].has_pose and not post[lost].has_pose
    assert seq[-1] == State.TRACKING and post[-1].has_pose        # recovered
    # Degraded from 0.1 s of silence, lost from 1 s.
    silent_from = 35 / 30
    assert post[d].stamp + 0.2 >= silent_from + 0.1 - 0.05
    assert (post[lost].stamp + 0.2) - silent_from == pytest.approx(1.0, abs=0.1)


def test_tracker_dropout_degraded_pose_continues(est_settings, model, streams):
    base = [o for o in feed(Estimator(est_settings, model=model), streams) if o.has_pose]
    est = Estimator(est_settings, model=model)
    ev = events_of(streams, drop=lambda k, i: k == TRACKER and 45 <= i < 60)
    out = feed(est, streams, ev)
    assert_finite(out)
    poses = [o for o in out if o.has_pose]
    assert len(poses) == len(base)                      # no frame lost
    deg = [o for o in poses if o.state == State.DEGRADED]
    assert len(deg) >= 12
    assert all("head_tracker/pose stale" in o.reason and "dead-reckoned" in o.reason
               for o in deg)
    assert poses[-1].state == State.TRACKING
    # Dead reckoning keeps the root near the truth and continuous.
    truth = streams.truth.positions[[o.frame for o in poses], 0]
    root = np.stack([o.root_position for o in poses])
    assert np.linalg.norm(root - truth, axis=1).max() < 0.15
    assert np.linalg.norm(np.diff(root, axis=0), axis=1).max() < 0.06   # < 1.8 m/s steps


def test_clock_jump_backwards_restarts_the_timeline(est, streams):
    ev = events_of(streams)
    cut = next(j for j, e in enumerate(ev) if e[2] >= 60)
    out = feed(est, streams, ev[:cut])                  # a bag played to 2 s ...
    again = feed(est, streams, ev)                      # ... and restarted from 0
    assert_finite(out + again)
    h = est.sensors()
    assert all(s.clock_jumps == 1 for s in h)
    assert est.timeline_resets == 1
    # After the restart: stamps start over, the calibration is kept (no calibrating).
    assert again[0].stamp < out[-1].stamp
    assert State.CALIBRATING not in states(again)
    assert any("clock jumped" in o.reason for o in again if o.state == State.WAITING) or \
        again[0].has_pose
    assert sum(o.has_pose for o in again) >= len(streams.times) - 12


def test_one_sensor_clock_glitch_is_rejected(est, streams):
    ev = events_of(streams)
    glitch = [(e[0] - 5.0, *e[1:]) if e[1] == WRIST and 40 <= e[2] < 42 else e for e in ev]
    out = feed(est, streams, glitch)
    assert_finite(out)
    h = {s.name: s for s in est.sensors()}["left_wrist"]
    assert h.rejected_by_reason == {"clock_jump": 2} and h.clock_jumps == 1
    assert est.timeline_resets == 0
    assert out[-1].state == State.TRACKING


def test_silence_everywhere_with_tick(est, streams):
    ev = events_of(streams)
    cut = next(j for j, e in enumerate(ev) if e[2] >= 50)
    out = feed(est, streams, ev[:cut])
    for t in np.arange(50, 120) / 30.0:
        est.tick(float(t))
    out += est.pop()
    assert_finite(out)
    assert out[-1].state == State.LOST and not out[-1].has_pose
    est.tick(math.nan)
    est.tick("soon")                                    # ignored, never raised
    assert est.push_imu("left_knee", 1.0, [1, 0, 0, 0], [0, 0, 9.81]) is False
    assert est.unknown_sites["left_knee"] == 1


def test_fuzz_never_raises_never_nan(est, streams):
    rng = np.random.default_rng(1)
    ev = events_of(streams)
    junk = [math.nan, math.inf, -math.inf, 0.0, 1e300, -1.0]
    out = []
    for e in ev:
        extra = {}
        if rng.random() < 0.15:
            key = rng.choice(["q", "a"] if e[1] < TRACKER else ["q", "p"])
            v = rng.normal(size=4 if key == "q" else 3)
            v[rng.integers(v.size)] = junk[rng.integers(len(junk))]
            extra[key] = v
        stamp = e[0] + (rng.normal(0, 0.05) if rng.random() < 0.05 else 0.0)
        out += feed(est, streams, [(stamp, e[1], e[2], extra)])
    assert_finite(out)
    assert any(o.has_pose for o in out)


# ---------------------------------------------------------------------- the model contract


def test_model_mismatch_is_refused_with_a_clear_message(est_settings, tmp_path, synth):
    rate, offs = synth.rate_hz, synth.window_offsets
    pose = np.zeros((skeleton.NUM_JOINTS, 3))
    cases = {
        "rate_hz: model 60": dict(rate_hz=60.0),
        "window_offsets: model": dict(window_offsets=[-15, -10, -7, -4, -2, -1, 0, 1, 2, 3]),
        "sensor sites": dict(sites=["head", "pelvis", "left_wrist", "right_wrist", "left_leg",
                                    "chest"]),
        "input features": dict(feature_names=["head_height"] + list(bf.INPUT_NAMES[1:][::-1])),
        "joints": dict(joints=list(skeleton.JOINTS[:15])),
        "heading: 'sideways' is not one": dict(heading="sideways"),
    }
    for i, (msg, over) in enumerate(cases.items()):
        path = tiny_onnx.constant_model(tmp_path / f"m{i}.onnx", rate, offs, pose, meta=over)
        with pytest.raises(ModelMismatchError, match=msg) as e:
            Estimator(est_settings, model=path)
        assert str(path) in str(e.value) and "estimator.yaml" in str(e.value)
    # A graph whose window differs from its own metadata.
    meta = tiny_onnx.metadata(rate, offs)
    w = np.zeros((5 * bf.NUM_INPUTS, 63 + 2 + 189))
    raw = tiny_onnx.linear_model_bytes(w, np.zeros(254), 5, meta)
    (tmp_path / "win.onnx").write_bytes(raw)
    with pytest.raises(ModelMismatchError, match=r"shape \['batch', 5, 43\]"):
        Estimator(est_settings, model=tmp_path / "win.onnx")
    # Not a Fusion Poser model at all, and no model.
    raw = tiny_onnx.linear_model_bytes(np.zeros((10 * 43, 254)), np.zeros(254), 10, {})
    (tmp_path / "plain.onnx").write_bytes(raw.replace(b"fusion_poser", b"something_x_"))
    with pytest.raises(ModelMismatchError, match="no 'fusion_poser' metadata"):
        Estimator(est_settings, model=tmp_path / "plain.onnx")
    with pytest.raises(FileNotFoundError, match="nowhere.onnx"):
        Estimator(est_settings, model=tmp_path / "nowhere.onnx")
    # The configured window must match too (config edited, model unchanged).
    good = tiny_onnx.constant_model(tmp_path / "good.onnx", rate, offs, pose)
    cfg = copy.deepcopy(est_settings)
    cfg.rate_hz = 60.0
    with pytest.raises(ModelMismatchError, match="configured 60 Hz"):
        Estimator(cfg, model=good)


def test_standing_height_input_and_exact_root(est_settings, tmp_path, streams, synth):
    """A constant pose whose head sits where the tracker says: eq. 10 is exact."""
    # The true body-frame pose at one frame, as a constant model output.
    t = bf.frame_targets(streams.truth.positions, streams.truth.rotations, 1 / 30)
    pose = t.positions[40]
    path = tiny_onnx.constant_model(tmp_path / "const.onnx", synth.rate_hz,
                                    synth.window_offsets, pose, standing=True)
    cfg = copy.deepcopy(est_settings)
    cfg.smoothing_alpha = 1.0                          # eq. 11 off: the eq. 10 value itself
    est = Estimator(cfg, model=path)
    assert est._model.needs_standing                           # noqa: SLF001
    pred, truth = replay.run_take(est, streams)
    assert pred.num_frames > 20
    # Root = head from the tracker - R(theta) head(body): at frame 40 the pose is the truth,
    # so the error is the rig's (heading from the pelvis IMU, tracker noise and offsets).
    j = int(np.flatnonzero(pred.frames == 40)[0])
    assert np.linalg.norm(pred.root_position[j] - truth.root_position[j]) < 0.05
    np.testing.assert_allclose(pred.body_positions[0], pose, atol=1e-5)
    assert est.calibration.standing_height_m > 1.3


def test_model_exported_by_the_model_package(est_settings, data, streams, tmp_path):
    """A tiny real training by model/ (P1 + P2), exported to ONNX, runs in the estimator."""
    pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import shutil

    from fusion_poser_ros.model import export as E
    from fusion_poser_ros.model import settings as S
    from fusion_poser_ros.model import train as T
    from fusion_poser_ros.synth.shards import synthesize_shards

    src = tmp_path / "bandai1" / "data"
    src.mkdir(parents=True)
    for name in ("dataset-1_walk_normal_001", "dataset-1_bow_childish_001"):   # train, val
        shutil.copy(data / "bandai1" / "data" / f"{name}.bvh", src / f"{name}.bvh")
    synthesize_shards([src.parent], tmp_path / "shards", jobs=1)
    tiny = {"model.convlstm_channels": 8, "model.rnn_hidden": 32, "model.rnn_layers": 2,
            "model.p2_hidden": 24, "model.head_hidden": 64, "batch_size": 64, "threads": 1,
            "max_steps": 3, "epochs": 1, "data_dir": str(tmp_path / "shards"),
            "out_dir": str(tmp_path / "run")}
    T.run(S.DEFAULT_PATH, tiny, quiet=True)
    path = tmp_path / "model.onnx"
    meta = E.export(tmp_path / "run" / "last.pt", path)
    est = Estimator(est_settings, model=path)
    assert est.model_info["variant"] == meta["variant"]
    pred, truth = replay.run_take(est, streams)
    assert pred.num_frames > 20 and np.isfinite(pred.positions).all()
    assert est.calibration.ok
    # Three training steps learn little, but the pose is a body in the tracking frame.
    assert M.root_cm(pred.root_position, truth.root_position) < 100.0


def test_saved_calibration_reproduces_the_poses(est_settings, model, streams):
    """calibration_state -> JSON -> load_calibration_state: a restarted estimator gives the
    same poses as the one that calibrated, with no calibration of its own."""
    import json

    first = Estimator(est_settings, model=model)
    feed(first, streams)
    saved = json.loads(json.dumps(first.calibration_state()))
    first.resync("again")
    again = [o for o in feed(first, streams) if o.has_pose]
    restarted = Estimator(est_settings, model=model)
    restarted.load_calibration_state(saved)
    out = feed(restarted, streams)
    assert State.CALIBRATING not in states(out)
    poses = [o for o in out if o.has_pose]
    assert len(poses) == len(again)
    np.testing.assert_allclose(np.stack([o.positions for o in poses]),
                               np.stack([o.positions for o in again]), atol=1e-9)
    broken = {k: v for k, v in saved.items() if k != "phi_rad"}
    with pytest.raises(ValueError, match="phi_rad"):
        Estimator(est_settings, model=model).load_calibration_state(broken)
    ok, message = restarted.reset_heading()
    assert ok and "heading realigned" in message
    assert not Estimator(est_settings, model=model).reset_heading()[0]


def test_sample_table_holds_every_arrived_sample_once_in_stamp_order(streams):
    t = samples.from_streams(streams)
    assert len(t) == int(streams.imu_valid.sum() + streams.tracker_valid.sum())
    assert (np.diff(t.stamp) >= 0).all()
    imu = t.sensor < TRACKER
    np.testing.assert_array_equal(t.quaternion[imu],
                                  streams.orientation[t.frame[imu], t.sensor[imu]])
    np.testing.assert_array_equal(t.vector[imu],
                                  streams.specific_force[t.frame[imu], t.sensor[imu]])
    np.testing.assert_array_equal(t.vector[~imu], streams.tracker_position[t.frame[~imu]])
    free = samples.from_streams(streams, acceleration="free")
    np.testing.assert_array_equal(free.vector[imu], streams.free_acc[t.frame[imu], t.sensor[imu]])
    # Split and merged again: the same table.
    again = samples.SampleTable.merged([t.rows(imu), t.rows(~imu)])
    for key in ("stamp", "sensor", "quaternion", "vector", "frame"):
        np.testing.assert_array_equal(getattr(again, key)[np.lexsort((again.sensor,
                                                                      again.frame,
                                                                      again.stamp))],
                                      getattr(t, key))


def test_nearest_rotation_keeps_rotations_and_projects_the_rest():
    from fusion_poser_ros.runtime.model_session import nearest_rotation

    rng = np.random.default_rng(5)
    q = rng.normal(size=(21, 4))
    m = rot.to_matrix(q / np.linalg.norm(q, axis=1, keepdims=True))
    m32 = m.astype(np.float32).astype(np.float64)          # as ONNX Runtime hands them over
    assert nearest_rotation(m32) is m32
    bent = m + rng.normal(size=m.shape) * 1e-2
    bent[3] = bent[3] @ np.diag([1.0, 1.0, -1.0])           # a reflection among them
    r = nearest_rotation(bent)
    assert np.allclose(np.einsum("...ji,...jk->...ik", r, r), np.eye(3), atol=1e-12)
    assert (np.linalg.det(r) > 0).all()
    others = np.r_[0:3, 4:21]
    assert np.abs(r[others] - m[others]).max() < 0.05        # the nearest, not any rotation


def test_mirror_average_gives_the_mirror_image_the_mirrored_pose(streams, synth):
    """``mirror_average``: the shipped network's answer averaged with its answer for the
    mirror image. The user's mirror image then gets exactly the mirrored pose, which one
    network alone does not (else the average would change nothing); and it is the mean
    of the two plain runs."""
    from fusion_poser_ros import mirror
    from fusion_poser_ros.runtime.model_session import ModelSession

    s = load_estimator_settings().replaced(mirror_average=False)
    x, _ = bf.body_frame_features(streams, calibration_s=synth.calibration_s)
    win, _ = bf.windows(x, s.window_offsets)
    picks = win[::max(1, len(win) // 6)][:6]
    np.testing.assert_array_equal(mirror.inputs(mirror.inputs(picks)), picks)
    plain = ModelSession(s.model_path(), s)
    avg = ModelSession(s.model_path(), s.replaced(mirror_average=True))
    gaps = []
    for w in picks:
        a, am = avg.run(w, 1.6), mirror.pose(*avg.run(mirror.inputs(w), 1.6))
        for u, v in zip(a, am, strict=True):
            np.testing.assert_allclose(u, v, atol=2e-5)
        p, pm = plain.run(w, 1.6), mirror.pose(*plain.run(mirror.inputs(w), 1.6))
        for u, v, got in zip(p, pm, a, strict=True):
            np.testing.assert_allclose(got, (u + v) / 2, atol=2e-5)
        gaps.append(float(np.abs(p[0] - pm[0]).max()))
    assert max(gaps) > 5e-3, gaps                      # metres: the network alone is not
