"""The body input (``model.body_input``): a body's proportions as the network reads them,
from the shards through training and export to the estimator."""

import numpy as np
import pytest
import torch
from conftest import make_bandai_shards, train_tiny

from fusion_poser_ros import body_model, body_proportions, skeleton
from fusion_poser_ros.model import data as D
from fusion_poser_ros.model import export as E
from fusion_poser_ros.model import settings as S
from fusion_poser_ros.model import train as T
from fusion_poser_ros.model.onnx_members import members_from_onnx
from fusion_poser_ros.model_metadata import needs_body
from fusion_poser_ros.synth.body_shape import joint_scales
from fusion_poser_ros.synth.shards import load_shard

TAKES = ("dataset-1_walk_normal_001", "dataset-1_bow_childish_001")   # train, val


def _mirrored(off: np.ndarray) -> np.ndarray:
    """The bones of the mirror image: left and right swapped, sideways reflected."""
    swap = [skeleton.JOINT_INDEX[j.replace("Left", "#").replace("Right", "Left")
                                 .replace("#", "Right")] for j in skeleton.JOINTS]
    return off[swap] * np.array([1.0, -1.0, 1.0])


def test_the_descriptor_is_proportions_only():
    off = body_model.DEFAULT_BONE_OFFSETS
    d = body_proportions.descriptor(off)
    assert d.shape == (body_proportions.NUM_FEATURES,) == (len(body_proportions.FEATURE_NAMES),)
    np.testing.assert_array_equal(d, body_proportions.DEFAULT)
    # a larger body of the same proportions, and its mirror image, read the same
    np.testing.assert_allclose(body_proportions.descriptor(off * 1.17), d, atol=1e-6)
    np.testing.assert_allclose(body_proportions.descriptor(_mirrored(off)), d, atol=1e-7)
    # longer legs: the legs' bones are a larger share of the body, the rest a smaller one
    legs = off * joint_scales({"legs": 1.15})[:, None]
    longer = body_proportions.descriptor(legs)
    shank = body_proportions.FEATURE_NAMES.index("Foot.z")       # knee -> ankle, downwards
    spine = body_proportions.FEATURE_NAMES.index("Spine.z")
    assert longer[shank] < d[shank] < 0 and 0 < longer[spine] < d[spine]
    with pytest.raises(ValueError, match="finite"):
        body_proportions.descriptor(np.full((21, 3), np.nan))
    with pytest.raises(ValueError, match="not a body"):
        body_proportions.descriptor(np.zeros((21, 3)))


@pytest.fixture(scope="module")
def shards(data, tmp_path_factory):
    return make_bandai_shards(data, tmp_path_factory.mktemp("fp_body"), TAKES)[1]


@pytest.fixture(scope="module")
def trained(shards, tmp_path_factory):
    return train_tiny(shards, tmp_path_factory.mktemp("fp_body_run"), {"model.body_input": True})


def test_shards_carry_the_bones_and_windows_their_descriptor(data, shards):
    from fusion_poser_ros.mocap.sources import discover, load_take

    ref = next(r for r in discover(data / "bandai1")
               if r.take_id.endswith("walk_normal_001"))
    arrays, _ = load_shard(shards / "train" / "bandai1__dataset-1_walk_normal_001.npz")
    np.testing.assert_allclose(arrays["bone_offsets"], load_take(ref).offsets, atol=1e-6)
    ws = D.load_windows(shards, ["train"], [0], "training")
    assert ws.body is not None and ws.body.shape == (len(ws), body_proportions.NUM_FEATURES)
    np.testing.assert_allclose(ws.body[0].numpy(),
                               body_proportions.descriptor(arrays["bone_offsets"]), atol=1e-6)
    assert D.load_windows(shards, ["train"], [0], "training").batch(
        torch.arange(3))["body"].shape == (3, body_proportions.NUM_FEATURES)


def test_default_body_augmentation_shows_the_default_skeleton(shards):
    settings = S.load_settings(S.DEFAULT_PATH, {"model.body_input": True, "model.rnn_hidden": 8,
                                                "augment.default_body": 1.0})
    model = T.build_model(settings, [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6])
    ws = D.load_windows(shards, ["train"], model.window_offsets, "training")
    b = T._augment(ws.batch(torch.arange(32)), settings, torch.Generator().manual_seed(0), model)
    assert torch.equal(b["body"], D.DEFAULT_BODY.expand(32, -1))
    settings.augment.default_body = 0.0
    b = T._augment(ws.batch(torch.arange(32)), settings, torch.Generator().manual_seed(0), model)
    assert torch.equal(b["body"], ws.body[:32])


def test_body_input_needs_a_recurrent_variant_with_the_standing_height():
    from fusion_poser_ros.config import ConfigError

    for variant in ("fc", "non_head"):
        with pytest.raises(ConfigError, match="body_input"):
            S.load_settings(S.DEFAULT_PATH, {"model.body_input": True, "variant": variant})


def test_exported_body_model_reads_the_body(trained, shards, tmp_path):
    path = tmp_path / "body.onnx"
    meta = E.export(trained, path)
    assert needs_body(meta) and meta["body_features"] == list(body_proportions.FEATURE_NAMES)
    sess = E.onnx_session(path)
    assert [(i.name, i.shape) for i in sess.get_inputs()][2] == (
        "body", ["batch", body_proportions.NUM_FEATURES])
    model, _ = T.model_from_checkpoint(trained)
    ws = D.load_windows(shards, ["val"], model.window_offsets, "validation")
    x, h = ws.inputs[:8].numpy(), ws.standing_height[:8].numpy()
    diff = E.parity(model, path, x, h, ws.body[:8].numpy())
    assert max(diff.values()) <= 1e-4, diff
    # another body, the same sensors: another pose
    legs = body_model.DEFAULT_BONE_OFFSETS * joint_scales({"legs": 1.2, "arms": 0.85})[:, None]
    feeds = {"inputs": x, "standing_height": h.reshape(-1, 1)}
    a = sess.run(["positions"], dict(feeds, body=np.tile(body_proportions.DEFAULT, (8, 1))))[0]
    b = sess.run(["positions"], dict(feeds, body=np.tile(
        body_proportions.descriptor(legs), (8, 1))))[0]
    assert np.abs(a - b).max() > 1e-4
    # an exported body model is a source of an export again (its networks rebuilt)
    members, _ = members_from_onnx(path)
    assert members[0].uses_body
    ens = tmp_path / "ens.onnx"
    E.export([path, trained], ens)
    assert needs_body(E.model_metadata.load_metadata(ens))


def test_the_estimator_gives_a_body_model_the_users_bones(trained, tmp_path):
    from fusion_poser_ros.runtime.estimator import Estimator

    path = tmp_path / "body.onnx"
    E.export(trained, path)
    plain = Estimator(None, model=path)
    np.testing.assert_array_equal(plain._model._body_feed[0], body_proportions.DEFAULT)
    bones = body_model.DEFAULT_BONE_OFFSETS * joint_scales({"legs": 1.12})[:, None]
    est = Estimator(None, model=path, bones=bones)
    np.testing.assert_allclose(est._model._body_feed[0], body_proportions.descriptor(bones))
    with pytest.raises(ValueError, match="bones .*not a body"):
        Estimator(None, model=path, bones=np.zeros((21, 3)))


def test_a_body_model_without_its_default_body_is_refused_naming_it(trained, tmp_path):
    import json

    import onnx

    from fusion_poser_ros.model_metadata import METADATA_KEY
    from fusion_poser_ros.runtime.estimator import Estimator
    from fusion_poser_ros.runtime.model_session import ModelMismatchError

    path = tmp_path / "body.onnx"
    E.export(trained, path)
    proto = onnx.load(str(path))
    entry = next(p for p in proto.metadata_props if p.key == METADATA_KEY)
    meta = json.loads(entry.value)
    meta["body_default"] = [1.0, float("nan")]
    entry.value = json.dumps(meta)
    bad = tmp_path / "bad_body.onnx"
    onnx.save(proto, str(bad))
    with pytest.raises(ModelMismatchError, match="bad_body.onnx.*body_default: expected 32"):
        Estimator(None, model=bad)
