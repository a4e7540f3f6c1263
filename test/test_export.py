"""Export: ONNX I/O contract, metadata (read without torch), parity with PyTorch."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import TINY_NET, make_bandai_shards, train_tiny

from fusion_poser_ros import bodyframe, skeleton
from fusion_poser_ros.model import data as D
from fusion_poser_ros.model import export as E
from fusion_poser_ros.model import settings as S
from fusion_poser_ros.model import train as T
from fusion_poser_ros.model.networks import build_model
from fusion_poser_ros.model_metadata import MetadataError, load_metadata, needs_standing_height

TAKES = ("dataset-1_walk_normal_001", "dataset-1_bow_childish_001")   # train, val
TINY = TINY_NET
TOL = 1e-4


@pytest.fixture(scope="module")
def shards(data, tmp_path_factory):
    return make_bandai_shards(data, tmp_path_factory.mktemp("fp_export"), TAKES)[1]


@pytest.fixture(scope="module")
def trained(shards, tmp_path_factory):
    return train_tiny(shards, tmp_path_factory.mktemp("fp_export_run"))


def test_export_contract_metadata_and_parity(trained, shards, tmp_path):
    path = tmp_path / "model.onnx"
    meta = E.export(trained, path)
    sess = E.onnx_session(path)
    ins = {i.name: i.shape for i in sess.get_inputs()}
    outs = {o.name: o.shape for o in sess.get_outputs()}
    w = len(meta["window_offsets"])
    assert ins == {"inputs": ["batch", w, 43], "standing_height": ["batch", 1]}
    assert outs == {"positions": ["batch", 21, 3], "root_velocity": ["batch", 2],
                    "rotations": ["batch", 21, 3, 3]}

    got = load_metadata(path)
    assert got == json.loads(json.dumps(meta))
    assert got["window_offsets"] == [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6]
    assert got["rate_hz"] == 30.0 and got["lookahead_s"] == pytest.approx(0.2)
    assert got["feature_names"] == list(bodyframe.INPUT_NAMES)
    assert got["joints"] == list(skeleton.JOINTS) and got["sites"] == list(skeleton.SENSOR_SITES)
    assert got["variant"] == "fusion_poser" and needs_standing_height(got)
    assert got["training"]["config"]["model"]["rnn_hidden"] == 32
    assert got["data"]["takes"] == 1 and list(got["data"]["sources"]) == ["bandai1"]
    assert "CC BY-NC" in got["data"]["licences"]["bandai1"]

    # ONNX Runtime against PyTorch on real windows, one at a time and batched
    model, _ = T.model_from_checkpoint(trained)
    ws = D.load_windows(shards, ["val"], model.window_offsets, "validation")
    for n in (1, 37):
        diff = E.parity(model, path, ws.inputs[:n].numpy(), ws.standing_height[:n].numpy())
        assert max(diff.values()) <= TOL, diff


def test_half_storage_halves_the_file_and_keeps_the_outputs(trained, shards, tmp_path):
    """--half: the large weights stored as float16 behind Casts; ONNX Runtime computes in
    float32, so outputs move only by the weights' rounding (the shipped ensembles: no test
    figure moved at 0.1 mm / 0.1 deg, docs/results.md)."""
    full, half = tmp_path / "full.onnx", tmp_path / "half.onnx"
    E.export(trained, full)
    meta = E.export(trained, half, half=True)
    # the weights halve; the metadata (the training config, ~1/10 of this tiny model) not
    m = len(json.dumps(load_metadata(full)))
    assert half.stat().st_size - m < 0.6 * (full.stat().st_size - m)
    assert load_metadata(half)["weights_storage"] == E.HALF_NOTE == meta["weights_storage"]
    assert "weights_storage" not in load_metadata(full)
    model, _ = T.model_from_checkpoint(trained)
    ws = D.load_windows(shards, ["val"], model.window_offsets, "validation")
    x, h = ws.inputs[:64].numpy(), ws.standing_height[:64].numpy()
    a = E.onnx_session(full).run(None, {"inputs": x, "standing_height": h.reshape(-1, 1)})
    b = E.onnx_session(half).run(None, {"inputs": x, "standing_height": h.reshape(-1, 1)})
    assert abs(a[0] - b[0]).max() < 2e-3                # positions, m
    assert abs(a[2] - b[2]).max() < 2e-2                # rotation matrix entries
    assert abs(a[0] - b[0]).max() > 0                   # the weights really were rounded


def test_metadata_reads_without_torch_or_onnx(trained, tmp_path):
    path = tmp_path / "m.onnx"
    E.export(trained, path)
    code = f"""
import sys
sys.modules["torch"] = None
sys.modules["onnx"] = None
from fusion_poser_ros.model_metadata import load_metadata
m = load_metadata({str(path)!r})
print(m["variant"], m["window_offsets"][-1], sorted(m["inputs"]))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[:2] == ["fusion_poser", "6"]
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\xff\xff\xff garbage")
    with pytest.raises(MetadataError, match="bad.onnx"):
        load_metadata(bad)
    with pytest.raises(ValueError, match="bad.onnx: cannot rebuild its networks: not an ONNX"):
        E.export(bad, tmp_path / "x.onnx")
    (tmp_path / "bad.pt").write_bytes(b"\xff\xff\xff garbage")
    with pytest.raises(ValueError, match="bad.pt: not a readable checkpoint"):
        E.export(tmp_path / "bad.pt", tmp_path / "x.onnx")


@pytest.mark.parametrize("variant", ["fc", "conv_rnn", "birnn", "only_current", "non_head",
                                     "non_acc", "dip", "low_latency",
                                     "fusion_poser+p2_reads_p1_features"])
def test_every_variant_exports_with_parity(variant, shards):
    variant, _, flag = variant.partition("+")
    small = S.ModelSettings(convlstm_channels=4, rnn_hidden=16, rnn_layers=2, p2_hidden=16,
                            fc_hidden=32, head_hidden=32, p2_reads_p1_features=bool(flag))
    settings = S.TrainSettings(variant=variant, model=small)
    torch.manual_seed(0)
    model = build_model(settings, [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6]).eval()
    ws = D.load_windows(shards, ["train"], model.window_offsets, "training")
    model.set_normalization(*D.normalization(model.features, ws))
    blob = E.to_onnx_bytes(model)
    sess = E.onnx_session(blob)
    names = [i.name for i in sess.get_inputs()]
    assert names == (["inputs", "standing_height"] if model.uses_standing_height
                     else ["inputs"])
    assert sess.get_inputs()[0].shape == ["batch", model.window, 43]
    diff = E.parity(model, blob, ws.inputs[:16].numpy(), ws.standing_height[:16].numpy())
    assert max(diff.values()) <= TOL, diff


def test_an_ensemble_is_the_mean_of_its_members(trained, shards, tmp_path):
    """Two checkpoints -> one ONNX model: positions and velocities their mean, rotations
    the mean put back on SO(3); each member named in the metadata."""
    import numpy as np

    second = tmp_path / "run2"
    T.run(S.DEFAULT_PATH, dict(TINY, data_dir=str(shards), out_dir=str(second), epochs=1,
                               seed=1), quiet=True)
    path = tmp_path / "ensemble.onnx"
    meta = E.export([trained, second / "last.pt"], path)
    assert [m["seed"] for m in meta["ensemble"]] == [0, 1]
    assert load_metadata(path)["ensemble"][1]["checkpoint"] == "run2/last.pt"
    import onnx

    # written grouped: the members' ConvLSTMs are one grouped convolution
    groups = {a.i for n in onnx.load(str(path)).graph.node if n.op_type == "Conv"
              for a in n.attribute if a.name == "group"}
    assert groups == {2}
    a, _ = T.model_from_checkpoint(trained)
    b, _ = T.model_from_checkpoint(second / "last.pt")
    ws = D.load_windows(shards, ["val"], a.window_offsets, "validation")
    x, h = ws.inputs[:16], ws.standing_height[:16]
    got = E.onnx_session(path).run(list(E.OUTPUT_NAMES), {
        "inputs": x.numpy(), "standing_height": h.numpy().reshape(-1, 1)})
    with torch.no_grad():
        pa, va, ra = a.eval()(x, h.reshape(-1, 1))
        pb, vb, rb = b.eval()(x, h.reshape(-1, 1))
    assert not torch.allclose(pa, pb, atol=1e-3)            # two different networks
    np.testing.assert_allclose(got[0], ((pa + pb) / 2).numpy(), atol=TOL)
    np.testing.assert_allclose(got[1], ((va + vb) / 2).numpy(), atol=TOL)
    r = got[2]
    np.testing.assert_allclose(np.einsum("...ji,...jk->...ik", r, r),
                               np.broadcast_to(np.eye(3), r.shape), atol=1e-5)
    # the first column is the direction of the mean's first column (Gram-Schmidt)
    mean0 = ((ra + rb) / 2)[..., :, 0].numpy()
    np.testing.assert_allclose(r[..., :, 0], mean0 / np.linalg.norm(mean0, axis=-1,
                                                                   keepdims=True), atol=1e-5)


def test_an_exported_ensemble_gives_back_its_networks_and_grows(trained, shards, tmp_path):
    """Checkpoints -> ONNX -> the same networks (float16 storage: the weights' rounding
    only); exporting that file with a third checkpoint writes the ensemble of all three."""
    import onnx

    from fusion_poser_ros.model.onnx_members import members_from_onnx

    runs = []
    for seed in (1, 2):
        out = tmp_path / f"run{seed}"
        T.run(S.DEFAULT_PATH, dict(TINY, data_dir=str(shards), out_dir=str(out), epochs=1,
                                   seed=seed), quiet=True)
        runs.append(out / "last.pt")
    nets = [T.model_from_checkpoint(p)[0] for p in (trained, runs[0], runs[1])]
    for half in (False, True):
        path = tmp_path / f"two_{half}.onnx"
        E.export([trained, runs[0]], path, half=half)
        back, meta = members_from_onnx(path)
        assert len(back) == 2 and [e["seed"] for e in meta["ensemble"]] == [0, 1]
        for b, n in zip(back, nets, strict=False):
            for (k, v), w in zip(b.state_dict().items(), n.state_dict().values(),
                                 strict=True):
                torch.testing.assert_close(v, w, atol=0 if not half else 2e-3,
                                           rtol=0 if not half else 1e-3, msg=k)
    grown = tmp_path / "three.onnx"
    meta = E.export([tmp_path / "two_False.onnx", runs[1]], grown)
    assert [e["seed"] for e in meta["ensemble"]] == [0, 1, 2]
    assert meta["ensemble"][2]["checkpoint"] == "run2/last.pt"
    args = E.example_inputs(nets[0], batch=3)
    got = E.onnx_session(grown).run(None, {"inputs": args[0].numpy(),
                                           "standing_height": args[1].numpy()})
    with torch.no_grad():
        want = E.Ensemble(nets)(*args)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w.numpy(), atol=TOL)
    # One member on its own (`export --members`): that network alone, named.
    alone = tmp_path / "member1.onnx"
    meta = E.export(grown, alone, members=[1])
    assert "ensemble" not in meta and meta["member_of"]["seed"] == 1
    got = E.onnx_session(alone).run(None, {"inputs": args[0].numpy(),
                                           "standing_height": args[1].numpy()})
    with torch.no_grad():
        want = nets[1](*args)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w.numpy(), atol=TOL)
    with pytest.raises(ValueError, match=r"members \[3\]: the sources hold 3"):
        E.export(grown, tmp_path / "none.onnx", members=[3])
    # A graph that computes something else than its weights say is refused, by name.
    proto = onnx.load(str(grown))
    next(n for n in proto.graph.node if n.op_type == "Sigmoid").op_type = "Tanh"
    onnx.save(proto, str(tmp_path / "edited.onnx"))
    with pytest.raises(ValueError, match="edited.onnx: the rebuilt networks differ"):
        members_from_onnx(tmp_path / "edited.onnx")


def test_the_shipped_low_latency_ensemble_rebuilds():
    from fusion_poser_ros.model.onnx_members import members_from_onnx
    from fusion_poser_ros.paths import REPO_ROOT

    members, meta = members_from_onnx(REPO_ROOT / "models" / "fusion_poser_low_latency.onnx")
    assert len(members) == len(meta["ensemble"]) == 3          # parity checked inside


def test_int8_lstms_keep_the_outputs_and_are_refused_as_a_source(trained, shards, tmp_path):
    """--int8: every LSTM becomes ONNX Runtime's DynamicQuantizeLSTM (int8 weights); on
    real windows the outputs stay near the float model's, and the file says so. Its
    networks cannot be rebuilt exactly, so using it as an export source is refused."""
    from fusion_poser_ros.model.int8_lstm import INT8_NOTE, QUANTIZED_OP
    from fusion_poser_ros.model.onnx_members import members_from_onnx

    full, small = tmp_path / "full.onnx", tmp_path / "int8.onnx"
    E.export(trained, full)
    meta = E.export(trained, small, int8=True, half=True)
    assert meta["weights_storage"].startswith(INT8_NOTE) and "float16" in meta["weights_storage"]
    import onnx
    ops = [n.op_type for n in onnx.load(str(small)).graph.node]
    assert QUANTIZED_OP in ops and "LSTM" not in ops
    # (How near the outputs stay is the shipped ensemble's test below: this network has
    # hardly trained, and int8 rounding of its near-random weights moves its joints by
    # cm, where a trained member's move by ~1-2 mm.)
    model, _ = T.model_from_checkpoint(trained)
    ws = D.load_windows(shards, ["val"], model.window_offsets, "validation")
    feeds = {"inputs": ws.inputs[:64].numpy(),
             "standing_height": ws.standing_height[:64].numpy().reshape(-1, 1)}
    a = E.onnx_session(full).run(None, feeds)
    b = E.onnx_session(small).run(None, feeds)
    err = np.linalg.norm(a[0] - b[0], axis=-1)
    assert np.isfinite(b[0]).all() and 0 < err.mean() < 0.2
    with pytest.raises(ValueError, match="int8.onnx"):
        members_from_onnx(small)


def test_the_shipped_live_model_is_the_low_latency_ensemble_in_int8(shards):
    """models/fusion_poser_low_latency_int8.onnx (the live default) is the shipped
    low-latency ensemble with int8 LSTMs: on real windows its joints are within a few mm
    of the float16-stored file's, its rotations ~2 deg (validation and test: the same
    figures to 0.2 mm and 0.1 deg per lab)."""
    from fusion_poser_ros.model.int8_lstm import INT8_NOTE
    from fusion_poser_ros.paths import REPO_ROOT
    from fusion_poser_ros.runtime.settings import load_estimator_settings

    live = load_estimator_settings(REPO_ROOT / "config" / "estimator_low_latency.yaml")
    small = REPO_ROOT / "models" / "fusion_poser_low_latency_int8.onnx"
    full = REPO_ROOT / "models" / "fusion_poser_low_latency.onnx"
    assert live.model_path().resolve() == small.resolve()
    ms, mf = load_metadata(small), load_metadata(full)
    assert ms["weights_storage"].startswith(INT8_NOTE)
    assert [e["checkpoint"] for e in ms["ensemble"]] == [e["checkpoint"] for e in mf["ensemble"]]
    assert ms["window_offsets"] == mf["window_offsets"]
    ws = D.load_windows(shards, ["train", "val"], mf["window_offsets"], "windows")
    pick = np.linspace(0, len(ws.inputs) - 1, 200).astype(int)
    feeds = {"inputs": ws.inputs[pick].numpy(),
             "standing_height": ws.standing_height[pick].numpy().reshape(-1, 1)}
    a = E.onnx_session(full).run(None, feeds)
    b = E.onnx_session(small).run(None, feeds)
    err = np.linalg.norm(a[0] - b[0], axis=-1)              # m, (200, 21)
    assert 0 < np.median(err) < 0.003 and err.max() < 0.03, (np.median(err), err.max())
    turn = np.arccos(np.clip((np.einsum("...ij,...ij->...", a[2], b[2]) - 1) / 2, -1, 1))
    assert np.degrees(np.median(turn)) < 3.0, np.degrees(np.median(turn))   # ~1.8 deg
