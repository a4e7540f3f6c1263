"""Training on real shards: loss falls, checkpoints reload and resume exactly, split
hygiene, mirroring, and two DistributedDataParallel processes under torchrun."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import make_bandai_shards

from fusion_poser_ros import rotations as rot
from fusion_poser_ros import skeleton
from fusion_poser_ros.config import ConfigError
from fusion_poser_ros.model import data as D
from fusion_poser_ros.model import train as T
from fusion_poser_ros.model.settings import DEFAULT_PATH, from_plain

# Bandai-1: two training takes (style normal), one validation (childish), one test (old).
TAKES = {"dataset-1_walk_normal_001": "train", "dataset-1_bow_normal_001": "train",
         "dataset-1_bow_childish_001": "val", "dataset-1_bow_old_001": "test"}
TINY = {"model.convlstm_channels": 8, "model.rnn_hidden": 32, "model.rnn_layers": 1,
        "model.p2_hidden": 24, "model.head_hidden": 64, "batch_size": 64, "lr": 3e-3,
        "warmup_steps": 5, "threads": 1}


@pytest.fixture(scope="module")
def shards(data, tmp_path_factory):
    m, out = make_bandai_shards(data, tmp_path_factory.mktemp("fp_train"), TAKES)
    assert m["failures"] == [] and {t["part"] for t in m["takes"]} == {"train", "val", "test"}
    return out


def _config(tmp_path, shards, **extra) -> tuple:
    over = dict(TINY, data_dir=str(shards), out_dir=str(tmp_path / "run"))
    over.update(extra)
    return DEFAULT_PATH, over


def test_tiny_training_loss_falls_and_best_reloads(shards, tmp_path):
    cfg, over = _config(tmp_path, shards, epochs=6)
    s = T.run(cfg, over, quiet=True)
    losses = [v for _, v in s["step_losses"]]
    n_train = sum(1 for p in TAKES.values() if p == "train")
    assert s["history"][0]["val"]["windows"] > 50 and len(losses) >= 6 * n_train
    first, last = np.mean(losses[:3]), np.mean(losses[-3:])
    assert last < 0.5 * first, (first, last)
    assert s["history"][-1]["val"]["mpjpe_mm"] < s["history"][0]["val"]["mpjpe_mm"]
    assert s["train_windows_per_s"] > 0
    # best.pt rebuilds the same network: its validation MPJPE is the recorded best
    model, ckpt = T.model_from_checkpoint(s["best"])
    assert ckpt["window_offsets"] == model.window_offsets and ckpt["feature_names"][0] == \
        "head_height" and ckpt["config"]["variant"] == "fusion_poser"
    assert ckpt["data"]["train"]["takes"] == n_train
    val = D.load_windows(shards, ["val"], model.window_offsets, "validation")
    settings = from_plain(ckpt["config"])
    again = T.validate(model, val, settings, T.World())
    assert again["mpjpe_mm"] == pytest.approx(s["best_val"]["mpjpe_mm"], rel=1e-5)
    # normalisation comes from the training windows only
    train = D.load_windows(shards, ["train"], model.window_offsets, "training")
    mean, _ = D.normalization(model.features, train)
    np.testing.assert_allclose(ckpt["normalization"]["mean"], mean.numpy(), rtol=1e-5)


def test_interrupt_and_resume_continue_exactly(shards, tmp_path):
    cfg, over = _config(tmp_path / "a", shards, epochs=2)
    full = T.run(cfg, over, quiet=True)
    steps_per_epoch = full["global_step"] // 2
    reference = dict(full["step_losses"])

    for stop_at in (steps_per_epoch + 1, steps_per_epoch):  # mid-epoch, end of epoch 1
        cfg, over = _config(tmp_path / f"b{stop_at}", shards, epochs=2)

        def ctrl_c(step, loss, stop_at=stop_at):
            if step == stop_at:
                signal.raise_signal(signal.SIGINT)

        with pytest.raises(KeyboardInterrupt):
            T.run(cfg, over, step_callback=ctrl_c, quiet=True)
        ckpt = T.load_checkpoint(tmp_path / f"b{stop_at}" / "run" / "last.pt")
        assert ckpt["global_step"] == stop_at and not ckpt["complete"]
        assert ckpt["epoch"] == (stop_at - 1) // steps_per_epoch
        resumed = T.run(cfg, over, resume=True, quiet=True)
        got = dict(resumed["step_losses"])
        assert min(got) == stop_at + 1 and max(got) == full["global_step"]
        for step, loss in got.items():   # identical seed -> identical losses
            assert loss == pytest.approx(reference[step], rel=1e-5, abs=1e-7), step
        assert [h["epoch"] for h in resumed["history"]] == [1, 2]
    # a finished run has nothing to resume; a changed config is refused
    assert T.run(cfg, over, resume=True, quiet=True)["step_losses"] == []
    with pytest.raises(ConfigError, match="lr"):
        T.run(cfg, dict(over, lr=1e-2), resume=True, quiet=True)


def test_refuses_test_takes(shards, tmp_path):
    cfg, over = _config(tmp_path, shards, epochs=1)
    with pytest.raises(ConfigError, match="test split"):
        T.run(cfg, dict(over, train_parts=["train", "test"]), quiet=True)
    # a manifest that lists a test take for training (e.g. made with another split file)
    bad = tmp_path / "bad"
    shutil.copytree(shards, bad)
    manifest = json.loads((bad / "manifest.json").read_text())
    for t in manifest["takes"]:
        if t["part"] == "test":
            t["part"] = "train"
    (bad / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(D.SplitViolation, match="dataset-1_bow_old_001"):
        T.run(cfg, dict(over, data_dir=str(bad)), quiet=True)
    # a take the committed split does not know
    split = tmp_path / "split.tsv"
    split.write_text("bandai1/dataset-1_bow_childish_001\tval\n")
    with pytest.raises(D.SplitViolation, match="not in the committed split"):
        T.run(cfg, over, split_file=split, quiet=True)
    assert not (tmp_path / "run" / "last.pt").exists()


def test_mirror_keeps_sensors_on_their_bones(shards):
    ws = D.load_windows(shards, ["train"], [0], "training")
    b = ws.batch(torch.arange(len(ws)))
    m = D.mirror(b, torch.ones(len(ws), dtype=torch.bool))

    def err(batch, imu, joint):   # calibrated IMU orientation vs its bone's (deg)
        q = batch["inputs"][:, 0, 1 + 7 * imu:5 + 7 * imu].double().numpy()
        r = batch["rotations"][:, skeleton.JOINT_INDEX[joint]].double().numpy()
        return float(np.degrees(rot.angle_between(q, rot.from_matrix(r))).mean())

    for imu, joint in ((2, "LeftHand"), (3, "RightHand"), (4, "LeftLeg"), (1, "Hips")):
        assert err(m, imu, joint) < 10.0 and abs(err(m, imu, joint) - err(b, imu, joint)) < 3
    lh = skeleton.JOINT_INDEX["LeftHand"]
    rh = skeleton.JOINT_INDEX["RightHand"]
    torch.testing.assert_close(m["positions"][:, lh, 1], -b["positions"][:, rh, 1])
    twice = D.mirror(m, torch.ones(len(ws), dtype=torch.bool))
    for k in ("inputs", "positions", "rotations", "root_velocity"):
        torch.testing.assert_close(twice[k], b[k])
    # standing height: one body for all Bandai takes, a plausible tracker height
    assert torch.unique(ws.standing_height).numel() == 1
    assert 1.3 < float(ws.standing_height[0]) < 2.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_under_torchrun(shards, tmp_path):
    env = dict(os.environ, MASTER_ADDR="127.0.0.1", GLOO_SOCKET_IFNAME="lo",
               OMP_NUM_THREADS="1")
    summary = tmp_path / "summary.json"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nnodes=1", "--nproc_per_node=2",
           "--master_addr=127.0.0.1", f"--master_port={_free_port()}",
           "-m", "fusion_poser_ros.model.train", "--data", str(shards),
           "--out", str(tmp_path / "ddp"), "--epochs", "1", "--json", str(summary)]
    for k, v in dict(TINY, max_steps=3).items():
        cmd += ["--set", f"{k}={v}"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-4000:]
    s = json.loads(summary.read_text())
    assert s["world_size"] == 2 and s["global_step"] == 3
    ckpt = T.load_checkpoint(tmp_path / "ddp" / "last.pt")
    assert ckpt["global_step"] == 3 and all(torch.isfinite(v).all()
                                            for v in ckpt["model_state"].values())


class _Payload:
    """Unpickling this calls os.mkdir: what a hostile checkpoint would do."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (str(self.marker),))


def test_checkpoint_with_a_pickle_payload_is_refused_unrun(tmp_path):
    marker = tmp_path / "payload_ran"
    bad = tmp_path / "received.pt"
    torch.save({"format": 1, "config": _Payload(marker)}, bad)
    with pytest.raises(ValueError, match="received.pt: refused") as e:
        T.load_checkpoint(bad)
    assert not marker.exists() and "Traceback" not in str(e.value)
    assert "posix.mkdir" in str(e.value)
    # --resume reads last.pt the same way
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "last.pt").write_bytes(bad.read_bytes())
    with pytest.raises(ValueError, match="last.pt: refused"):
        T.run(DEFAULT_PATH, {"out_dir": str(run_dir), "data_dir": str(tmp_path)},
              resume=True, quiet=True)
    assert not marker.exists()


def test_weighted_sampling_is_seeded_split_across_ranks_and_trains(shards, tmp_path):
    w = torch.tensor([0.7, 0.1, 0.1, 0.1], dtype=torch.float64)
    a, b = T.WeightedEpochSampler(w, 2, 0, 3), T.WeightedEpochSampler(w, 2, 1, 3)
    assert len(a) == len(b) == 2
    one = T.WeightedEpochSampler(w, 1, 0, 3)
    assert sorted(list(a) + list(b)) == sorted(one)          # the ranks deal one draw
    one.set_epoch(1)
    big = T.WeightedEpochSampler(w.repeat(2500) / 2500, 1, 0, 3)
    counts = torch.bincount(torch.tensor(list(big)) % 4, minlength=4) / 10_000
    assert counts.tolist() == pytest.approx([0.7, 0.1, 0.1, 0.1], abs=0.02)
    cfg, over = _config(tmp_path, shards, epochs=1, **{"sampling.source_power": 0.0,
                                                       "sampling.low_pose_weight": 3.0})
    s = T.run(cfg, over, quiet=True)
    assert s["history"][0]["val"]["windows"] > 50 and s["global_step"] >= 1


def test_weight_average_is_kept_validated_and_resumes_exactly(shards, tmp_path):
    """ema_decay: best.pt and last.pt hold the average (what validation measured and export
    reads), the trained weights ride along, and an interrupted run resumes to the same
    average as an uninterrupted one."""
    cfg, over = _config(tmp_path / "a", shards, epochs=2, ema_decay=0.9)
    full = T.run(cfg, over, quiet=True)
    last = T.load_checkpoint(tmp_path / "a" / "run" / "last.pt")
    avg, trained = last["model_state"], last["train_state"]
    moved = [k for k in avg if avg[k].is_floating_point() and not torch.equal(avg[k], trained[k])]
    assert moved and "in_mean" not in moved        # weights averaged, normalisation shared
    assert all("val_trained" in h for h in full["history"])
    model, _ = T.model_from_checkpoint(full["best"])
    val = D.load_windows(shards, ["val"], model.window_offsets, "validation")
    again = T.validate(model, val, from_plain(last["config"]), T.World())
    best_epoch = full["best_val"]["epoch"]
    assert again["mpjpe_mm"] == pytest.approx(full["history"][best_epoch - 1]["val"]["mpjpe_mm"],
                                              rel=1e-5)
    assert again["mpjpe_mm"] != pytest.approx(
        full["history"][best_epoch - 1]["val_trained"]["mpjpe_mm"], rel=1e-5)

    cfg, over = _config(tmp_path / "b", shards, epochs=2, ema_decay=0.9)
    stop_at = full["global_step"] // 2 + 1

    def ctrl_c(step, loss):
        if step == stop_at:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        T.run(cfg, over, step_callback=ctrl_c, quiet=True)
    T.run(cfg, over, resume=True, quiet=True)
    resumed = T.load_checkpoint(tmp_path / "b" / "run" / "last.pt")["model_state"]
    for k, v in avg.items():
        torch.testing.assert_close(resumed[k], v, rtol=1e-5, atol=1e-6, msg=k)
    with pytest.raises(ConfigError, match="ema_decay"):
        T.run(cfg, dict(over, ema_decay=0.5), resume=True, quiet=True)


def test_resume_of_a_checkpoint_older_than_a_setting(shards, tmp_path):
    """A checkpoint written before a setting existed resumes: the missing key means what
    the run did without it (its default), not a changed config."""
    cfg, over = _config(tmp_path, shards, epochs=2)

    def ctrl_c(step, loss):
        if step == 2:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        T.run(cfg, over, step_callback=ctrl_c, quiet=True)
    path = tmp_path / "run" / "last.pt"
    ckpt = T.load_checkpoint(path)
    del ckpt["config"]["ema_decay"]
    T.atomic_save(ckpt, path)
    assert T.run(cfg, over, resume=True, quiet=True)["global_step"] > 2
