"""The committed model: the default Estimator accepts it and it tracks a held-out take."""

import numpy as np

from fusion_poser_ros.evaluation import metrics as M
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.model_metadata import heading, load_metadata
from fusion_poser_ros.paths import REPO_ROOT
from fusion_poser_ros.runtime import replay
from fusion_poser_ros.runtime.estimator import Estimator
from fusion_poser_ros.split import read_split
from fusion_poser_ros.synth import noise
from fusion_poser_ros.synth.sensors import synthesize
from fusion_poser_ros.synth.settings import load_settings

MODEL = REPO_ROOT / "models" / "fusion_poser.onnx"
TAKE = "bandai1/dataset-1_walk_old_001"          # test split (style "old")


def test_shipped_model_metadata_and_card():
    meta = load_metadata(MODEL)
    assert meta["rate_hz"] == load_settings().rate_hz
    assert meta["window_offsets"] == list(load_settings().window_offsets)
    # trained on shards of the shipped synth config's body frame (eq. 9), live model too:
    # `synth` then `train` with the defaults make models like these
    live = REPO_ROOT / "models" / "fusion_poser_low_latency_int8.onnx"
    assert heading(meta) == heading(load_metadata(live)) == load_settings().heading
    assert (REPO_ROOT / "models" / "MODEL_CARD.md").read_text().count("CC BY-NC 4.0")
    assert MODEL.stat().st_size < 10 * 2**20


def test_shipped_model_tracks_a_held_out_take(data):
    assert read_split()[TAKE] == "test"
    (ref,) = [r for r in sources.discover(data / "bandai1") if r.take_id == TAKE]
    take = sources.load_take(ref)
    streams = synthesize(take, load_settings(), "realistic", noise.rng_for(0, TAKE))
    est = Estimator()                                  # config/estimator.yaml -> the model
    pred, truth = replay.run_take(est, streams)
    assert len(pred.frames) > 0.8 * streams.num_frames
    assert np.isfinite(pred.positions).all() and np.isfinite(pred.orientations).all()
    err = M.mpjpe_mm(pred.body_positions, truth.body_positions)
    root = M.root_cm(pred.root_position, truth.root_position)
    # A walk of a test subject: a working model is within a few centimetres.
    assert err < 60.0, err
    assert root < 15.0, root


def test_cmu_only_model_saw_only_cmu(data):
    """The unrestricted alternative: trained on CMU alone, and says so in its metadata."""
    cmu_model = REPO_ROOT / "models" / "fusion_poser_cmu.onnx"
    meta = load_metadata(cmu_model)
    assert set(meta["data"]["sources"]) == {"cmu"}
    assert set(meta["data"]["licences"]) == {"cmu"}
    assert meta["training"]["config"]["sources"] == ["cmu"]
    assert cmu_model.stat().st_size < 10 * 2**20
    take = sources.resolve_take("cmu/amc/13_30", data=data)      # a held-out CMU subject
    assert read_split()[take.take_id] == "test"
    streams = synthesize(take, load_settings(), "realistic", noise.rng_for(0, take.take_id))
    pred, truth = replay.run_take(Estimator(model=cmu_model), streams)
    assert np.isfinite(pred.positions).all() and len(pred.frames) > 0.8 * streams.num_frames
    assert M.mpjpe_mm(pred.body_positions, truth.body_positions) < 150.0
