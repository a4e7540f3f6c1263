"""`fusion-poser synth`: mocap takes -> virtual sensors -> windowed training shards.

One shard per take (``<out>/<part>/<take id>.npz``), written atomically, so an interrupted
run resumes where it stopped: a shard whose stored fingerprint matches this run's settings
is kept. ``<out>/manifest.json`` lists every shard with its metadata, the per-person
standing heights (for low-pose flags, data README) and per-part and per-source totals.

Shard arrays (N windows of one take): ``inputs`` (N, W, 43) float32, eq. 1-3 features;
``positions`` (N, 21, 3) and ``rotations`` (N, 21, 4) body-frame targets at the centre
frame; ``root_velocity`` (N, 2) m/s in T(t); ``centre`` (N,) model frame of each window;
``posture_height`` (N,) m, to flag low poses against the manifest's standing heights;
``bone_offsets`` (21, 3) m, the body's bones (``skeleton``; the extra bodies' scaled ones):
what a user's bone file holds (``body_proportions``). Shards rebuilt from a recorded bag
lack it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import time
import zipfile
import zlib
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from .. import bodyframe as bf
from .. import config as cfg
from ..atomic import write_atomic
from ..mocap import sanity
from ..mocap.retarget import JointMap
from ..mocap.sources import MocapRef, discover, load_take
from ..posture import posture_height, standing_height
from ..progress import progress
from ..split import SPLIT_FILE, read_split
from . import body_shape, noise, recombine, sensors
from .settings import load_settings

# 2: shards carry the take's bones (``bone_offsets``), the body-input network's input.
SHARD_VERSION = 2


def fingerprint(settings_dict: dict, noise_profile: str, seed: int, joint_map: str | None,
                realisation: int = 0) -> str:
    """Hash of everything that changes a shard's content (resume keeps only matching shards).
    The body-shape settings change only the extra bodies, so the takes as recorded keep
    their shards when they change."""
    settings_dict = dict(settings_dict)
    shapes = settings_dict.pop("body_shapes", None)
    blob = json.dumps({"v": SHARD_VERSION, "settings": settings_dict, "noise": noise_profile,
                       "seed": seed, "joint_map": joint_map}, sort_keys=True, default=str)
    if realisation > 0:     # how many there are does not change body r's shard
        # Nor the share of mixes: whether body r carries another take's upper body, and
        # whose, is in its metadata (``upper_body_partner``) and checked there.
        shapes = {k: v for k, v in (shapes or {}).items()
                  if k not in ("realisations", "recombine")}
        if shapes.get("speed_min", 1.0) == shapes.get("speed_max", 1.0) == 1.0:
            # No time warp: the shards made before it existed are still these.
            shapes.pop("speed_min", None)
            shapes.pop("speed_max", None)
        blob += json.dumps({"body_shapes": shapes, "realisation": realisation,
                            "version": body_shape.VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def shard_name(take_id: str, realisation: int = 0) -> str:
    return take_id.replace("/", "__") + (f"__shape{realisation}" if realisation else "") + ".npz"


def shard_path(out: Path, part: str, take_id: str, realisation: int = 0) -> Path:
    return out / part / shard_name(take_id, realisation)


def make_shard(ref: MocapRef, config_path: Path | None, noise_profile: str, seed: int,
               joint_map_path: Path | None, realisation: int = 0,
               partner: MocapRef | None = None) -> tuple[dict[str, np.ndarray], dict]:
    """Load, check, synthesise and window one take; returns (arrays, metadata).
    ``realisation`` > 0: the take on a random body (``body_shape``), its own error draw;
    with ``partner``, its upper body from that take first (``recombine``)."""
    settings = load_settings(config_path)
    jmap = JointMap.from_yaml(joint_map_path) if joint_map_path else None
    take = load_take(ref, jmap)
    report = sanity.check(take)
    stream_id, ratio, shape, speed = take.take_id, 1.0, None, 1.0
    mixed = None
    if realisation > 0:
        stream_id = f"{take.take_id}#shape{realisation}"
        if partner is not None:
            upper = load_take(partner, jmap)
            spare = max(0.0, upper.duration - take.duration)
            start = float(noise.rng_for(seed, stream_id + "#mixstart").uniform(0.0, spare))
            try:
                take = recombine.upper_body_from(take, upper, start)
                mixed = partner.take_id
            except ValueError as e:     # too short a partner: the body alone, said so
                print(f"{ref.take_id} body {realisation}: not mixed ({e})", flush=True)
        bs = settings.body_shapes
        shape = body_shape.sample_factors(noise.rng_for(seed, stream_id + "#body"),
                                          bs.size_std, bs.proportion_std)
        take, ratio = body_shape.reshape(take, shape)
        speed = body_shape.sample_speed(noise.rng_for(seed, stream_id + "#speed"),
                                        bs.speed_min, bs.speed_max)
        take = body_shape.time_warp(take, speed)
    streams = sensors.synthesize(take, settings, noise_profile,
                                 noise.rng_for(seed, stream_id))
    arrays, stream_meta = streams_shard(streams, settings)
    arrays["bone_offsets"] = take.offsets.astype(np.float32)   # this body's (reshaped) bones
    if not all(np.all(np.isfinite(a)) for a in arrays.values()):
        raise ValueError(f"{ref.path}: synthesis produced non-finite values")
    meta = {
        "take_id": take.take_id, "source": take.source, "subject": take.subject,
        "path": ref.path, "source_fps": take.fps, "source_frames": take.num_frames,
        "retarget_error_mm": report.retarget_error_mm, "sanity_problems": report.problems,
        "realisation": realisation, "height_ratio": ratio, "body_shape": shape, "speed": speed,
        **({"upper_body_partner": partner.take_id, "upper_body_from": mixed,
            "upper_body_version": recombine.VERSION,
            "upper_body_start_s": take.meta.get("upper_body_start_s")}
           if partner is not None else {}),
        **stream_meta,
    }
    return arrays, meta


def streams_shard(streams: sensors.SensorStreams, settings) -> tuple[dict[str, np.ndarray], dict]:
    """Windowed shard arrays of one take's sensor streams (synthesized, or rebuilt from a
    recorded bag by ``ros.bags.export``) and the metadata that comes from the streams."""
    inputs, targets = bf.body_frame_features(streams, calibration_s=settings.calibration_s,
                                             heading=settings.heading)
    # A window reaching back further than the calibration is padded for the frames the
    # estimator poses (from the calibration's end on), as it pads them; shorter windows
    # (the shipped 15 frames, within the 30 calibration frames) are never padded.
    calib_frames = int(round(settings.calibration_s * settings.rate_hz))
    pad = max(0, -min(settings.window_offsets) - calib_frames)
    stacked, centres = bf.windows(inputs, settings.window_offsets, pad_before=pad)
    heights = posture_height(streams.truth.positions)
    arrays = {
        "inputs": stacked.astype(np.float32),
        "positions": targets.positions[centres].astype(np.float32),
        "rotations": targets.rotations[centres].astype(np.float32),
        "root_velocity": targets.root_velocity[centres].astype(np.float32),
        "centre": centres.astype(np.int32),
        "posture_height": heights[centres].astype(np.float32),
    }
    meta = {
        "model_frames": int(streams.num_frames), "windows": int(len(centres)),
        # Whole-take posture heights let the manifest compute per-person standing height.
        "posture_p90_all": float(np.percentile(heights, 90)),
        "posture_heights": heights[::3].round(4).tolist(),
    }
    return arrays, meta


def write_shard(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, **{"meta": np.array(json.dumps(meta)), **arrays})  # type: ignore[arg-type]
    write_atomic(path, buf.getvalue())


_TEMPORARY = re.compile(r"(?:.+\.npz\.(\d+)\.tmp|\..+\.(\d+)\.tmp\.npz)")


def remove_stale_temporaries(out: Path) -> list[Path]:
    """Remove the half-written shards (``.<name>.<pid>.tmp.npz``, ``atomic.temporary_path``;
    older runs wrote ``<name>.npz.<pid>.tmp``) of writers that are gone (a killed synth); a
    live writer's stay. Returns what was removed."""
    removed = []
    for tmp in sorted(Path(out).glob("*/*.tmp*")):
        m = _TEMPORARY.fullmatch(tmp.name)
        if m is None or not tmp.is_file():
            continue
        pid = int(m.group(1) or m.group(2))
        if pid != os.getpid() and not _alive(pid):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # another user's process
        return True
    return True


def read_shard_meta(path: Path) -> dict:
    with np.load(path) as z:
        return json.loads(str(z["meta"]))


def load_shard(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files if k != "meta"}, json.loads(str(z["meta"]))
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as e:
        # A torn file (a copy cut short, a full disk): name it, and how to remake it.
        raise ValueError(f"{path}: torn or unreadable shard ({e}); run fusion-poser synth "
                         "again to rewrite it") from None


def _job(ref: MocapRef, part: str, out: Path, config_path, noise_profile, seed, jmap_path,
         fp: str, realisation: int = 0, partner: MocapRef | None = None) -> dict:
    arrays, meta = make_shard(ref, config_path, noise_profile, seed, jmap_path, realisation,
                              partner)
    meta.update(part=part, fingerprint=fp)
    path = shard_path(out, part, ref.take_id, realisation)
    write_shard(path, arrays, meta)
    return meta


def synthesize_shards(paths: Iterable[Path], out: Path, config_path: Path | None = None,
                      noise: str = "realistic", parts: tuple[str, ...] = ("train", "val", "test"),
                      jobs: int = 2, seed: int = 0, limit: int | None = None,
                      joint_map: Path | None = None, split_file: Path = SPLIT_FILE,
                      body_shapes: int | None = None) -> dict:
    """Write shards for every take of ``paths`` in ``parts`` and return the manifest.
    body_shapes: extra bodies per take of the configured parts (None: the config's)."""
    t0 = time.monotonic()
    out = Path(out)
    remove_stale_temporaries(out)
    settings = load_settings(config_path)
    settings.profile(noise)  # refuse an unknown profile before any work
    if body_shapes is not None:
        if body_shapes < 0:
            raise cfg.ConfigError(f"--body-shapes: must be >= 0, got {body_shapes}")
        settings.body_shapes.realisations = body_shapes
    shapes = settings.body_shapes
    jm_text = Path(joint_map).read_text() if joint_map else None
    fp_of = {r: fingerprint(cfg.to_dict(settings), noise, seed, jm_text, r)
             for r in range(shapes.realisations + 1)}
    fp = fp_of[0]
    split = read_split(split_file)
    todo: list[tuple[MocapRef, str]] = []
    not_in_split: list[MocapRef] = []
    for p in paths:
        for ref in discover(p):
            # Takes outside the official data (a user's own mocap) are the "user" part.
            part = split.get(ref.take_id, "user" if ref.source == "user" else "missing")
            if part == "missing":      # a shared-data name the split lacks: skipped, named
                not_in_split.append(ref)
                continue
            if part in parts or (part == "user" and "user" in parts):
                todo.append((ref, part))
    if limit is not None:
        todo = todo[:limit]
    jobs_todo = [(ref, part, r) for ref, part in todo
                 for r in range(shapes.realisations + 1 if part in shapes.parts else 1)]
    partners = plan_partners(todo, shapes, seed)

    metas: list[dict] = []
    failures: list[dict] = []
    for ref in not_in_split:
        _fail(ref, ValueError(f"take {ref.take_id} is not in {split_file} (rename the file "
                              "to use it as a user take)"), failures)
    pending = []
    for ref, part, r in jobs_todo:
        path = shard_path(out, part, ref.take_id, r)
        if path.exists():
            try:
                meta = read_shard_meta(path)
                planned = partners.get((ref.take_id, r))
                mix = ((planned.take_id, recombine.VERSION) if planned is not None
                       else (None, None))
                if meta.get("fingerprint") == fp_of[r] and (
                        meta.get("upper_body_partner"), meta.get("upper_body_version")) == mix:
                    metas.append(meta)
                    continue
            except Exception:  # a torn or foreign file is simply redone
                pass
        pending.append((ref, part, r))

    bar = progress(total=len(jobs_todo), initial=len(metas), desc="synth", unit="shard")
    if jobs > 1 and len(pending) > 1:
        # Each worker process keeps the archives it opened (sources' cache), so a .tar.xz
        # is decompressed once per worker, not once per take.
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = {pool.submit(_job, ref, part, out, config_path, noise, seed, joint_map,
                                fp_of[r], r, partners.get((ref.take_id, r))): ref
                    for ref, part, r in pending}
            for f in as_completed(futs):
                if f.exception() is None:
                    metas.append(f.result())
                else:
                    _fail(futs[f], f.exception(), failures)
                bar.update()
    else:
        for ref, part, r in pending:
            try:
                metas.append(_job(ref, part, out, config_path, noise, seed, joint_map,
                                  fp_of[r], r, partners.get((ref.take_id, r))))
            except Exception as e:  # one bad take is reported and skipped, never silently
                _fail(ref, e, failures)
            bar.update()
    bar.close()

    manifest = build_manifest(metas, failures, fp, noise, seed, settings, time.monotonic() - t0)
    write_atomic(out / "manifest.json", json.dumps(manifest, indent=1))
    return manifest


def plan_partners(todo: list[tuple[MocapRef, str]], shapes, seed: int
                  ) -> dict[tuple[str, int], MocapRef]:
    """(take id, extra body) -> the take whose upper body it carries (``recombine``): a
    share ``shapes.recombine`` of the extra bodies, each drawn from its own stream, from
    another take of the same part: a source first (every one alike, so that CMU and HDM05
    motions are not drowned by Bandai's), then a take of it."""
    if shapes.recombine <= 0 or shapes.realisations <= 0:
        return {}
    by_part: dict[str, dict[str, list[MocapRef]]] = {}
    for ref, part in todo:
        by_part.setdefault(part, {}).setdefault(ref.source, []).append(ref)
    plan = {}
    for ref, part in todo:
        if part not in shapes.parts:
            continue
        sources = by_part[part]
        for r in range(1, shapes.realisations + 1):
            rng = noise.rng_for(seed, f"{ref.take_id}#shape{r}#mix")
            if rng.random() >= shapes.recombine:
                continue
            pool = [p for p in sources[sorted(sources)[rng.integers(len(sources))]]
                    if p.take_id != ref.take_id]
            if pool:
                plan[(ref.take_id, r)] = pool[rng.integers(len(pool))]
    return plan


def _fail(ref: MocapRef, exc: BaseException | None, failures: list) -> None:
    failures.append({"take_id": ref.take_id, "path": ref.path, "error": str(exc)})
    print(f"skipped {ref.path}: {exc}", flush=True)


def person_key(source: str, subject: str) -> str:
    """One key per person across sources (Bandai's 'person' is the take id itself)."""
    return subject if subject.startswith(source + "/") else f"{source}/{subject}"


def build_manifest(metas: list[dict], failures: list[dict], fp: str, noise_profile: str,
                   seed: int, settings, elapsed: float) -> dict:
    metas = sorted(metas, key=lambda m: (m["take_id"], m.get("realisation", 0)))
    # A person's standing height is the recorded body's; an extra body (realisation > 0)
    # scales it by its rest-height ratio, and its heights count only through that ratio.
    heights: dict[str, list[float]] = {}
    for m in metas:
        if m.get("upper_body_from"):   # another take's posture: not this person's heights
            continue
        ratio = float(m.get("height_ratio", 1.0))
        heights.setdefault(person_key(m["source"], m["subject"]), []).extend(
            np.asarray(m["posture_heights"]) / ratio)
    standing = {k: standing_height(np.array(v)) for k, v in heights.items()}
    totals: dict = {"takes": len(metas), "windows": sum(m["windows"] for m in metas),
                    "by_part": {}, "by_source": {}}
    for m in metas:
        for key, name in (("by_part", m["part"]), ("by_source", m["source"])):
            t = totals[key].setdefault(name, {"takes": 0, "windows": 0})
            t["takes"] += 1
            t["windows"] += m["windows"]
    takes = []
    for m in metas:
        entry = {k: v for k, v in m.items() if k != "posture_heights"}
        entry["file"] = f"{m['part']}/{shard_name(m['take_id'], m.get('realisation', 0))}"
        entry["standing_height_m"] = (standing[person_key(m["source"], m["subject"])]
                                      * float(m.get("height_ratio", 1.0)))
        takes.append(entry)
    return {"version": SHARD_VERSION, "fingerprint": fp, "noise": noise_profile, "seed": seed,
            "window_offsets": list(settings.window_offsets), "rate_hz": settings.rate_hz,
            "heading": settings.heading, "feature_names": list(bf.INPUT_NAMES),
            "standing_height_m": standing,
            "totals": totals, "takes": takes, "failures": failures, "elapsed_s": elapsed}
