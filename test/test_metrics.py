"""Metric functions (evaluation/metrics.py) against hand-computed cases."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from fusion_poser_ros import rotations as rot
from fusion_poser_ros import skeleton
from fusion_poser_ros.evaluation import metrics as M

J = skeleton.NUM_JOINTS
RNG = np.random.default_rng(7)


def poses(n: int = 5) -> np.ndarray:
    return RNG.normal(scale=0.5, size=(n, J, 3))


def quats(n: int = 5) -> np.ndarray:
    return rot.normalize(RNG.normal(size=(n, J, 4)))


def test_known_offset_gives_known_mpjpe():
    true = poses()
    pred = true + np.array([0.03, 0.04, 0.0])            # 3-4-5 triangle: 50 mm everywhere
    assert M.mpjpe_mm(pred, true) == pytest.approx(50.0)
    assert M.global_mpjpe_mm(pred, true) == pytest.approx(50.0)
    np.testing.assert_allclose(M.mpjpe_mm(pred, true, per_frame=True), 50.0)
    # Only the 15 evaluation joints count: errors on the others are ignored.
    other = np.setdiff1d(np.arange(J), skeleton.EVAL_INDEX)
    assert len(skeleton.EVAL_INDEX) == 15 and len(other) == 6
    bad = true.copy()
    bad[:, other] += 10.0
    assert M.mpjpe_mm(bad, true) == pytest.approx(0.0, abs=1e-9)
    # One joint of 15 off by 15 cm: 10 mm mean.
    one = true.copy()
    one[:, skeleton.JOINT_INDEX["LeftHand"], 2] += 0.15
    assert M.mpjpe_mm(one, true) == pytest.approx(10.0)
    assert M.mpjpe_mm(one, true, joints=None) == pytest.approx(150.0 / J)
    with pytest.raises(ValueError, match="shapes differ"):
        M.mpjpe_mm(pred[:2], true)


def test_known_rotation_gives_known_angle():
    true = quats()
    turn = rot.from_axis_angle(RNG.normal(size=3), np.radians(10.0))
    pred = rot.multiply(true, turn)                       # 10 deg about any axis, every joint
    assert M.angle_deg(pred, true) == pytest.approx(10.0, abs=1e-6)
    np.testing.assert_allclose(M.angle_deg(pred, true, per_frame=True), 10.0, atol=1e-6)
    # q and -q are one rotation.
    assert M.angle_deg(-true, true) == pytest.approx(0.0, abs=1e-5)
    assert M.angle_deg(-pred, true) == pytest.approx(10.0, abs=1e-6)
    # Rotation matrices are accepted too, mixed with quaternions.
    assert M.angle_deg(rot.to_matrix(pred), true) == pytest.approx(10.0, abs=1e-6)
    # 180 deg is the largest geodesic angle.
    flip = rot.multiply(true, rot.from_axis_angle([0, 0, 1.0], np.pi))
    assert M.angle_deg(flip, true) == pytest.approx(180.0, abs=1e-5)


def test_root_cm():
    true = RNG.normal(size=(8, 3))
    assert M.root_cm(true + [0.0, 0.0, -0.05], true) == pytest.approx(5.0)
    per = M.root_cm(true + np.array([[0.06, 0.08, 0]] * 4 + [[0, 0, 0]] * 4), true,
                    per_frame=True)
    np.testing.assert_allclose(per, [10.0] * 4 + [0.0] * 4)


def test_jitter_of_a_cubic_trajectory():
    dt = 1 / 30
    t = np.arange(40) * dt
    c = np.array([0.5, -1.0, 2.0])                        # p(t) = c t^3 + quadratic
    p = np.zeros((t.size, J, 3))
    p[:] = (c * t[:, None] ** 3 + 0.3 * t[:, None] ** 2 - t[:, None])[:, None, :]
    expected = 6.0 * np.linalg.norm(c)                    # |p'''| everywhere
    assert M.jitter(p, dt) == pytest.approx(expected, rel=1e-6)
    vals, valid = M.jitter(p, dt, per_frame=True)
    assert not valid[:3].any() and valid[3:].all()
    np.testing.assert_allclose(vals[3:], expected, rtol=1e-6)
    # A straight line at constant speed has no jitter.
    line = np.zeros_like(p)
    line[:] = (t[:, None] * [1.0, 2.0, 0.0])[:, None, :]
    assert M.jitter(line, dt) == pytest.approx(0.0, abs=1e-6)
    # Differences never span a gap in the frames.
    frames = np.concatenate([np.arange(10), np.arange(20, 50)])
    _, valid = M.jitter(p, dt, frames=frames, per_frame=True)
    assert valid.sum() == (10 - 3) + (30 - 3)
    assert not valid[10:13].any()


def test_low_pose_mask_and_standing_height():
    ph = np.concatenate([np.full(90, 1.6), np.full(10, 1.0)])   # 10 % squatting
    takes = [SimpleNamespace(source="hdm05", subject="dg", posture_height=ph[:50]),
             SimpleNamespace(source="hdm05", subject="dg", posture_height=ph[50:]),
             SimpleNamespace(source="cmu", subject="13", posture_height=np.full(5, 1.5))]
    st = M.standing_heights(takes)
    assert st == {"hdm05/dg": pytest.approx(1.6), "cmu/13": pytest.approx(1.5)}
    mask = M.low_pose_mask(ph, st["hdm05/dg"])
    assert mask.sum() == 10 and mask[90:].all()
    # The threshold is 75 %: 1.21 m is not low for a 1.6 m standing height, 1.19 m is.
    assert not M.low_pose_mask(np.array([1.21]), 1.6)[0]
    assert M.low_pose_mask(np.array([1.19]), 1.6)[0]


def _fake(take_id, source, n, offset_m, low_from):
    true = poses(n)
    frames = np.arange(n)
    truth = SimpleNamespace(
        take_id=take_id, source=source, subject="s", rate_hz=30.0, frames=frames,
        body_positions=true, positions=true + 1.0, body_orientations=quats(n),
        root_position=true[:, 0] + 1.0,
        posture_height=np.where(frames >= low_from, 0.5, 1.6))
    pred = SimpleNamespace(
        take_id=take_id, frames=frames, body_positions=true + [offset_m, 0, 0],
        positions=true + 1.0 + [0, offset_m, 0], body_orientations=truth.body_orientations,
        root_position=truth.root_position + [0, 0, offset_m])
    return pred, truth


def test_take_metrics_and_summary():
    a = M.take_metrics(*_fake("cmu/bvh/x", "cmu", 10, 0.01, low_from=8), standing=1.6)
    b = M.take_metrics(*_fake("bandai2/y", "bandai2", 30, 0.05, low_from=30), standing=1.6)
    np.testing.assert_allclose(a.mpjpe_mm, 10.0)
    np.testing.assert_allclose(a.root_cm, 1.0)
    assert a.low_pose.sum() == 2 and not b.low_pose.any()
    s = M.summarise([a, b])
    assert s["overall"]["frames"] == 40 and s["overall"]["takes"] == 2
    assert s["overall"]["mpjpe_mm"] == pytest.approx((10 * 10 + 30 * 50) / 40)
    assert s["overall"]["global_mpjpe_mm"] == pytest.approx((10 * 10 + 30 * 50) / 40)
    assert s["overall"]["angle_deg"] == pytest.approx(0.0, abs=1e-5)
    assert s["per_source"]["cmu"]["mpjpe_mm"] == pytest.approx(10.0)
    assert s["per_source"]["bandai"]["root_cm"] == pytest.approx(5.0)   # bandai1/2: one
    assert s["low_pose"]["frames"] == 2 and s["low_pose"]["mpjpe_mm"] == pytest.approx(10.0)
    assert s["per_source_low_pose"]["bandai"]["frames"] == 0
    assert s["per_source_low_pose"]["bandai"]["mpjpe_mm"] is None
    # A constant offset has the truth's jitter: prediction and truth side by side.
    jit = s["overall"]["jitter"]
    assert jit["prediction"] == pytest.approx(jit["truth"])
    assert M.summarise([])["overall"]["mpjpe_mm"] is None
