"""`fusion-poser eval` (evaluation/report.py, plots.py) on real takes with a real model.

The model is a real ONNX network (``tiny_onnx``: a ridge regression fitted on windows the
training pipeline makes from one real Bandai take). The data folder holds copies of two
test-split takes (a Bandai bow and an HDM05 squat of test actor dg, with its skeleton), a
training-split take that ``--split test`` must leave out, and a broken motion file.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import zipfile

import numpy as np
import pytest
import tiny_onnx

from fusion_poser_ros.evaluation import commands, report
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.synth import noise
from fusion_poser_ros.synth.sensors import synthesize
from fusion_poser_ros.synth.settings import load_settings

BOW = "dataset-1_bow_old_001.bvh"            # Bandai 1, style old: test
TRAIN_TAKE = "dataset-1_walk_active_001.bvh"  # Bandai 1, style active: train
SQUAT = "HDM_dg_squat1Reps_035_120.amc"        # HDM05 actor dg: test, low poses
PLOTS = ("per_joint_error.png", "error_over_time.png", "root_trajectory.png", "skeletons.png")


@pytest.fixture(scope="module")
def data_folder(data, tmp_path_factory):
    d = tmp_path_factory.mktemp("mocap")
    for name in (BOW, TRAIN_TAKE):
        shutil.copy(data / "bandai1" / "data" / name, d / name)
    with zipfile.ZipFile(data / "hdm05.zip") as z:
        for name in (SQUAT, "HDM_dg.asf"):
            (d / name).write_bytes(z.read(f"hdm05/{name}"))
    (d / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    return d


@pytest.fixture(scope="module")
def model(data_folder, tmp_path_factory):
    synth = load_settings()
    take = sources.load_take(sources.discover(data_folder / TRAIN_TAKE)[0])
    train = [synthesize(take, synth, "realistic", noise.rng_for(seed, take.take_id))
             for seed in (1, 2)]
    x, y = tiny_onnx.training_windows(train, synth.window_offsets, synth.calibration_s)
    w, b = tiny_onnx.fit_ridge(x, y, lam=30.0)
    return tiny_onnx.write_model(tmp_path_factory.mktemp("model") / "ridge.onnx", w, b,
                                 synth.rate_hz, synth.window_offsets)


@pytest.fixture(scope="module")
def first_run(model, data_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    rc = report.main(["--model", str(model), "--split", "test", "--data", str(data_folder),
                      "--out", str(out / "report"), "--json", str(out / "copy.json")])
    return rc, out


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def test_report_numbers_plots_and_failures(first_run):
    rc, out = first_run
    rep = out / "report"
    doc = json.loads((rep / "metrics.json").read_text())
    assert json.loads((out / "copy.json").read_text()) == doc
    # The broken file is reported and skipped, and the exit status says so.
    assert rc == 1
    assert [f["take_id"] for f in doc["failures"]] == ["user/broken"]
    # Only the test takes: the training take in the folder is never evaluated.
    ids = sorted(t["take_id"] for t in doc["takes"])
    assert ids == ["bandai1/dataset-1_bow_old_001", "hdm05/HDM_dg_squat1Reps_035_120"]
    for key in ("mpjpe_mm", "global_mpjpe_mm", "angle_deg", "root_cm"):
        assert _finite(doc["overall"][key]) and doc["overall"][key] > 0
        for src in ("bandai", "hdm05"):
            assert _finite(doc["per_source"][src][key])
        assert _finite(doc["low_pose"][key])           # the squat has low poses
        assert _finite(doc["per_source_low_pose"]["hdm05"][key])
    assert doc["per_source_low_pose"]["bandai"]["frames"] == 0
    assert doc["per_source_low_pose"]["bandai"]["mpjpe_mm"] is None
    for g in (doc["overall"], doc["per_source"]["hdm05"], doc["low_pose"]):
        assert _finite(g["jitter"]["prediction"]) and _finite(g["jitter"]["truth"])
    squat = next(t for t in doc["takes"] if t["source"] == "hdm05")
    assert 0 < squat["low_pose_frames"] < squat["frames"]
    pj = doc["per_joint_mm"]["overall"]
    assert len(pj) == 15 and all(_finite(v) for v in pj.values())
    assert doc["model"]["window_offsets"] == load_settings().window_offsets
    assert doc["latency_ms"]["p50"] >= 1000 * doc["model"]["lookahead_s"]
    # Every plot is there and is a real picture; the skeleton figure shows a low pose.
    for name in PLOTS:
        png = (rep / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    md = (rep / "report.md").read_text()
    for word in ("| **overall** |", "| bandai |", "| hdm05 |", "| **low pose** |",
                 "variant **", "lookahead 200 ms", "user/broken", *PLOTS,
                 "Estimator: `estimator.yaml`; skeleton positions `fit`"):
        assert word in md
    # The estimator that made the figures, as read, is in metrics.json.
    from fusion_poser_ros.runtime.settings import load_estimator_settings
    assert doc["eval"]["estimator_settings"]["skeleton"]["positions"] == \
        load_estimator_settings().skeleton.positions
    assert doc["eval"]["estimator_config"].endswith("estimator.yaml")


def test_resume_skips_finished_takes(first_run, model, data_folder, capsys):
    _, out = first_run
    rep = out / "report"
    cached = sorted((rep / "takes").glob("*.npz"))
    assert len(cached) == 2
    stamps = [p.stat().st_mtime_ns for p in cached]
    rc = report.main(["--model", str(model), "--split", "test", "--data", str(data_folder),
                      "--out", str(rep), "--no-plots"])
    assert rc == 1                                   # the broken file is tried again
    err = capsys.readouterr().err
    assert "resuming: 2 of 3 takes" in err and "broken.bvh" in err
    assert [p.stat().st_mtime_ns for p in cached] == stamps
    doc = json.loads((rep / "metrics.json").read_text())
    assert doc["eval"]["resumed"] == 2 and doc["eval"]["takes"] == 2
    # A cache file from another configuration is not reused.
    fp = report.fingerprint(report.EvalConfig(model=str(model), seed=1))
    assert report.read_cache(cached[0], fp) is None
    assert report.read_cache(cached[0], doc["eval"]["fingerprint"]) is not None


def test_parallel_gives_the_serial_numbers(first_run, model, data_folder, tmp_path):
    _, out = first_run
    serial = json.loads((out / "report" / "metrics.json").read_text())
    rc = report.main(["--model", str(model), "--split", "test", "--data", str(data_folder),
                      "--out", str(tmp_path), "--jobs", "2", "--no-plots"])
    assert rc == 1
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["eval"]["resumed"] == 0 and len(list((tmp_path / "takes").glob("*.npz"))) == 2
    for key in ("overall", "low_pose", "per_source", "per_source_low_pose", "per_joint_mm"):
        assert doc[key] == serial[key], key           # same numbers, bit for bit
    assert [f["take_id"] for f in doc["failures"]] == ["user/broken"]


def test_split_selection_and_limit(data_folder):
    ids = sorted(r.take_id for r in report.select_refs("test", data_folder))
    assert ids == ["bandai1/dataset-1_bow_old_001", "hdm05/HDM_dg_squat1Reps_035_120",
                   "user/broken"]
    train = sorted(r.take_id for r in report.select_refs("train", data_folder))
    assert train == ["bandai1/dataset-1_walk_active_001", "user/broken"]
    assert len(report.select_refs(None, data_folder)) == 4
    picked = report.select_refs(None, data_folder, limit=2)
    assert len(picked) == 2 and picked[0].take_id != picked[1].take_id


def test_cli_parser_is_torch_free():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command")
    commands.add_eval_parser(sub)
    args = ap.parse_args(["eval", "--model", "m.onnx", "--limit", "3", "--jobs", "2"])
    assert args.func is commands.cmd_eval and args.split == "test"
    assert args.noise == "realistic" and args.limit == 3 and args.jobs == 2
    for path in (report.__file__, commands.__file__):
        assert "import torch" not in open(path).read()


def test_snapshot_frames_cover_low_and_bad():
    mpjpe = np.array([5.0, 1.0, 9.0, 3.0, 2.0, 7.0])
    posture = np.array([1.7, 1.6, 1.7, 0.9, 1.7, 1.7])
    idx = report.snapshot_frames(mpjpe, posture)
    assert 3 in idx and 2 in idx and len(idx) <= 4
    assert report.snapshot_frames(np.zeros(0), np.zeros(0)).size == 0


def test_per_source_figures_and_their_unweighted_mean(first_run):
    _, out = first_run
    doc = json.loads((out / "report" / "metrics.json").read_text())
    sm, per = doc["source_mean"], doc["per_source"]
    assert sm["sources"] == ["bandai", "hdm05"]
    for key in ("mpjpe_mm", "angle_deg", "root_cm", "global_mpjpe_mm"):
        assert sm[key] == pytest.approx((per["bandai"][key] + per["hdm05"][key]) / 2)
    # Only the squat has low poses: the low-pose mean is hdm05's.
    assert sm["low_pose"]["sources"] == ["hdm05"]
    assert sm["low_pose"]["mpjpe_mm"] == pytest.approx(
        doc["per_source_low_pose"]["hdm05"]["mpjpe_mm"])
    # Two sources with different frame counts: the frame-weighted overall is another number.
    assert per["bandai"]["frames"] != per["hdm05"]["frames"]
    assert doc["overall"]["mpjpe_mm"] != pytest.approx(sm["mpjpe_mm"])
    md = (out / "report" / "report.md").read_text()
    mean_row = next(r for r in md.splitlines() if r.startswith("| **mean over sources**"))
    assert f"| {sm['mpjpe_mm']:.1f} |" in mean_row
    assert md.index(mean_row) < md.index("| **overall** |")
    assert "frame-weighted" in md and "issue 3" not in md


def test_a_model_that_does_not_fit_is_refused_once_before_any_take(data_folder, tmp_path,
                                                                     capsys):
    synth = load_settings()
    bad = tiny_onnx.constant_model(tmp_path / "60hz.onnx", 60.0, synth.window_offsets,
                                   np.zeros((21, 3)))
    rc = report.main(["--model", str(bad), "--split", "test", "--data", str(data_folder),
                      "--out", str(tmp_path / "report"), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("does not match") == 1 and "60" in err and "skipped" not in err
    assert not (tmp_path / "report" / "takes").exists()


def _bow_with(first_run, model, data_folder, tmp_path, *extra):
    """(metrics.json of the Bandai bow alone evaluated with ``extra`` arguments, the same
    take's entry in the first run, the folder holding the bow alone)."""
    _, out = first_run
    base = json.loads((out / "report" / "metrics.json").read_text())
    only = tmp_path / "bow"
    only.mkdir()
    shutil.copy(data_folder / BOW, only / BOW)
    rc = report.main(["--model", str(model), "--split", "test", "--data", str(only),
                      "--out", str(tmp_path / "b"), "--no-plots", *extra])
    assert rc == 0
    doc = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert doc["eval"]["fingerprint"] != base["eval"]["fingerprint"]
    bow = next(t for t in base["takes"] if t["take_id"].startswith("bandai1/"))
    assert doc["takes"][0]["mpjpe_mm"] != pytest.approx(bow["mpjpe_mm"], rel=1e-3)
    return doc, only


def test_other_bones_move_the_truth_and_are_named(first_run, model, data_folder, tmp_path):
    doc, only = _bow_with(first_run, model, data_folder, tmp_path,
                          "--bones", "legs=1.12,arms=1.15")
    assert doc["eval"]["bones"] == {"arms": 1.15, "legs": 1.12}
    for bad, says in (("wings=1.1", "wings"), ("legs", "GROUP=FACTOR"), ("legs=9", "0.5")):
        assert report.main(["--model", str(model), "--data", str(only), "--out",
                            str(tmp_path / "x"), "--bones", bad]) == 2, says


def test_blanked_inputs_change_the_figures_and_are_named(first_run, model, data_folder,
                                                         tmp_path):
    doc, only = _bow_with(first_run, model, data_folder, tmp_path,
                          "--blank", "head_height, left_wrist")
    assert doc["eval"]["blank"] == ["head_height", "left_wrist"]
    assert "Network inputs held neutral: head_height, left_wrist." in \
        (tmp_path / "b" / "report.md").read_text()
    assert report.main(["--model", str(model), "--data", str(only), "--out",
                        str(tmp_path / "x"), "--blank", "left_hand"]) == 2



def test_the_users_bones_change_the_figures_and_are_named(model, data_folder, tmp_path):
    """HDM05's dg, whose skeleton is the farthest from the others': each take's own bones
    (a bone file) and their tape lengths each give another skeleton than the configured
    one, and metrics.json says which."""
    only = tmp_path / "squat"
    only.mkdir()
    for name in (SQUAT, "HDM_dg.asf"):
        shutil.copy(data_folder / name, only / name)
    mpjpe = {}
    for bones in report.USER_BONES:
        out = tmp_path / bones
        assert report.main(["--model", str(model), "--split", "test", "--data", str(only),
                            "--out", str(out), "--no-plots", "--user-bones", bones]) == 0
        doc = json.loads((out / "metrics.json").read_text())
        assert doc["eval"]["user_bones"] == bones
        mpjpe[bones] = doc["takes"][0]["mpjpe_mm"]
    assert len({round(v, 1) for v in mpjpe.values()}) == 3, mpjpe
