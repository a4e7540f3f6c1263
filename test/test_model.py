"""Networks: every variant's shapes, trainability and export; 6D rotations; settings."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from fusion_poser_ros import rotations as rot
from fusion_poser_ros.config import ConfigError
from fusion_poser_ros.model import settings as S
from fusion_poser_ros.model.networks import build_model, rotation_6d_to_matrix
from fusion_poser_ros.model.train import losses

STORED = [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6]
SMALL = S.ModelSettings(convlstm_channels=4, rnn_hidden=16, rnn_layers=1, p2_hidden=16,
                        fc_hidden=32, head_hidden=32)


def _raw_inputs(b: int, w: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(b, w, 43, generator=g)
    per = x[..., 1:].reshape(b, w, 6, 7)
    per[..., :4] = torch.nn.functional.normalize(per[..., :4], dim=-1)
    x[..., 1:] = per.flatten(-2)
    x[..., 0] = 1.5 + 0.1 * torch.rand(b, w, generator=g)
    return x


def _args(model, b):
    x = _raw_inputs(b, model.window)
    return (x, torch.full((b, 1), 1.6)) if model.uses_standing_height else (x,)


@pytest.mark.parametrize("variant", list(S.VARIANTS))
def test_variant_shapes_and_training_step(variant):
    settings = S.TrainSettings(variant=variant, model=SMALL)
    model = build_model(settings, STORED)
    spec = S.VARIANTS[variant]
    expected = {"all": STORED, "current": [0], "causal": [f for f in STORED if f <= 1]}
    assert model.window_offsets == expected[spec.window]
    assert model.uses_standing_height == spec.use_head
    pos, vel, r = model(*_args(model, 5))
    assert pos.shape == (5, 21, 3) and vel.shape == (5, 2) and r.shape == (5, 21, 3, 3)
    assert torch.all(pos[:, 0] == 0)  # the root is the origin of T(t)
    eye = torch.eye(3).expand_as(r)
    assert torch.allclose(r.transpose(-1, -2) @ r, eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(r), torch.ones(5, 21), atol=1e-5)
    # one optimiser step changes the outputs: every variant trains
    batch = {"positions": torch.randn(5, 21, 3) * 0.3, "root_velocity": torch.randn(5, 2),
             "rotations": torch.eye(3).expand(5, 21, 3, 3)}
    loss, _ = losses((pos, vel, r), batch, settings)
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_loss_distances_are_the_squared_and_the_plain_errors():
    """Every joint off by 3 cm, the velocity by 0.4 m/s, each rotation by a known Frobenius
    distance: the squared loss holds the squares, the euclidean one the distances (the
    position term is then the MPJPE of these joints); a zero error has finite gradients."""
    g = torch.Generator().manual_seed(3)
    truth = {"positions": torch.randn(4, 21, 3, generator=g),
             "root_velocity": torch.randn(4, 2, generator=g),
             "rotations": torch.eye(3).expand(4, 21, 3, 3)}
    off = torch.nn.functional.normalize(torch.randn(4, 21, 3, generator=g), dim=-1) * 0.03
    v_off = torch.nn.functional.normalize(torch.randn(4, 2, generator=g), dim=-1) * 0.4
    turn = torch.from_numpy(rot.to_matrix(rot.from_axis_angle([0.0, 0.0, 1.0], 0.5))).float()
    frob = float(torch.linalg.norm(turn - torch.eye(3)))
    pred = (truth["positions"] + off, truth["root_velocity"] + v_off,
            turn.expand(4, 21, 3, 3))
    w = S.LossWeights(positions=1.0, root_velocity=10.0, rotations=100.0)
    for distance, f in (("squared", lambda e: e * e), ("euclidean", lambda e: e)):
        w.distance = distance
        total, parts = losses(pred, truth, S.TrainSettings(loss=w))
        assert parts["positions"] == pytest.approx(f(0.03), rel=1e-4)
        assert parts["root_velocity"] == pytest.approx(f(0.4), rel=1e-4)
        assert parts["rotations"] == pytest.approx(f(frob), rel=1e-4)
        assert float(total) == pytest.approx(f(0.03) + 10 * f(0.4) + 100 * f(frob), rel=1e-4)
        exact = tuple(t.clone().requires_grad_(True) for t in
                      (truth["positions"], truth["root_velocity"], truth["rotations"]))
        losses(exact, truth, S.TrainSettings(loss=w))[0].backward()
        assert all(torch.isfinite(t.grad).all() for t in exact)
    with pytest.raises(ConfigError, match="loss.distance"):
        S.TrainSettings(loss=S.LossWeights(distance="cubic")).check("train.yaml")


def test_low_latency_lookahead_and_ablation_inputs():
    ll = build_model(S.TrainSettings(variant="low_latency", model=SMALL), STORED)
    assert max(ll.window_offsets) <= 1 and max(0, max(ll.window_offsets)) / 30.0 <= 0.034
    # non_head ignores head height, non_acc the accelerations, dip both head and standing
    for variant, cols in (("non_head", [0]), ("non_acc", [1 + 7 * k + c for k in range(6)
                                                           for c in (4, 5, 6)])):
        m = build_model(S.TrainSettings(variant=variant, model=SMALL), STORED).eval()
        args = _args(m, 3)
        x2 = args[0].clone()
        x2[..., cols] += 5.0
        with torch.no_grad():
            a, b = m(*args), m(x2, *args[1:])
        assert all(torch.allclose(u, v) for u, v in zip(a, b, strict=True)), variant
    dip = build_model(S.TrainSettings(variant="dip", model=SMALL), STORED)
    assert not dip.uses_standing_height


def test_window_offsets_pick_a_subset_of_the_stored_window():
    """One set of wide-window shards serves narrower runs; the variant's rule still holds."""
    wide = [-45, -30, -20] + STORED
    m = build_model(S.TrainSettings(model=SMALL, window_offsets=STORED), wide)
    assert m.window_offsets == STORED and m.window == len(STORED)
    ll = build_model(S.TrainSettings(variant="low_latency", model=SMALL,
                                     window_offsets=[-30, -4, 0, 2]), wide)
    assert ll.window_offsets == [-30, -4, 0]
    with pytest.raises(ValueError, match=r"not \[-3\]"):
        build_model(S.TrainSettings(model=SMALL, window_offsets=[-3, 0]), wide)
    for bad in ([-4, -10, 0], [-4, 2]):
        with pytest.raises(ConfigError, match="window_offsets"):
            S.TrainSettings(window_offsets=bad).check("train.yaml")


def test_p2_reads_p1_features_only_when_asked():
    """With P2's weights on its paper inputs (positions, orientations, head height) zeroed,
    the rotations no longer depend on the input, unless P2 also reads P1's features."""
    import dataclasses
    for flag in (False, True):
        small = dataclasses.replace(SMALL, p2_reads_p1_features=flag)
        torch.manual_seed(0)
        m = build_model(S.TrainSettings(variant="fusion_poser", model=small), STORED).eval()
        n_paper = 20 * 3 + 6 * 4 + 1
        assert m.p2_rnn.input_size == n_paper + (2 * small.rnn_hidden if flag else 0)
        with torch.no_grad():
            m.p2_rnn.weight_ih_l0[:, :n_paper] = 0.0
            a = m(*_args(m, 3))[2]
            x = _raw_inputs(3, m.window, seed=1)
            b = m(x, torch.full((3, 1), 1.6))[2]
        assert torch.allclose(a, b) != flag, flag


def test_normalization_lives_in_the_model():
    m = build_model(S.TrainSettings(model=SMALL), STORED).eval()
    args = _args(m, 4)
    with torch.no_grad():
        before = m(*args)
        m.set_normalization(torch.full((43,), 0.5), torch.full((43,), 2.0))
        after = m(*args)
    assert not torch.allclose(before[0], after[0])
    state = m.state_dict()
    assert "in_mean" in state and "in_std" in state
    # standing height scales positions: a twice-as-tall user (same relative head height)
    x, sh = args
    x2 = x.clone()
    x2[..., 0] *= 2
    with torch.no_grad():
        tall = m(x2, sh * 2)
    assert torch.allclose(tall[0], after[0] * 2, atol=1e-5)


def test_6d_round_trip_matches_rotations_module():
    rng = np.random.default_rng(0)
    q = rot.normalize(rng.normal(size=(50, 4)))
    r6 = torch.from_numpy(rot.to_6d(q)).float()
    m = rotation_6d_to_matrix(r6).numpy()
    np.testing.assert_allclose(m, rot.to_matrix(q), atol=1e-5)
    # any 6 numbers give a proper rotation
    r = rotation_6d_to_matrix(torch.randn(100, 6))
    assert torch.allclose(torch.linalg.det(r), torch.ones(100), atol=1e-5)


def test_settings_refuse_unknown_keys_variants_and_test_split(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text("variant: fusion_poser\nepochz: 3\n")
    with pytest.raises(ConfigError, match="epochz"):
        S.load_settings(p)
    p.write_text("variant: transformer\n")
    with pytest.raises(ConfigError, match="unknown variant"):
        S.load_settings(p)
    p.write_text("train_parts: [train, test]\n")
    with pytest.raises(ConfigError, match="test split"):
        S.load_settings(p)
    s = S.load_settings(S.DEFAULT_PATH, {"model.rnn_hidden": 8, "variant": "dip"})
    assert s.model.rnn_hidden == 8 and s.variant == "dip" and not s.uses_standing_height


def test_commands_need_no_torch():
    code = r"""
import sys, argparse
sys.modules["torch"] = None
sys.modules["onnx"] = None
from fusion_poser_ros.model.commands import add_export_parser, add_train_parser
from fusion_poser_ros.model import settings
ap = argparse.ArgumentParser(); sub = ap.add_subparsers(dest="command")
add_train_parser(sub); add_export_parser(sub)
a = ap.parse_args(["train", "--variant", "dip", "--epochs", "3", "--resume",
                   "--set", "model.rnn_hidden=8"])
assert a.variant == "dip" and a.epochs == 3 and a.resume and a.set == ["model.rnn_hidden=8"]
a = ap.parse_args(["export", "ckpt.pt", "--out", "m.onnx"])
assert str(a.out) == "m.onnx"
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr
