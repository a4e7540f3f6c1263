"""Body-shape augmentation: the same motion on other bones, and balanced sampling.

Analytical truths: unit factors give the take back (the recorded joints, also where FK of
the rotations misses them); scaled bones have exactly the scaled length at every frame
and keep every orientation; the extra bodies' shards carry their
own standing height, and the takes as recorded are not redone when the setting changes.
"""

import numpy as np
import pytest
import torch
from conftest import make_bandai_shards

from fusion_poser_ros import skeleton
from fusion_poser_ros.mocap.sources import discover, load_take
from fusion_poser_ros.model import data as D
from fusion_poser_ros.synth import body_shape as B
from fusion_poser_ros.synth.shards import read_shard_meta, synthesize_shards

J = skeleton.JOINT_INDEX


@pytest.fixture(scope="module")
def walk(data):
    ref = next(r for r in discover(data / "bandai1" / "data" / "dataset-1_walk_normal_001.bvh"))
    return load_take(ref)


def _length(positions, joint):
    return np.linalg.norm(positions[:, joint] - positions[:, skeleton.PARENTS[joint]], axis=-1)


def test_unit_factors_give_the_take_back(walk, data):
    same, ratio = B.reshape(walk, {"size": 1.0})
    np.testing.assert_allclose(same.positions, walk.positions, atol=1e-9)
    assert ratio == pytest.approx(1.0)
    # an HDM05 clip, whose FK misses the file's joints by centimetres: its joints are kept
    squat = load_take(next(r for r in discover(data / "hdm05.zip")
                           if r.take_id == "hdm05/HDM_dg_squat1Reps_027_120"))
    assert squat.retarget_error_m() > 0.01
    np.testing.assert_allclose(B.reshape(squat, {})[0].positions, squat.positions, atol=1e-9)


def test_scaled_bones_keep_orientations_and_have_the_scaled_length(walk):
    f = {"legs": 1.12, "arms": 1.15, "torso": 0.9}
    big, ratio = B.reshape(walk, f)
    np.testing.assert_array_equal(big.rotations, walk.rotations)
    for joint, k in (("LeftLeg", 1.12), ("RightFoot", 1.12), ("LeftHand", 1.15),
                     ("RightForeArm", 1.15), ("Spine1", 0.9), ("Head", 1.0)):
        np.testing.assert_allclose(_length(big.positions, J[joint]),
                                   k * _length(walk.positions, J[joint]), rtol=1e-6)
    # the pelvis rises with the legs, so the feet stay near the floor
    leg = np.linalg.norm(walk.offsets[[J["LeftLeg"], J["LeftFoot"]]], axis=-1).sum()
    leg_big = np.linalg.norm(big.offsets[[J["LeftLeg"], J["LeftFoot"]]], axis=-1).sum()
    np.testing.assert_allclose(big.positions[:, 0], walk.positions[:, 0] * leg_big / leg)
    feet = [J["LeftFoot"], J["RightFoot"]]
    assert abs(big.positions[:, feet, 2].min() - walk.positions[:, feet, 2].min()) < 0.02
    # rest height: legs longer, torso shorter, head the same
    assert ratio == pytest.approx(B.rest_posture_height(big.offsets)
                                  / B.rest_posture_height(walk.offsets))
    assert 0.9 < ratio < 1.1
    with pytest.raises(ValueError, match="wings"):
        B.reshape(walk, {"wings": 2.0})


def test_sampled_bodies_are_plausible_and_seeded():
    rng = np.random.default_rng(0)
    draws = [B.sample_factors(rng, 0.06, 0.05) for _ in range(2000)]
    sizes = np.array([d["size"] for d in draws])
    assert np.std(np.log(sizes)) == pytest.approx(0.06, rel=0.1)
    assert set(draws[0]) == {"size", *B.BONE_GROUPS}
    again = B.sample_factors(np.random.default_rng(0), 0.06, 0.05)
    assert again == draws[0]


TAKES = ["dataset-1_walk_normal_001", "dataset-1_bow_childish_001"]   # train, val


def test_extra_bodies_in_shards(data, tmp_path):
    m0, out = make_bandai_shards(data, tmp_path, TAKES)
    first = {t["file"]: read_shard_meta(out / t["file"])["fingerprint"] for t in m0["takes"]}
    m = synthesize_shards([tmp_path / "bandai1"], out, jobs=1, body_shapes=2)
    files = sorted(t["file"] for t in m["takes"])
    assert files == sorted(["train/bandai1__dataset-1_walk_normal_001.npz",
                            "train/bandai1__dataset-1_walk_normal_001__shape1.npz",
                            "train/bandai1__dataset-1_walk_normal_001__shape2.npz",
                            "val/bandai1__dataset-1_bow_childish_001.npz"])
    # the takes as recorded were kept, not redone
    for f, fp in first.items():
        assert read_shard_meta(out / f)["fingerprint"] == fp
    by_r = {t.get("realisation", 0): t for t in m["takes"] if t["part"] == "train"}
    base = by_r[0]["standing_height_m"]
    for r in (1, 2):
        t = by_r[r]
        assert t["standing_height_m"] == pytest.approx(base * t["height_ratio"])
        assert t["height_ratio"] != 1.0 and t["body_shape"]["size"] != 1.0
    # fewer extra bodies keep the ones they share
    shape1 = out / "train/bandai1__dataset-1_walk_normal_001__shape1.npz"
    fp1 = read_shard_meta(shape1)["fingerprint"]
    synthesize_shards([tmp_path / "bandai1"], out, jobs=1, body_shapes=1)
    assert read_shard_meta(shape1)["fingerprint"] == fp1
    m = synthesize_shards([tmp_path / "bandai1"], out, jobs=1, body_shapes=2)
    ws = D.load_windows(out, ["train"], [-4, 0, 2], "training")
    assert len(ws) == 3 * by_r[0]["windows"]
    heights = {round(float(h), 5) for h in ws.standing_height[:, 0]}
    assert len(heights) == 3     # three bodies, three standing heights
    # inputs of an extra body differ from the recorded body's (other bones, other errors)
    n = by_r[0]["windows"]
    assert not torch.allclose(ws.inputs[:n], ws.inputs[n:2 * n])


def test_balanced_sampling_weights():
    src = torch.tensor([0] * 80 + [1] * 15 + [2] * 5)         # bandai1, cmu, hdm05
    low = torch.zeros(100, dtype=torch.bool)
    low[95:] = True                                              # the hdm05 windows
    ws = D.WindowSet(inputs=torch.zeros(100, 1, 43), standing_height=torch.ones(100, 1),
                     positions=torch.zeros(100, 21, 3), rotations=torch.zeros(100, 21, 3, 3),
                     root_velocity=torch.zeros(100, 2), low_pose=low, source=src,
                     sources=["bandai1", "cmu", "hdm05"])
    natural = D.sampling_weights(ws, 1.0, 1.0)
    torch.testing.assert_close(natural, torch.full((100,), 0.01, dtype=torch.float64))
    equal = D.sampling_weights(ws, 0.0, 1.0)
    shares = [float(equal[src == i].sum()) for i in range(3)]
    assert shares == pytest.approx([1 / 3] * 3)
    boosted = D.sampling_weights(ws, 0.0, 2.0)
    assert float(boosted[95]) == pytest.approx(2 * float(boosted[80]) * 15 / 5)


def test_time_warp_scales_time_only(walk):
    """Played twice as fast (clean sensors): each sample is the original's two samples on,
    with the same orientation and four times the free acceleration (a = d2x/dt2, t / 2),
    exactly so when the position splines' cutoff doubles too (the synthesis keeps it: a
    real sensor's bandwidth does not follow the motion)."""
    from dataclasses import replace

    from fusion_poser_ros.synth.sensors import synthesize
    from fusion_poser_ros.synth.settings import load_settings

    settings = load_settings()
    fast = B.time_warp(walk, 2.0)
    assert fast.duration == pytest.approx(walk.duration / 2)
    assert B.time_warp(walk, 1.0) is walk
    a = synthesize(walk, settings, "clean")
    twice = replace(settings.spline, cutoff_hz=2 * settings.spline.cutoff_hz)
    b = synthesize(fast, replace(settings, spline=twice), "clean")
    # Away from the ends, whose extrapolation spans fixed seconds (sensors._extend_ends).
    n = min(len(b.times), (len(a.times) + 1) // 2)
    inner = slice(15, n - 15)
    np.testing.assert_allclose(np.abs((b.orientation[inner] * a.orientation[::2][inner])
                                      .sum(-1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(b.free_acc[inner], 4.0 * a.free_acc[::2][inner],
                               rtol=1e-6, atol=1e-6)
    speeds = [B.sample_speed(np.random.default_rng(i), 0.8, 1.25) for i in range(500)]
    assert 0.8 <= min(speeds) and max(speeds) <= 1.25
    assert np.median(np.log(speeds)) == pytest.approx(np.log(0.8 * 1.25) / 2, abs=0.03)
    assert B.sample_speed(np.random.default_rng(0), 1.0, 1.0) == 1.0
