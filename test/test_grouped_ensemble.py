"""The grouped ensemble (model/grouped_ensemble.py) is the ensemble: for every variant it
groups, its outputs equal ``export.Ensemble``'s of the same members, in PyTorch and once
exported through ONNX Runtime, with fewer graph operations; others are refused by name."""

import numpy as np
import pytest
import torch
from test_model import SMALL, STORED, _args

from fusion_poser_ros.model import export as E
from fusion_poser_ros.model import settings as S
from fusion_poser_ros.model.grouped_ensemble import GroupedEnsemble, groupable
from fusion_poser_ros.model.networks import build_model


def _members(variant: str, n: int, **model) -> list:
    """n members of one variant, each with its own weights and input normalisation."""
    out = []
    for k in range(n):
        torch.manual_seed(10 + k)
        settings = S.TrainSettings(variant=variant, model=S.ModelSettings(
            **dict(vars(SMALL), **model)))
        m = build_model(settings, STORED)
        g = torch.Generator().manual_seed(20 + k)
        m.set_normalization(0.3 * torch.randn(43, generator=g),
                            0.5 + torch.rand(43, generator=g))
        out.append(m.eval())
    return out


@pytest.mark.parametrize("variant, extra", [
    ("fusion_poser", {}), ("low_latency", {}), ("non_head", {}), ("non_acc", {}),
    ("only_current", {}), ("fusion_poser", {"p2_reads_p1_features": True, "rnn_layers": 2})])
def test_grouped_is_the_ensemble(variant, extra):
    members = _members(variant, 3, **extra)
    args = _args(members[0], 7)
    with torch.no_grad():
        want = E.Ensemble(members)(*args)
        got = GroupedEnsemble(members)(*args)
        one = [m(*args)[0] for m in members]
    assert not torch.allclose(one[0], one[1], atol=1e-3)       # the members differ
    for w, g in zip(want, got, strict=True):
        torch.testing.assert_close(g, w, atol=2e-6, rtol=1e-5)


def test_exported_grouped_ensemble_matches_and_is_smaller():
    import onnx

    members = _members("fusion_poser", 3)
    args = _args(members[0], 4)
    with torch.no_grad():
        want = E.Ensemble(members)(*args)
    grouped, plain = (E.to_onnx_bytes(GroupedEnsemble(members)),
                      E.to_onnx_bytes(E.Ensemble(members)))
    got = E.onnx_session(grouped).run(list(E.OUTPUT_NAMES), {
        "inputs": args[0].numpy(), "standing_height": args[1].numpy()})
    for w, g in zip(want, got, strict=True):
        np.testing.assert_allclose(g, w.numpy(), atol=1e-5)
    nodes = [len(onnx.load_model_from_string(b).graph.node) for b in (grouped, plain)]
    assert nodes[0] < 0.6 * nodes[1], nodes


def test_what_cannot_be_grouped_is_named():
    assert "dip" in groupable(_members("dip", 2))
    assert "differ" in groupable(_members("fusion_poser", 1) + _members("low_latency", 1))
    with pytest.raises(ValueError, match="cannot group"):
        GroupedEnsemble(_members("birnn", 2))


def test_half_storage_rounds_what_the_plain_file_rounds():
    """float16 storage (export --half) of the grouped graph keeps float32 every stacked
    tensor of which one member is small (its biases), as a plain file keeps each member's:
    the two files compute the same to float32 precision."""
    import onnx

    members = _members("fusion_poser", 3, head_hidden=128)     # 384 stacked bias values
    grouped = GroupedEnsemble(members)
    files = []
    for model, keep in ((E.Ensemble(members), frozenset()),
                        (grouped, grouped.small_per_member(E.HALF_MIN_ELEMENTS))):
        proto = onnx.load_model_from_string(E.to_onnx_bytes(model))
        assert E.store_half(proto, keep) > 0
        files.append(proto.SerializeToString())
    assert "model.p1_head.1" in grouped.small_per_member(E.HALF_MIN_ELEMENTS)
    args = _args(members[0], 16)
    feeds = {"inputs": args[0].numpy(), "standing_height": args[1].numpy()}
    plain, got = (E.onnx_session(f).run(None, feeds) for f in files)
    for p, g in zip(plain, got, strict=True):
        np.testing.assert_allclose(g, p, atol=2e-5)
