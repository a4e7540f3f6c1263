"""Body frame T(t), inputs/targets, windows and calibration (eq. 1-3, 5, 7-11)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_sensors import fixed_pose, limb_motion, make_take

from fusion_poser_ros import bodyframe as bf
from fusion_poser_ros import rotations as rot
from fusion_poser_ros import skeleton
from fusion_poser_ros.synth import noise, sensors
from fusion_poser_ros.synth.settings import NoiseProfile, load_settings

J = skeleton.JOINT_INDEX
DEG = np.pi / 180


@pytest.fixture(scope="module")
def settings():
    return load_settings()


@pytest.fixture(scope="module")
def walk():
    fps = 120.0
    t = np.arange(int(8 * fps)) / fps
    local, root = limb_motion(t, yaw0=0.4)
    return make_take(local, root, fps, take_id="user/walk")


def turned(take, angle: float, shift) -> object:
    """The same take with the whole world turned about +z and shifted horizontally."""
    q = rot.from_yaw(np.array(angle))
    return dataclasses.replace(take, positions=rot.rotate(q, take.positions) + shift,
                               rotations=rot.multiply(q, take.rotations))


# ------------------------------------------------------------------ eq. 5, frames


def test_body_world_round_trip():
    rng = np.random.default_rng(0)
    n = 50
    frame = bf.BodyFrame(yaw=rng.uniform(-4, 4, n), origin=rng.normal(size=(n, 3)))
    p = rng.normal(size=(n, 21, 3))
    q = rot.normalize(rng.normal(size=(n, 21, 4)))
    for kind, x in (("point", p), ("vector", p), ("rotation", q), ("point", p[:, 0])):
        np.testing.assert_allclose(bf.to_world(frame, bf.to_body(frame, x, kind), kind), x,
                                   atol=1e-12)
        np.testing.assert_allclose(bf.to_body(frame, bf.to_world(frame, x, kind), kind), x,
                                   atol=1e-12)
    # The root itself sits at the origin of its own frame, facing +x.
    tilt = rot.multiply(rot.from_axis_angle([0, 1, 0], 0.3), rot.from_axis_angle([1, 0, 0], 0.5))
    root_q = rot.multiply(rot.from_yaw(frame.yaw), tilt)        # pitch and roll: same heading
    f2 = bf.root_frame(root_q, frame.origin)
    np.testing.assert_allclose(f2.yaw, frame.yaw - 2 * np.pi * np.round(frame.yaw / (2 * np.pi)),
                               atol=1e-12)
    np.testing.assert_allclose(bf.to_body(f2, frame.origin, "point"), 0, atol=1e-12)
    with pytest.raises(ValueError, match="kind"):
        bf.to_body(frame, p, "pose")


@pytest.mark.parametrize("heading", bf.HEADINGS)
def test_world_yaw_turn_leaves_inputs_and_targets_unchanged(settings, walk, heading):
    a = sensors.synthesize(walk, settings, "clean")
    b = sensors.synthesize(turned(walk, 2.3, [3.0, -2.0, 0.0]), settings, "clean")
    xa, ta = bf.body_frame_features(a, heading=heading)
    xb, tb = bf.body_frame_features(b, heading=heading)
    np.testing.assert_allclose(xb, xa, atol=1e-9)
    np.testing.assert_allclose(tb.positions, ta.positions, atol=1e-9)
    np.testing.assert_allclose(tb.rotations, ta.rotations, atol=1e-9)
    np.testing.assert_allclose(tb.root_velocity, ta.root_velocity, atol=1e-9)
    d = np.angle(np.exp(1j * (tb.root_yaw - ta.root_yaw)))
    np.testing.assert_allclose(d, 2.3, atol=1e-9)


def test_the_twist_heading_is_the_heading_upright_and_stays_defined_lying_down():
    """Eq. 9's two definitions agree for a yaw then a pitch or a roll; lying on the back
    (pelvis forward axis straight up) the projection of that axis swings through large
    angles with a few degrees of wobble, the twist about the vertical does not."""
    rng = np.random.default_rng(3)
    psi = rng.uniform(-3, 3, 200)
    for axis in ([0, 1, 0], [1, 0, 0]):
        q = rot.multiply(rot.from_yaw(psi), rot.from_axis_angle(axis, rng.uniform(-1.2, 1.2, 200)))
        for heading in bf.HEADINGS:
            d = np.angle(np.exp(1j * (bf.root_heading(q, heading) - psi)))
            np.testing.assert_allclose(d, 0, atol=1e-9)
    pitch = -np.pi / 2 + rng.uniform(-3, 3, 200) * DEG            # forward axis up
    wobble = rot.multiply(rot.from_axis_angle([0, 1, 0], pitch),
                          rot.from_axis_angle([1, 0, 0], rng.uniform(-3, 3, 200) * DEG))
    lying = rot.multiply(rot.from_yaw(psi), wobble)
    assert np.allclose(rot.rotate(lying, np.array([1.0, 0, 0]))[:, 2], 1, atol=3e-3)
    twist = np.abs(np.angle(np.exp(1j * (bf.root_heading(lying, "twist") - psi))))
    forward = np.abs(np.angle(np.exp(1j * (bf.root_heading(lying, "forward") - psi))))
    assert twist.max() < 6 * DEG and np.percentile(forward, 50) > 20 * DEG
    with pytest.raises(ValueError, match="'sideways' is not a heading"):
        bf.root_heading(lying, "sideways")


# ------------------------------------------------------------------ eq. 1-3, windows, targets


def test_feature_layout(settings):
    n, heading = 240, 1.0
    local = rot.identity((n, 21))
    local[:, 0] = rot.from_yaw(np.full(n, heading))
    root = np.tile([2.0, 1.0, 0.95], (n, 1))
    root[:, 2] += 1e-3 * np.sin(np.arange(n) / 20)          # a little sway, no held frames
    st = sensors.synthesize(make_take(local, root, 60.0), settings, "clean")
    x, targets = bf.body_frame_features(st)
    assert x.shape == (st.num_frames, 43) == (st.num_frames, bf.NUM_INPUTS)
    assert len(bf.INPUT_NAMES) == 43 and bf.INPUT_NAMES[1:8] == (
        "head.qw", "head.qx", "head.qy", "head.qz", "head.ax", "head.ay", "head.az")
    h, q, a = bf.split_inputs(x)
    np.testing.assert_array_equal(h, x[:, 0])
    np.testing.assert_allclose(h, st.tracker_position[:, 2])
    # A T-pose: every calibrated bone is the body frame itself, so q = (1, 0, 0, 0).
    np.testing.assert_allclose(q, np.broadcast_to([1.0, 0, 0, 0], q.shape), atol=1e-9)
    np.testing.assert_allclose(a, 0, atol=1e-2)
    np.testing.assert_array_equal(x[:, 1 + 7 * 2: 1 + 7 * 3], np.concatenate([q[:, 2], a[:, 2]],
                                                                            axis=1))
    assert targets.positions.shape == (st.num_frames, 21, 3)
    np.testing.assert_allclose(targets.positions[:, 0], 0, atol=1e-12)
    np.testing.assert_allclose(targets.positions[:, J["Head"]],
                               np.broadcast_to([0, 0, 0.6], (st.num_frames, 3)), atol=1e-6)


def test_quaternion_sign_is_canonical(settings, walk):
    st = sensors.synthesize(walk, settings, "realistic", noise.rng_for(1, walk.take_id))
    x, targets = bf.body_frame_features(st)
    _, q, _ = bf.split_inputs(x)
    assert np.all(q[..., 0] >= 0) and np.all(targets.rotations[..., 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)


def test_windows(settings):
    offsets = settings.window_offsets
    n, f = 40, 3
    x = np.arange(n * f, dtype=float).reshape(n, f)
    stacked, centres = bf.windows(x, offsets)
    np.testing.assert_array_equal(centres, np.arange(15, n - 6))
    assert stacked.shape == (n - 21, len(offsets), f)
    for row, c in zip(stacked, centres, strict=True):
        np.testing.assert_array_equal(row, x[[c + o for o in offsets]])
    stacked, centres = bf.windows(x, [0, 1, 2])
    np.testing.assert_array_equal(centres, np.arange(0, n - 2))
    assert bf.windows(x[:10], offsets)[0].shape == (0, 10, f)
    # padded at the start (as the estimator pads): frames before the first are the first
    stacked, centres = bf.windows(x, [-20, -3, 0, 2], pad_before=5)
    np.testing.assert_array_equal(centres, np.arange(15, n - 2))
    np.testing.assert_array_equal(stacked[0], x[[0, 12, 15, 17]])
    np.testing.assert_array_equal(stacked[5], x[[0, 17, 20, 22]])
    np.testing.assert_array_equal(stacked[6], x[[1, 18, 21, 23]])


@pytest.mark.parametrize("heading, v_body", [(2.0, (1.3, 0.0)), (-0.7, (0.0, -0.6)),
                                             (0.3, (-0.8, 0.4))])
def test_root_velocity_in_the_body_frame(settings, heading, v_body):
    fps, n = 120.0, 600
    t = np.arange(n) / fps
    local = fixed_pose(n)
    local[:, 0] = rot.from_yaw(np.full(n, heading))
    v_world = bf.velocity_to_world(np.array(v_body), np.array(heading))
    root = np.stack([v_world[0] * t, v_world[1] * t, np.full(n, 0.95)], axis=1)
    st = sensors.synthesize(make_take(local, root, fps), settings, "clean")
    _, targets = bf.body_frame_features(st)
    np.testing.assert_allclose(targets.root_velocity,
                               np.broadcast_to(v_body, targets.root_velocity.shape), atol=1e-9)


# ------------------------------------------------------------------ calibration (eq. 7-8)


def _calibration_take(seconds_still: float = 2.0, heading: float = 0.7):
    """A T-pose facing ``heading`` (slight sway), then the walking motion."""
    fps = 120.0
    n0 = int(seconds_still * fps)
    t = np.arange(n0 + int(6 * fps)) / fps
    local, root = limb_motion(t, yaw0=heading)
    local[:n0] = rot.identity((n0, 21))
    local[:n0, 0] = rot.from_yaw(np.full(n0, heading))
    root[:n0] = root[n0] + np.stack([0 * t[:n0], 0 * t[:n0], 1e-3 * np.sin(5 * t[:n0])], 1)
    return make_take(local, root, fps, take_id="user/calib"), n0 / fps


def _mounted(settings):
    """Sites strapped at odd angles: 25 deg yaw on the left wrist, others arbitrary."""
    sites = dict(settings.sites)
    turns = {"left_wrist": [0, 0, 25], "right_wrist": [20, -10, 140], "left_leg": [5, 80, 30],
             "right_leg": [-10, 95, -60], "pelvis": [0, -90, 12], "head": [0, 0, -8]}
    for name, deg in turns.items():
        sites[name] = dataclasses.replace(sites[name], mounting_deg=deg)
    return dataclasses.replace(settings, sites=sites)


def _calibrate(st, seconds, known_bones):
    n = int(seconds * st.rate_hz)
    sel = slice(5, n - 5)
    valid = st.imu_valid[sel].all(axis=1) & st.tracker_valid[sel]
    return bf.calibrate(st.orientation[sel], st.tracker_orientation[sel], known_bones[sel],
                        st.head_imu_in_tracker, valid=valid), sel


def _world_discrepancy(st, calib, sel):
    """Per IMU: B(c) R_offset_est^-1 R_offset_true B(c)^-1 (world frame, at calibration)."""
    e = st.errors
    true_offset = rot.conjugate(rot.multiply(e.mounting_error, st.mounting))
    c = (sel.start + sel.stop) // 2
    bones = st.truth.rotations[c, [s for s in _bone_indices()]]
    d = rot.multiply(rot.multiply(bones, rot.conjugate(calib.offsets)),
                     rot.multiply(true_offset, rot.conjugate(bones)))
    return d


def _bone_indices():
    return [load_settings().sites[s].bone_index for s in skeleton.SENSOR_SITES]


def test_calibration_exact_without_noise(settings):
    take, still = _calibration_take()
    s = _mounted(settings)
    prof = NoiseProfile(imu_world_yaw_deg=180.0, mounting_error_deg=5.0)
    st = sensors.synthesize(take, s, prof, noise.rng_for(2, take.take_id))
    bones = st.truth.rotations[:, _bone_indices()]
    calib, sel = _calibrate(st, still, bones)
    assert abs(st.errors.imu_world_yaw) > 0.1
    assert calib.phi == pytest.approx(st.errors.imu_world_yaw, abs=1e-9)
    np.testing.assert_allclose(rot.angle_between(_world_discrepancy(st, calib, sel),
                                                 rot.identity((6,))), 0, atol=1e-7)
    # Calibrated, the sensors give the bones for the whole take, moving or not.
    np.testing.assert_allclose(rot.angle_between(calib.bones(st.orientation), bones), 0,
                               atol=1e-7)


def test_calibration_recovers_mounting_yaw_and_heading_offset(settings):
    """A user with a 25 deg wrist yaw and an unknown IMU-world heading, realistic noise."""
    take, still = _calibration_take()
    s = _mounted(settings)
    real = dataclasses.replace(settings.profiles["realistic"], mounting_error_deg=0.0)
    worst_phi = worst_yaw = 0.0
    for seed in range(4):
        st = sensors.synthesize(take, s, real, noise.rng_for(seed, take.take_id))
        # The pose is the canonical T-pose, the heading from the head tracker.
        head_q = rot.multiply(st.tracker_orientation, rot.conjugate(st.tracker_mounting))
        heading = bf.circular_mean(rot.yaw(head_q[: int(still * st.rate_hz)]))
        assert heading == pytest.approx(0.7, abs=0.5 * DEG)
        known = bf.tpose_bones(np.full(st.num_frames, heading))
        calib, sel = _calibrate(st, still, known)
        dphi = np.angle(np.exp(1j * (calib.phi - st.errors.imu_world_yaw)))
        worst_phi = max(worst_phi, abs(dphi))
        mount = rot.conjugate(calib.offsets)                   # sensor in bone, recovered
        wrist = skeleton.SENSOR_SITES.index("left_wrist")
        worst_yaw = max(worst_yaw, abs(rot.yaw(mount[wrist]) - 25 * DEG))
        d = _world_discrepancy(st, calib, sel)
        assert np.all(np.abs(rot.yaw(d)) < 0.5 * DEG), np.degrees(rot.yaw(d))
        # Tilt can be no better than the sensors' own tilt error (2.5 deg RMS).
        assert np.all(rot.angle_between(d, rot.identity((6,))) < 4 * 2.5 * DEG)
    assert worst_phi < 0.5 * DEG and worst_yaw < 0.5 * DEG, (np.degrees(worst_phi),
                                                             np.degrees(worst_yaw))


def test_calibration_with_mounting_error_absorbs_it(settings):
    """Full realistic profile: the drawn mounting error is what the calibration finds."""
    take, still = _calibration_take()
    s = _mounted(settings)
    st = sensors.synthesize(take, s, "realistic", noise.rng_for(9, take.take_id))
    bones = st.truth.rotations[:, _bone_indices()]
    calib, sel = _calibrate(st, still, bones)
    assert abs(np.angle(np.exp(1j * (calib.phi - st.errors.imu_world_yaw)))) < 0.5 * DEG
    d = _world_discrepancy(st, calib, sel)
    assert np.all(np.abs(rot.yaw(d)) < 0.5 * DEG)
    err = rot.angle_between(calib.bones(st.orientation), bones)
    assert np.median(err) < 4 * DEG and np.percentile(err, 99) < 12 * DEG


def test_eq8_root_orientation():
    n = 200
    t = np.linspace(0, 4, n)
    phi, mount = 1.2, rot.from_rotvec([0.2, -1.4, 0.3])
    root_c = rot.from_yaw(np.array(0.5))
    yaw_only = rot.from_yaw(0.5 + 0.8 * np.sin(t))
    bowing = rot.multiply(yaw_only, rot.from_axis_angle([0, 1, 0], 0.5 * np.sin(t) ** 2))
    for root in (yaw_only, bowing):
        imu = rot.multiply(rot.from_yaw(np.array(-phi)), rot.multiply(root, mount))
        got = bf.root_orientation(imu, imu[0], phi, root_c)
        np.testing.assert_allclose(rot.angle_between(got, root), 0, atol=1e-7)
    # The paper's printed form, R^(t) R^(c)^-1 R(phi) R^(c) (identity mounting, R_root(c) =
    # R(phi) R^(c)), agrees under yaw-only motion and not once the pelvis bows.
    for root, agrees in ((yaw_only, True), (bowing, False)):
        imu = rot.multiply(rot.from_yaw(np.array(-phi)), root)
        printed = rot.multiply(rot.multiply(imu, rot.conjugate(imu[0])),
                               rot.multiply(rot.from_yaw(np.array(phi)), imu[0]))
        ours = bf.root_orientation(imu, imu[0], phi, root[0])
        np.testing.assert_allclose(rot.angle_between(ours, root), 0, atol=1e-7)
        gap = rot.angle_between(printed, root).max()
        assert (gap < 1e-7) if agrees else (gap > 10 * DEG)


# ------------------------------------------------------------------ eq. 9-11


def _circle_walk(settings):
    fps, n = 120.0, 1200
    t = np.arange(n) / fps
    r, w = 2.5, 0.5
    local, _ = limb_motion(t)
    local[:, 0] = rot.multiply(rot.from_yaw(w * t + np.pi / 2),
                               rot.from_axis_angle([0, 1, 0], 0.1 * np.sin(3 * t)))
    root = np.stack([r * np.cos(w * t), r * np.sin(w * t), 0.95 + 0.02 * np.sin(6 * t)], 1)
    return sensors.synthesize(make_take(local, root, fps), settings, "clean")


def test_eq9_eq10_recover_the_root(settings):
    st = _circle_walk(settings)
    _, targets = bf.body_frame_features(st)
    calib = bf.stream_calibration(st)
    theta = bf.root_heading(calib.bones(st.orientation)[:, bf.PELVIS])          # eq. 9
    np.testing.assert_allclose(np.angle(np.exp(1j * (theta - targets.root_yaw))), 0, atol=1e-9)
    head = bf.head_from_tracker(st.tracker_position, st.tracker_orientation, st.tracker_point,
                                st.tracker_mounting)
    p_root = bf.root_position(head, theta, targets.positions[:, J["Head"]])        # eq. 10
    np.testing.assert_allclose(p_root, targets.root_position, atol=1e-9)
    # The paper's form with the tracker itself: its body-frame position predicted instead.
    tracker_body = bf.to_body(bf.BodyFrame(targets.root_yaw, targets.root_position),
                              st.tracker_position, "point")
    np.testing.assert_allclose(bf.root_position(st.tracker_position, theta, tracker_body),
                               targets.root_position, atol=1e-9)


def test_eq11_smoothing_recovers_the_root_trajectory(settings):
    st = _circle_walk(settings)
    _, targets = bf.body_frame_features(st)
    dt, alpha = 1.0 / st.rate_hz, 0.1
    truth = targets.root_position
    v = bf.velocity_to_world(targets.root_velocity, targets.root_yaw)
    exact = bf.smooth_root(truth, v, dt, alpha)
    np.testing.assert_allclose(exact[:, 2], truth[:, 2])            # height: eq. 10 as is
    assert np.abs(exact - truth).max() < 5e-3                       # dead reckoning is tight
    # Noisy eq. 10 positions (1 cm jitter per axis): the filter removes most of it.
    rng = np.random.default_rng(0)
    noisy = truth + rng.normal(0, 0.01, truth.shape)
    smooth = bf.smooth_root(noisy, v, dt, alpha)
    raw_err = np.sqrt(np.mean(np.sum((noisy - truth)[:, :2] ** 2, -1)))
    err = np.sqrt(np.mean(np.sum((smooth - truth)[30:, :2] ** 2, -1)))
    assert err < 0.4 * raw_err, (err, raw_err)
    # One step equals the formula.
    step = bf.smooth_root_step(smooth[9], noisy[10], v[10], dt, alpha)
    expect = smooth[9, :2] + alpha * (noisy[10, :2] - smooth[9, :2]) + (1 - alpha) * v[10] * dt
    np.testing.assert_allclose(step[:2], expect)
    np.testing.assert_allclose(step, smooth[10])
