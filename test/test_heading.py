"""Eq. 9's heading definition (``synth.heading``, ``bodyframe.HEADINGS``) from the shards
through training and export to the estimator: a model reads and predicts in the body frame
of the data it was trained on, and nothing mixes two definitions."""

import json
import shutil

import numpy as np
import pytest
from conftest import TINY_NET, make_bandai_shards, train_tiny

from fusion_poser_ros import bodyframe as bf
from fusion_poser_ros import config
from fusion_poser_ros.model import export as E
from fusion_poser_ros.model import train as T
from fusion_poser_ros.model_metadata import heading, load_metadata
from fusion_poser_ros.synth.settings import DEFAULT_PATH, load_settings
from fusion_poser_ros.synth.shards import load_shard

TAKES = ("dataset-1_walk_normal_001", "dataset-1_bow_childish_001")   # train, val


def _synth_config(tmp_path, heading_name: str):
    path = tmp_path / f"synth_{heading_name}.yaml"
    path.write_text(f"extends: {DEFAULT_PATH}\nheading: {heading_name}\n")
    return path


@pytest.fixture(scope="module")
def twist(data, tmp_path_factory):
    root = tmp_path_factory.mktemp("fp_twist")
    manifest, shards = make_bandai_shards(data, root, TAKES, _synth_config(root, "twist"))
    return manifest, shards, train_tiny(shards, root / "run")


def test_an_unknown_heading_is_refused_naming_the_key(tmp_path):
    path = _synth_config(tmp_path, "sideways")
    with pytest.raises(config.ConfigError, match=r"synth_sideways.yaml.*heading: 'sideways'"):
        load_settings(path)


def test_twist_shards_train_and_export_a_twist_model(data, twist, tmp_path):
    manifest, shards, ckpt = twist
    assert manifest["heading"] == "twist"
    # the shards' targets are the twist body frame's
    from fusion_poser_ros.mocap.sources import discover, load_take
    from fusion_poser_ros.synth import noise, sensors

    ref = next(r for r in discover(shards.parent / "bandai1") if r.take_id.endswith(TAKES[1]))
    settings = load_settings(_synth_config(tmp_path, "twist"))
    streams = sensors.synthesize(load_take(ref), settings, "realistic",
                                 noise.rng_for(0, ref.take_id))
    x, targets = bf.body_frame_features(streams, calibration_s=settings.calibration_s,
                                        heading="twist")
    arrays, _ = load_shard(shards / "val" / f"bandai1__{TAKES[1]}.npz")
    np.testing.assert_allclose(arrays["positions"], targets.positions[arrays["centre"]],
                               atol=1e-5)
    _, forward = bf.body_frame_features(streams, calibration_s=settings.calibration_s)
    assert np.abs(forward.positions[arrays["centre"]] - arrays["positions"]).max() > 1e-3
    assert T.load_checkpoint(ckpt)["heading"] == "twist"
    path = tmp_path / "twist.onnx"
    E.export(ckpt, path)
    assert heading(load_metadata(path)) == "twist"
    # rebuilt from the exported file, the networks keep it
    E.export(path, tmp_path / "again.onnx")
    assert heading(load_metadata(tmp_path / "again.onnx")) == "twist"


def test_members_of_two_headings_make_no_ensemble(data, twist, tmp_path):
    _, _, twist_ckpt = twist
    _, forward_shards = make_bandai_shards(data, tmp_path / "forward", TAKES,
                                           _synth_config(tmp_path, "forward"))
    forward_ckpt = train_tiny(forward_shards, tmp_path / "forward_run")
    assert T.load_checkpoint(forward_ckpt)["heading"] == bf.DEFAULT_HEADING
    with pytest.raises(ValueError, match="different headings"):
        E.export([twist_ckpt, forward_ckpt], tmp_path / "mixed.onnx")


def test_resuming_on_shards_of_another_heading_is_refused(twist, tmp_path):
    _, shards, ckpt = twist
    # the same folder resynthesised with the other definition (only its manifest read here)
    moved = tmp_path / "shards"
    shutil.copytree(shards, moved)
    run = tmp_path / "run"
    shutil.copytree(ckpt.parent, run)
    m = json.loads((moved / "manifest.json").read_text())
    m["heading"] = "forward"
    (moved / "manifest.json").write_text(json.dumps(m))
    from fusion_poser_ros.model import settings as S

    with pytest.raises(config.ConfigError, match="another heading"):
        T.run(S.DEFAULT_PATH, dict(TINY_NET, data_dir=str(moved), out_dir=str(run), epochs=2),
              resume=True, quiet=True)
