"""Recombined motions: one take's pelvis and legs with another take's upper body.

Analytical truths: a take mixed with itself is itself; the legs and root are the lower
take's exactly; every upper joint keeps the upper take's orientation relative to its
pelvis and the lower take's bone length; turning the upper take's whole world about the
vertical changes nothing. In shards: a share of the extra bodies is mixed, each with a
take of the same part, and is redone only when its partner changes.
"""

from pathlib import Path

import numpy as np
import pytest
from conftest import make_bandai_shards

from fusion_poser_ros import rotations as R
from fusion_poser_ros import skeleton
from fusion_poser_ros.mocap.sources import discover, load_take
from fusion_poser_ros.synth import recombine as M
from fusion_poser_ros.synth.settings import BodyShapeSettings
from fusion_poser_ros.synth.shards import plan_partners, read_shard_meta, synthesize_shards

ROOT = Path(__file__).resolve().parents[1]
LOWER_JOINTS = [j for j in range(skeleton.NUM_JOINTS) if j not in M.UPPER_JOINTS]


def _take(data, name):
    return load_take(next(iter(discover(data / "bandai1" / "data" / f"{name}.bvh"))))


@pytest.fixture(scope="module")
def walk(data):
    return _take(data, "dataset-1_walk_normal_001")


@pytest.fixture(scope="module")
def bow(data):
    return _take(data, "dataset-1_bow_active_001")


def _length(positions, j):
    return np.linalg.norm(positions[:, j] - positions[:, skeleton.PARENTS[j]], axis=-1)


def test_upper_joints_are_the_spine_and_all_it_carries():
    names = {skeleton.JOINTS[j] for j in M.UPPER_JOINTS}
    assert names == {"Spine", "Spine1", "Neck", "Head", "LeftShoulder", "LeftArm",
                     "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm",
                     "RightHand"}
    seen = {0}
    for j in M.UPPER_JOINTS:        # parents before their children
        assert skeleton.PARENTS[j] in seen
        seen.add(j)


def test_a_take_mixed_with_itself_is_itself(walk):
    same = M.upper_body_from(walk, walk, 0.0)
    np.testing.assert_allclose(same.positions, walk.positions, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(same.rotations * walk.rotations, axis=-1)), 1.0,
                               atol=1e-9)
    assert same.meta["upper_body_from"] == walk.take_id


def test_legs_are_the_lower_take_and_the_arms_the_upper_relative_to_the_pelvis(walk, bow):
    start = 12 / bow.fps            # on a frame of the upper take: no interpolation
    mix = M.upper_body_from(walk, bow, start)
    n = mix.num_frames
    assert n == min(walk.num_frames, bow.num_frames - 12)
    np.testing.assert_array_equal(mix.positions[:, LOWER_JOINTS], walk.positions[:n, LOWER_JOINTS])
    np.testing.assert_array_equal(mix.rotations[:, LOWER_JOINTS], walk.rotations[:n, LOWER_JOINTS])
    up = bow.rotations[12:12 + n]
    for j in M.UPPER_JOINTS:
        rel_mix = R.multiply(R.conjugate(mix.rotations[:, 0]), mix.rotations[:, j])
        rel_up = R.multiply(R.conjugate(up[:, 0]), up[:, j])
        np.testing.assert_allclose(np.abs(np.sum(rel_mix * rel_up, axis=-1)), 1.0, atol=1e-9)
        # the bone's direction in the pelvis frame is the upper take's, its length the lower's
        k = _length(walk.positions, j).mean() / _length(bow.positions, j).mean()
        np.testing.assert_allclose(_length(mix.positions, j),
                                   k * _length(bow.positions[12:12 + n], j), rtol=1e-9)
    # the arms now bow where the legs walk: the hands are not the walk's
    hand = skeleton.JOINT_INDEX["LeftHand"]
    assert np.abs(mix.positions[:, hand] - walk.positions[:n, hand]).max() > 0.2


def test_the_upper_take_world_turned_about_the_vertical_changes_nothing(walk, bow):
    turn = R.from_yaw(np.array(1.1))
    moved = type(bow)(**{**bow.__dict__,
                         "positions": R.rotate(turn, bow.positions) + np.array([3.0, -2.0, 0.0]),
                         "rotations": R.multiply(turn, bow.rotations)})
    a = M.upper_body_from(walk, bow, 0.3)
    b = M.upper_body_from(walk, moved, 0.3)
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-9)


def test_resampling_is_linear_between_frames_and_refuses_to_run_past_the_end(bow):
    pos, rot = M.resample(bow, bow.fps * 2, 5, 0.0)
    np.testing.assert_allclose(pos[2], bow.positions[1], atol=1e-12)
    np.testing.assert_allclose(pos[1], 0.5 * (bow.positions[0] + bow.positions[1]), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rot, axis=-1), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match=bow.take_id.replace("/", ".")):
        M.resample(bow, bow.fps, bow.num_frames + 1, 0.0)


def test_a_partner_too_short_is_refused_by_name_a_short_lower_take_mixed_whole(walk, bow):
    with pytest.raises(ValueError, match="under"):
        M.upper_body_from(walk, bow, bow.duration - 1.0)
    clip = type(walk)(**{**walk.__dict__, "positions": walk.positions[:30],
                         "rotations": walk.rotations[:30]})      # 1 s, as HDM05's shortest
    assert M.upper_body_from(clip, bow, 0.0).num_frames == 30


class _Ref:
    def __init__(self, take_id):
        self.take_id, self.source = take_id, take_id.split("/")[0]


def test_partners_are_drawn_per_extra_body_from_the_same_part_never_itself():
    todo = ([(_Ref(f"bandai1/t{i}"), "train") for i in range(40)]
            + [(_Ref(f"cmu/c{i}"), "train") for i in range(5)]
            + [(_Ref(f"cmu/v{i}"), "val") for i in range(5)])
    shapes = BodyShapeSettings(realisations=2, recombine=0.5)
    plan = plan_partners(todo, shapes, seed=0)
    assert plan == plan_partners(todo, shapes, seed=0)            # seeded
    assert 25 <= len(plan) <= 65                                  # about half of 90
    assert all(tid != p.take_id and not p.take_id.startswith("cmu/v")
               for (tid, _), p in plan.items())
    assert not any(tid.startswith("cmu/v") for tid, _ in plan)   # val is not augmented
    # every source alike, not by takes: CMU's 5 takes give about half the partners
    cmu = sum(p.source == "cmu" for p in plan.values())
    assert 0.3 < cmu / len(plan) < 0.7
    assert plan_partners(todo, BodyShapeSettings(realisations=2), seed=0) == {}
    # a larger share keeps the mixes of the smaller one (each body's draw is its own)
    more = plan_partners(todo, BodyShapeSettings(realisations=2, recombine=0.8), seed=0)
    assert all(more[k].take_id == p.take_id for k, p in plan.items())


TAKES = ["dataset-1_walk_normal_001", "dataset-1_bow_active_001"]      # both train


def test_mixed_extra_bodies_in_shards(data, tmp_path):
    m0, out = make_bandai_shards(data, tmp_path, TAKES)
    cfg = tmp_path / "mix.yaml"
    cfg.write_text(f"extends: {ROOT / 'config' / 'synth.yaml'}\n"
                   "body_shapes: {realisations: 1, recombine: 1.0}\n")
    m = synthesize_shards([tmp_path / "bandai1"], out, cfg, jobs=1)
    extra = {t["take_id"]: t for t in m["takes"] if t.get("realisation")}
    assert set(extra) == {f"bandai1/{n}" for n in TAKES}
    walk_id, bow_id = (f"bandai1/{n}" for n in TAKES)
    assert extra[walk_id]["upper_body_partner"] == bow_id
    assert extra[walk_id]["upper_body_from"] == bow_id          # 4.3 s of bow: enough
    # the person's standing height is the recorded body's, scaled; not the mix's posture
    rec = {t["take_id"]: t for t in m["takes"] if not t.get("realisation")}
    t = extra[bow_id]
    assert t["standing_height_m"] == pytest.approx(rec[bow_id]["standing_height_m"]
                                                   * t["height_ratio"])
    # the same plan again: nothing redone; without mixing: the extra bodies are redone
    f = out / t["file"]
    mtime = f.stat().st_mtime_ns
    synthesize_shards([tmp_path / "bandai1"], out, cfg, jobs=1)
    assert f.stat().st_mtime_ns == mtime
    assert read_shard_meta(f)["upper_body_version"] == M.VERSION
    synthesize_shards([tmp_path / "bandai1"], out, jobs=1, body_shapes=1)
    assert "upper_body_partner" not in read_shard_meta(f)


def test_an_upper_take_at_another_rate_covers_up_to_its_last_frame(walk, bow):
    fast = type(walk)(**{**walk.__dict__, "fps": 4 * walk.fps,
                         "positions": np.repeat(walk.positions, 4, axis=0),
                         "rotations": np.repeat(walk.rotations, 4, axis=0)})
    mix = M.upper_body_from(fast, bow, 0.0)       # 120 Hz legs, 30 Hz arms: interpolated
    assert mix.num_frames == 4 * (bow.num_frames - 1) + 1
