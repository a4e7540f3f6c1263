"""Tape-measured lengths set onto a skeleton (fusion_poser_ros.bone_lengths), and the
estimator's ``skeleton.bone_lengths``: real skeletons of every lab (HDM05's actor dg, a
CMU subject, the Bandai body), checked by measuring the result again."""

import dataclasses

import numpy as np
import pytest

from fusion_poser_ros import body_model, bone_lengths, config, skeleton
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.runtime.estimator import Estimator
from fusion_poser_ros.runtime.settings import load_estimator_settings

TAKES = ("hdm05/HDM_dg_squat1Reps_025_120", "cmu/amc/13_30", "bandai1/dataset-1_walk_normal_001")
J = skeleton.JOINT_INDEX
# The offsets no length touches: clavicles (but the shoulder joint's sideways part),
# hands, feet, toes, and the hip joints but their sideways part.
UNTOUCHED = [J[n] for n in ("LeftShoulder", "RightShoulder", "LeftToeBase", "RightToeBase")]


@pytest.fixture(scope="module")
def lab_bones(data):
    out = {}
    for t in TAKES:
        take = sources.resolve_take(t, data=data)
        out[take.source] = np.asarray(take.offsets, dtype=np.float64)
    return out


def test_lengths_of_one_skeleton_set_onto_another_measure_as_given(lab_bones):
    for name, bones in lab_bones.items():
        want = bone_lengths.measure(bones)
        assert set(want) == set(bone_lengths.NAMES)
        got = bone_lengths.with_lengths(body_model.DEFAULT_BONE_OFFSETS, want)
        again = bone_lengths.measure(got)
        for k in want:
            assert again[k] == pytest.approx(want[k], abs=1e-9), (name, k)
        # Every bone keeps its direction; what no length names stays as it was.
        for j in UNTOUCHED:
            np.testing.assert_allclose(got[j], body_model.DEFAULT_BONE_OFFSETS[j])
        for j in range(1, skeleton.NUM_JOINTS):
            a, b = got[j], body_model.DEFAULT_BONE_OFFSETS[j]
            if skeleton.JOINTS[j] not in ("LeftArm", "RightArm", "LeftUpLeg", "RightUpLeg"):
                cos = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
                assert cos == pytest.approx(1.0, abs=1e-12), (name, skeleton.JOINTS[j])
    # The labs' skeletons really differ (the reason a tape helps): HDM05's dg has the
    # widest shoulders, Bandai's body the narrowest.
    widths = {n: bone_lengths.measure(b)["shoulder_width"] for n, b in lab_bones.items()}
    assert widths["hdm05"] > widths["cmu"] > widths["bandai1"]


def test_a_subset_changes_only_its_own_lengths(lab_bones):
    d = body_model.DEFAULT_BONE_OFFSETS
    before = bone_lengths.measure(d)
    got = bone_lengths.measure(bone_lengths.with_lengths(d, {"thigh": 0.47}))
    assert got["thigh"] == pytest.approx(0.47)
    assert {k: v for k, v in got.items() if k != "thigh"} == pytest.approx(
        {k: v for k, v in before.items() if k != "thigh"})
    assert bone_lengths.measure(bone_lengths.with_lengths(d, {})) == before


@pytest.mark.parametrize("lengths, needle", [
    ({"shin": 0.4}, "bone_lengths.shin: unknown length"),
    ({"forearm": 2.6}, "bone_lengths.forearm: 2.6 m is not a person's"),
    ({"thigh": float("nan")}, "bone_lengths.thigh"),
    ({"torso": "long"}, "bone_lengths.torso: expected metres, got 'long'"),
])
def test_impossible_lengths_are_refused_by_name(lengths, needle):
    with pytest.raises(ValueError, match=needle.replace(".", r"\.")):
        bone_lengths.checked(lengths)


def test_estimator_config_refuses_a_bad_length_naming_file_and_key(tmp_path):
    cfg = tmp_path / "tape.yaml"
    base = load_estimator_settings().source
    cfg.write_text(f"extends: {base}\nskeleton: {{bone_lengths: {{forearm: 45}}}}\n")
    with pytest.raises(config.ConfigError,
                       match=r"tape\.yaml.*skeleton\.bone_lengths\.forearm"):
        load_estimator_settings(cfg)


def test_estimator_puts_the_lengths_on_its_bones(lab_bones):
    """Before calibration the estimator's bones are the default skeleton scaled to the
    standing height; with a bone file the file's bones: with bone_lengths either measures
    as given, and everything else is as it would be without them."""
    s = load_estimator_settings()
    want = bone_lengths.measure(lab_bones["hdm05"])
    tape = s.replaced(skeleton=dataclasses.replace(s.skeleton, bone_lengths=want))
    plain, taped = Estimator(s), Estimator(tape)
    assert bone_lengths.measure(taped.bones) == pytest.approx(want)
    assert bone_lengths.measure(plain.bones) != pytest.approx(want)
    np.testing.assert_allclose(taped.bones, bone_lengths.with_lengths(plain.bones, want))
    given = lab_bones["cmu"]
    est = Estimator(tape, bones=given)
    assert bone_lengths.measure(est.bones) == pytest.approx(want)
    np.testing.assert_allclose(est.bones, bone_lengths.with_lengths(given, want))


def test_a_tape_measures_the_six_lengths_a_user_is_asked_for(lab_bones):
    got = bone_lengths.measure(lab_bones["cmu"], bone_lengths.TAPE)
    assert tuple(got) == bone_lengths.TAPE
    assert got == pytest.approx({k: bone_lengths.measure(lab_bones["cmu"])[k]
                                 for k in bone_lengths.TAPE})
