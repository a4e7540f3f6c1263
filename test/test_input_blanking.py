"""runtime/input_blanking.py and `eval --blank`: the network's inputs held neutral.

The groups are checked against the input layout (``bodyframe.INPUT_NAMES``); through the
real estimator and the shipped low-latency model on a real CMU take, only the blanked
columns of each window change, blanking nothing changes nothing, and blanking every
orientation leaves the network nearly blind (a test that fails if the hook is not used).
"""

from __future__ import annotations

import numpy as np
import pytest

from fusion_poser_ros import bodyframe as bf
from fusion_poser_ros import skeleton
from fusion_poser_ros.config import CONFIG_DIR
from fusion_poser_ros.evaluation import metrics as M
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.runtime import replay
from fusion_poser_ros.runtime.estimator import Estimator
from fusion_poser_ros.runtime.input_blanking import InputBlanking
from fusion_poser_ros.runtime.settings import load_estimator_settings
from fusion_poser_ros.synth import noise
from fusion_poser_ros.synth.sensors import synthesize
from fusion_poser_ros.synth.settings import load_settings


def test_groups_are_the_layouts_columns_at_their_neutral_values():
    acc = InputBlanking(["accelerations"])
    assert [bf.INPUT_NAMES[c] for c in acc.columns] == [
        f"{s}.{c}" for s in skeleton.SENSOR_SITES for c in ("ax", "ay", "az")]
    assert (acc.values == 0).all()
    wrist = InputBlanking(["left_wrist"])
    assert [bf.INPUT_NAMES[c] for c in wrist.columns] == [
        f"left_wrist.{c}" for c in ("qw", "qx", "qy", "qz", "ax", "ay", "az")]
    assert wrist.values.tolist() == [1, 0, 0, 0, 0, 0, 0]
    both = InputBlanking(["pelvis.orientation", "orientations", "head_height"])
    assert len(both.columns) == 1 + 4 * len(skeleton.SENSOR_SITES)    # overlaps once

    rng = np.random.default_rng(0)
    x = rng.normal(size=(7, bf.NUM_INPUTS))
    y = both(x, 1.62)
    assert (x == np.random.default_rng(0).normal(size=(7, bf.NUM_INPUTS))).all()  # a copy
    assert (y[:, 0] == 1.62).all()                       # head height: standing upright
    q = y[:, 1:].reshape(7, bf.NUM_IMUS, bf.FEATURES_PER_IMU)
    assert (q[..., :4] == [1, 0, 0, 0]).all()
    np.testing.assert_array_equal(q[..., 4:], x[:, 1:].reshape(q.shape)[..., 4:])


@pytest.mark.parametrize("bad", ["left_hand", "pelvis.gyro", "orientation", ""])
def test_an_unknown_group_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=f"--blank '{bad}'"):
        InputBlanking([bad])


@pytest.fixture(scope="module")
def run(data):
    """(outputs, truth) of the shipped live model on a real walk, with a transform."""
    settings = load_estimator_settings(CONFIG_DIR / "estimator_low_latency.yaml")
    synth = load_settings()
    take = sources.load_take(sources.classify(str(data / "cmu.tar.xz"),
                                              "cmu/bvh_mb2/02/02_01.bvh"))
    streams = synthesize(take, synth, "realistic", noise.rng_for(0, take.take_id))

    def go(transform):
        est = Estimator(settings)
        est.keep_inputs = True
        seen = []
        if transform is not None:
            def record(window, standing):
                out = transform(window, standing)
                seen.append(out)
                return out
            est.input_transform = record
        pred, truth = replay.run_take(est, streams)
        return pred, truth, seen
    return go


def test_only_the_blanked_columns_reach_the_network_changed(run):
    plain, truth, _ = run(None)
    none, _, seen_none = run(InputBlanking(()))
    np.testing.assert_array_equal(none.body_positions, plain.body_positions)
    blind, _, seen = run(InputBlanking(["orientations"]))
    wrist, _, seen_w = run(InputBlanking(["left_wrist.acceleration"]))
    assert len(seen) == len(seen_none) > 100
    cols = InputBlanking(["left_wrist.acceleration"]).columns
    keep = np.setdiff1d(np.arange(bf.NUM_INPUTS), cols)
    for a, b in zip(seen_none, seen_w, strict=True):
        np.testing.assert_array_equal(a[:, keep], b[:, keep])
        assert (b[:, cols] == 0).all()
    err = {k: M.mpjpe_mm(p.body_positions, truth.body_positions)
           for k, p in (("plain", plain), ("blind", blind), ("wrist", wrist))}
    assert err["blind"] > 2 * err["plain"], err
    assert err["wrist"] != err["plain"]
