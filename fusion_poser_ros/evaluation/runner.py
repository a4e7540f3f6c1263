"""Running an evaluation: which takes, one take through the streaming estimator, the
per-take cache and the process pool.

For each take (the official split's part, or any mocap with ``--data``): load and retarget
it, synthesize its sensors with the noise profile (seeded per take, ``noise.rng_for``), run
every sample through the streaming ``Estimator`` exactly as a live node would
(``replay.run_take``: calibration, head-tracker fusion, eq. 9-11) and keep the per-frame
metric values (``metrics.take_metrics``).

Per-take results are cached in ``<out>/takes/<take>.npz`` (written atomically, tagged with
a fingerprint of the model, the settings, the noise profile, the seed and the joint map),
so an interrupted evaluation resumes: takes with a matching cache file are not run again.
A take that fails is reported (on stderr and in ``metrics.json``'s ``failures``) and
skipped; it is tried again on the next run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import bone_lengths
from ..atomic import write_atomic
from ..mocap.sources import SHARED_CONTAINERS
from ..paths import data_dir
from ..synth.shards import person_key
from . import metrics as M
from .summary import calibration_summary

CACHE_VERSION = 1


@dataclass(frozen=True)
class EvalConfig:
    """Everything that decides a take's result (its cache fingerprint covers all of it)."""

    model: str
    noise: str = "realistic"
    seed: int = 0
    synth_config: str | None = None       # None: config/synth.yaml
    estimator_config: str | None = None   # None: config/estimator.yaml
    joint_map: str | None = None
    stamps: str = "true"
    calibrate: str = "first"
    # "session": each person's standing height is their head tracker's upright height over
    # all their evaluated takes (90th percentile), as the calibration of a session that
    # starts standing measures it; "take": measured in each take's first second (short
    # clips that start bent over then mis-scale the body). (person, metres) pairs.
    standing_heights: tuple[tuple[str, float], ...] = ()
    # Every take on other bones (synth/body_shape.py factors, e.g. (("legs", 1.12),)):
    # how much the error grows for a person with other proportions than the training data's.
    bones: tuple[tuple[str, float], ...] = ()
    # The bones of the estimator's rigid skeleton: "config" as its settings say
    # (skeleton.bones: measured at calibration), "take" the take's own skeleton (a user
    # who measured their bones: the estimator's bones_file), "tape" the lengths a user
    # measures with a tape (bone_lengths.TAPE) of the take's skeleton set onto the
    # configured bones (skeleton.bone_lengths).
    user_bones: str = "config"
    # Input groups the network gets held neutral (runtime/input_blanking.py): what it
    # gets from each input.
    blank: tuple[str, ...] = ()


def _file_digest(path: str | None) -> str | None:
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _settings_digest(path: str | None) -> str:
    """The estimator settings as read (a file that ``extends`` another covers both)."""
    from ..config import to_dict
    from ..runtime.settings import load_estimator_settings

    blob = json.dumps(to_dict(load_estimator_settings(path)), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def fingerprint(cfg: EvalConfig) -> str:
    from ..config import CONFIG_DIR

    blob: dict[str, object] = {
        "v": CACHE_VERSION, "model": _file_digest(cfg.model), "noise": cfg.noise,
        "seed": cfg.seed, "stamps": cfg.stamps, "calibrate": cfg.calibrate,
        "synth": _file_digest(cfg.synth_config or str(CONFIG_DIR / "synth.yaml")),
        "estimator": _settings_digest(cfg.estimator_config),
        "joint_map": _file_digest(cfg.joint_map),
        "standing": [[k, round(v, 4)] for k, v in cfg.standing_heights],
    }
    if cfg.bones:
        blob["bones"] = [[k, v] for k, v in cfg.bones]
    if cfg.user_bones != "config":
        blob["user_bones"] = cfg.user_bones
    if cfg.blank:
        blob["blank"] = list(cfg.blank)
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------
# which takes


def select_refs(split: str | None = "test", data: Path | None = None,
                limit: int | None = None, takes: list[str] | None = None) -> list:
    """The takes to evaluate: the split's part of the shared data, or everything in ``data``.

    With ``split`` and the shared data, takes outside that part (other parts, ``unused``,
    or not in the committed split file) are never evaluated. ``data`` with ``split``
    keeps only takes of that part that the split file lists, plus any user takes;
    ``split=None`` keeps everything. ``limit``: N takes spread evenly over the sorted list
    (so a sample covers every source). ``takes``: only these take ids.
    """
    from ..mocap.sources import discover
    from ..split import read_split

    if data is not None:
        refs = discover(data)
    else:
        d = data_dir()
        containers = list(SHARED_CONTAINERS.values())
        missing = [c for c in containers if not (d / c).exists()]
        if missing:
            raise FileNotFoundError(f"shared data not found in {d} (missing {missing}; "
                                    "set FUSION_POSER_DATA)")
        refs = [r for c in containers for r in discover(d / c)]
    if split is not None:
        parts = read_split()
        refs = [r for r in refs if parts.get(r.take_id) == split
                or (data is not None and r.source == "user")]
    if takes:
        unknown = set(takes) - {r.take_id for r in refs}
        if unknown:
            raise ValueError(f"take(s) {sorted(unknown)} not among the selected takes")
        refs = [r for r in refs if r.take_id in set(takes)]
    if limit is not None and 0 < limit < len(refs):
        keep = np.unique(np.linspace(0, len(refs) - 1, limit).round().astype(int))
        refs = [refs[i] for i in keep]
    return refs


# --------------------------------------------------------------------------------------
# one take


def cache_path(out: Path, take_id: str) -> Path:
    return Path(out) / "takes" / (take_id.replace("/", "__") + ".npz")


_SETTINGS: dict = {}


def _settings(cfg: EvalConfig):
    """(synth settings, estimator settings for the model's window), once per process."""
    key = (cfg.synth_config, cfg.estimator_config, cfg.model)
    if key not in _SETTINGS:
        from ..runtime.model_session import with_model_window
        from ..runtime.settings import load_estimator_settings
        from ..synth.settings import load_settings

        synth = load_settings(cfg.synth_config)
        est = with_model_window(load_estimator_settings(cfg.estimator_config), cfg.model)
        _SETTINGS[key] = (synth, est)
    return _SETTINGS[key]


def snapshot_frames(mpjpe: np.ndarray, posture: np.ndarray) -> np.ndarray:
    """Candidate frames (indices into the predicted frames) for the skeleton figure:
    the lowest posture, the median and the worst error, and one at a third of the take."""
    n = len(mpjpe)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(mpjpe)
    cand = [int(np.argmin(posture)), int(order[n // 2]), int(order[-1]), n // 3]
    return np.array(sorted(set(cand)), dtype=np.int64)


def _with_bones(take, cfg: EvalConfig):
    if not cfg.bones:
        return take
    from ..synth.body_shape import reshape

    return reshape(take, dict(cfg.bones))[0]


def evaluate_take(ref, cfg: EvalConfig) -> tuple[dict, dict]:
    """Run one take; (arrays, meta) as they go into its cache file. Raises on failure."""
    from ..mocap.retarget import JointMap
    from ..mocap.sources import load_take
    from ..runtime.estimator import Estimator
    from ..runtime.replay import run_take
    from ..synth.noise import rng_for
    from ..synth.sensors import synthesize

    t0 = time.perf_counter()
    synth, est_settings = _settings(cfg)
    jmap = JointMap.from_yaml(cfg.joint_map) if cfg.joint_map else None
    take = _with_bones(load_take(ref, jmap), cfg)
    streams = synthesize(take, synth, cfg.noise, rng_for(cfg.seed, take.take_id))
    standing = dict(cfg.standing_heights).get(person_key(take.source, take.subject))
    if standing is not None:
        est_settings = est_settings.replaced(calibration=dataclasses.replace(
            est_settings.calibration, standing_height_m=standing))
    if cfg.user_bones == "tape":
        est_settings = est_settings.replaced(skeleton=dataclasses.replace(
            est_settings.skeleton,
            bone_lengths=bone_lengths.measure(take.offsets, bone_lengths.TAPE)))
    est = Estimator(est_settings, model=cfg.model,
                    bones=take.offsets if cfg.user_bones == "take" else None)
    if cfg.blank:
        from ..runtime.input_blanking import InputBlanking

        est.input_transform = InputBlanking(cfg.blank)
    pred, truth = run_take(est, streams, stamps=cfg.stamps, calibrate=cfg.calibrate)
    if pred.num_frames == 0:
        why = est.calibration.reason if est.calibration is not None else "no calibration"
        raise ValueError(f"{take.take_id}: the estimator gave no poses ({why})")
    fm = M.take_metrics(pred, truth, standing=float("inf"))
    joint_mm = M.joint_distances(pred.body_positions, truth.body_positions) * 1000.0
    posture = np.asarray(truth.posture_height)
    snaps = snapshot_frames(fm.mpjpe_mm, posture[pred.frames])
    arrays = {
        "frames": fm.frames.astype(np.int32),
        "mpjpe_mm": fm.mpjpe_mm, "global_mpjpe_mm": fm.global_mpjpe_mm,
        "angle_deg": fm.angle_deg, "root_cm": fm.root_cm,
        "jitter_prediction": fm.jitter_prediction, "jitter_truth": fm.jitter_truth,
        "jitter_valid": fm.jitter_valid,
        "joint_mm": joint_mm.astype(np.float32),
        "posture_height": posture.astype(np.float32),          # (T,) every frame
        "root_pred": pred.root_position.astype(np.float32),
        "root_true": truth.root_position.astype(np.float32),
        "latency_ms": pred.latency_ms.astype(np.float32),
        "states": pred.states.astype(np.int8),
        "padded": pred.padded,
        "snap_index": snaps,
        "snap_pred": pred.body_positions[snaps].astype(np.float32),
        "snap_true": truth.body_positions[snaps].astype(np.float32),
    }
    calib = est.calibration
    meta = {
        "take_id": take.take_id, "source": take.source, "subject": take.subject,
        "path": ref.path, "rate_hz": float(truth.rate_hz),
        "model_frames": int(streams.num_frames),
        "calibration": calibration_summary(calib),
        "elapsed_s": time.perf_counter() - t0,
    }
    for k, a in arrays.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise ValueError(f"{take.take_id}: non-finite values in {k}")
    return arrays, meta


def session_standing_heights(refs: list, cfg: EvalConfig, quiet: bool = False
                             ) -> tuple[tuple[str, float], ...]:
    """Per person, the 90th percentile of the synthesized head-tracker height over all
    their takes in ``refs``: the upright height a session's calibration measures."""
    from ..mocap.retarget import JointMap
    from ..mocap.sources import load_take
    from ..progress import progress
    from ..synth.noise import rng_for
    from ..synth.sensors import synthesize

    synth, _ = _settings(cfg)
    jmap = JointMap.from_yaml(cfg.joint_map) if cfg.joint_map else None
    heights: dict[str, list[np.ndarray]] = {}
    for ref in progress(refs, desc="standing heights", unit="take", disable=quiet):
        try:
            take = _with_bones(load_take(ref, jmap), cfg)
        except Exception:  # noqa: BLE001 - the eval itself reports the bad take
            continue
        streams = synthesize(take, synth, cfg.noise, rng_for(cfg.seed, take.take_id))
        z = streams.tracker_position[streams.tracker_valid, 2]
        heights.setdefault(person_key(take.source, take.subject), []).append(z)
    return tuple(sorted((k, float(np.percentile(np.concatenate(v), 90)))
                        for k, v in heights.items()))


def check_model_fits(cfg: EvalConfig) -> None:
    """Refuse, once and before any take runs, a model that does not fit the estimator
    settings (``ModelMismatchError``, a ValueError naming every difference)."""
    from ..runtime.model_session import ModelSession

    _, est = _settings(cfg)
    ModelSession(cfg.model, est)


def write_cache(path: Path, arrays: dict, meta: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
    write_atomic(path, buf.getvalue())


def read_cache(path: Path, fp: str | None = None) -> tuple[dict, dict] | None:
    """(arrays, meta) of a cache file, or None if missing, unreadable or from another run."""
    try:
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            if fp is not None and meta.get("fingerprint") != fp:
                return None
            return {k: z[k] for k in z.files if k != "meta"}, meta
    except (OSError, ValueError, KeyError, EOFError):
        return None


def _job(ref, cfg: EvalConfig, out: str, fp: str) -> str | None:
    """Evaluate one take into its cache file; None, or the error as text.

    Errors come back as text, not raised: an exception class that cannot be unpickled
    (many take extra constructor arguments) would break the whole process pool.
    """
    try:
        arrays, meta = evaluate_take(ref, cfg)
        meta["fingerprint"] = fp
        write_cache(cache_path(Path(out), ref.take_id), arrays, meta)
    except Exception as e:  # noqa: BLE001 - a bad take is reported, not fatal
        return f"{type(e).__name__}: {e}"
    return None


def run_takes(refs: list, cfg: EvalConfig, out: Path, jobs: int = 1, quiet: bool = False
              ) -> tuple[list[tuple[dict, dict]], list[dict], int]:
    """Evaluate (or load from cache) every take; (results, failures, number resumed)."""
    from ..progress import progress

    fp = fingerprint(cfg)
    results: dict[str, tuple[dict, dict]] = {}
    failures: list[dict] = []
    todo = []
    for ref in refs:
        cached = read_cache(cache_path(out, ref.take_id), fp)
        if cached is not None:
            results[ref.take_id] = cached
        else:
            todo.append(ref)
    resumed = len(results)
    if resumed and not quiet:
        print(f"resuming: {resumed} of {len(refs)} takes already evaluated in {out}",
              file=sys.stderr)

    def fail(ref, error: str) -> None:
        failures.append({"take_id": ref.take_id, "path": ref.path, "error": error})
        print(f"error: {ref.path}: skipped ({error})", file=sys.stderr)

    def done(ref, error: str | None) -> None:
        if error is not None:
            return fail(ref, error)
        got = read_cache(cache_path(out, ref.take_id), fp)
        if got is None:
            fail(ref, "its result file could not be read back")
        else:
            results[ref.take_id] = got

    bar = progress(total=len(todo), desc="eval", unit="take", disable=quiet or not todo)
    if jobs > 1 and len(todo) > 1:
        # Fresh interpreters: forking a process that holds ONNX Runtime sessions (and
        # their thread pools) can kill the workers.
        with ProcessPoolExecutor(max_workers=jobs,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(_job, ref, cfg, str(out), fp): ref for ref in todo}
            for f in as_completed(futures):
                ref = futures[f]
                try:
                    error = f.result()
                except Exception as e:  # noqa: BLE001 - a crashed worker: report, go on
                    error = f"{type(e).__name__}: {e}"
                done(ref, error)
                bar.update(1)
    else:
        for ref in todo:
            done(ref, _job(ref, cfg, str(out), fp))
            bar.update(1)
    bar.close()
    ordered = [results[r.take_id] for r in refs if r.take_id in results]
    return ordered, failures, resumed
