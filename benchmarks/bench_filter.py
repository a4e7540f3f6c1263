"""Smoothing against accuracy and lag: the output filter and skeleton modes side by side.

    .venv/bin/python benchmarks/bench_filter.py [--model M] [--split val] [--limit 24]
        [--settings off 1.0/0.5 ...] [--modes network fit fit:arms,legs,spine,pelvis]

Runs each selected take (realistic noise) once through ``runtime.Estimator`` with the
filter off and ``skeleton.positions: network``, keeping the network's raw body-frame
orientations and positions per model frame; then replays those outputs frame by frame
through ``output_filter.PoseFilter`` and ``rigid_body.rigid_pose`` (the estimator's own
code, so each setting is exactly what the estimator would publish) for every setting
``MIN_CUTOFF_HZ/BETA[/D_CUTOFF_HZ[/ORDER]]`` (or ``off``; d_cutoff 1 Hz unless given) and
skeleton mode (``.../ORDER`` as a fourth value: stages in a row, 1 unless given; a mode
``MODE:GROUP,...`` turns those ``rigid_body.FIT_GROUPS``, else the configured
``skeleton.fit``), and
prints per setting:
- MPJPE (mm, 15 joints, body frame) and joint angle error (deg), unweighted mean over
  sources (and per source with --per-source);
- jitter (m/s^3, mean norm of the third derivative; the truth's alongside);
- lag (ms): the time shift of the output against the truth that minimises MPJPE
  (sub-frame, parabola through the best integer shift), and the lag it adds to ``off``.
Numbers only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from fusion_poser_ros.evaluation import metrics as M
from fusion_poser_ros.evaluation.runner import select_refs
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.progress import progress
from fusion_poser_ros.runtime import replay
from fusion_poser_ros.runtime.estimator import Estimator
from fusion_poser_ros.runtime.model_session import with_model_window
from fusion_poser_ros.runtime.output_filter import OutputFilterSettings, PoseFilter
from fusion_poser_ros.runtime.rigid_body import fit_joints, rigid_pose
from fusion_poser_ros.runtime.settings import load_estimator_settings
from fusion_poser_ros.synth import noise
from fusion_poser_ros.synth.sensors import synthesize
from fusion_poser_ros.synth.settings import load_settings

MAX_SHIFT = 4          # frames searched either way for the lag


def raw_outputs(refs, model, quiet):
    """Per take: (source, frames, raw q (N,21,4), raw p (N,21,3), truth p, truth q, bones, dt)."""
    synth = load_settings()
    base = with_model_window(load_estimator_settings(), model) if model else \
        load_estimator_settings()
    s = base.replaced(skeleton=dataclasses.replace(base.skeleton, positions="network"),
                      output_filter=dataclasses.replace(base.output_filter, enabled=False))
    out = []
    for ref in progress(refs, desc="takes", unit="take", disable=quiet):
        take = sources.load_take(ref)
        streams = synthesize(take, synth, "realistic", noise.rng_for(0, take.take_id))
        est = Estimator(s, model=model)
        pred, truth = replay.run_take(est, streams)
        if pred.num_frames < 10:
            continue
        out.append((M.source_group(take.source), pred.frames, pred.body_orientations,
                    pred.body_positions, truth.body_positions, truth.body_orientations,
                    est.bones, est.dt))
    return out


def parse_mode(text: str) -> tuple[str, tuple[int, ...]]:
    """``MODE`` or ``MODE:GROUP,...`` -> (mode, joints the fit turns; without groups the
    configured ones, as the estimator publishes)."""
    mode, _, groups = text.partition(":")
    try:
        return mode, fit_joints(groups.split(",") if groups
                                else load_estimator_settings().skeleton.fit)
    except ValueError as e:
        raise SystemExit(f"--modes {text!r}: {e}") from None


def apply(setting: OutputFilterSettings, mode: tuple[str, tuple[int, ...]], take
          ) -> tuple[np.ndarray, np.ndarray]:
    _, frames, q, p, _, _, bones, dt = take
    mode, joints = mode
    f = PoseFilter(setting, dt)
    qs, ps = np.empty_like(q), np.empty_like(p)
    for i, fr in enumerate(frames):
        a, b = f.step(int(fr), q[i], p[i])
        qs[i], ps[i] = rigid_pose(mode, a, b, bones, joints=joints)
    return qs, ps


def lag_frames(pred: np.ndarray, truth: np.ndarray) -> tuple[float, np.ndarray]:
    """(shift in frames minimising MPJPE of pred[t] against truth[t - shift], errors by
    integer shift); positive = the output is late."""
    errs = []
    n = len(pred)
    for s in range(-MAX_SHIFT, MAX_SHIFT + 1):
        a = pred[MAX_SHIFT:n - MAX_SHIFT]
        b = truth[MAX_SHIFT - s:n - MAX_SHIFT - s]
        errs.append(np.linalg.norm(a[:, M.EVAL_JOINTS] - b[:, M.EVAL_JOINTS], axis=-1).mean())
    e = np.array(errs)
    k = int(np.argmin(e))
    if 0 < k < len(e) - 1:                       # parabola through the best three
        den = e[k - 1] - 2 * e[k] + e[k + 1]
        off = 0.5 * (e[k - 1] - e[k + 1]) / den if den > 0 else 0.0
    else:
        off = 0.0
    return k - MAX_SHIFT + off, e


def evaluate(takes, setting, mode) -> dict:
    per: dict[str, list] = {}
    for take in takes:
        src, frames, _, _, tp, tq, _, dt = take
        qs, ps = apply(setting, mode, take)
        keep = np.flatnonzero(np.diff(frames, prepend=frames[0] - 1) == 1)   # consecutive
        jp, jv = M.jitter(ps, dt, frames=frames, per_frame=True)
        jt, _ = M.jitter(tp, dt, frames=frames, per_frame=True)
        lag, _ = lag_frames(ps[keep], tp[keep])
        per.setdefault(src, []).append((M.mpjpe_mm(ps, tp), M.angle_deg(qs, tq),
                                        jp[jv].mean(), jt[jv].mean(), lag * dt * 1e3,
                                        len(frames)))
    rows = {}
    for src, items in per.items():
        a = np.array(items)
        w = a[:, 5] / a[:, 5].sum()                         # frame-weighted within a source
        rows[src] = dict(zip(("mpjpe", "angle", "jitter", "jitter_truth", "lag_ms"),
                             (a[:, :5] * w[:, None]).sum(axis=0), strict=True))
    mean = {k: float(np.mean([r[k] for r in rows.values()])) for k in next(iter(rows.values()))}
    return {"mean": mean, "sources": rows}


def parse_setting(text: str) -> OutputFilterSettings:
    if text == "off":
        return OutputFilterSettings(enabled=False)
    try:
        values = [float(v) for v in text.split("/")]
        if len(values) not in (2, 3, 4) or (len(values) == 4 and values[3] != int(values[3])):
            raise ValueError
    except ValueError:
        raise SystemExit(f"--settings {text!r}: expected off or MIN_CUTOFF_HZ/BETA"
                         "[/D_CUTOFF_HZ[/ORDER]]") from None
    d_cutoff = values[2] if len(values) >= 3 else OutputFilterSettings.d_cutoff_hz
    order = int(values[3]) if len(values) == 4 else 1
    setting = OutputFilterSettings(enabled=True, min_cutoff_hz=values[0], beta=values[1],
                                   d_cutoff_hz=d_cutoff, order=order)
    if setting.check("--settings"):
        raise SystemExit(f"--settings {text!r}: " + "; ".join(setting.check("setting")))
    return setting


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", help="ONNX model (default: the configured one)")
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--limit", type=int, default=24, help="takes, spread over the split")
    ap.add_argument("--settings", nargs="+", default=["off", "0.5/0.3", "1.0/0.5", "1.5/1.0",
                                                      "2.5/1.0", "4.0/2.0"])
    ap.add_argument("--modes", nargs="+", default=["network", "fit"])
    ap.add_argument("--per-source", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    modes = {m: parse_mode(m) for m in args.modes}   # a typo is named before the replay
    refs = select_refs(args.split, limit=args.limit)
    takes = raw_outputs(refs, args.model, args.quiet)
    frames = sum(len(t[1]) for t in takes)
    print(f"{len(takes)} takes of split {args.split}, {frames} frames, realistic noise; "
          f"mean over sources {sorted({t[0] for t in takes})}, unweighted")
    head = (f"{'mode':28s} {'filter':>10s} {'MPJPE mm':>9s} {'angle deg':>9s} "
            f"{'jitter':>8s} {'(truth)':>8s} {'lag ms':>7s} {'added ms':>8s}")
    print(head)
    for mode in args.modes:
        base_lag = None
        for text in args.settings:
            r = evaluate(takes, parse_setting(text), modes[mode])
            m = r["mean"]
            base_lag = m["lag_ms"] if base_lag is None else base_lag
            print(f"{mode:28s} {text:>10s} {m['mpjpe']:9.1f} {m['angle']:9.1f} "
                  f"{m['jitter']:8.0f} {m['jitter_truth']:8.0f} {m['lag_ms']:7.1f} "
                  f"{m['lag_ms'] - base_lag:8.1f}")
            if args.per_source:
                for src, s in sorted(r["sources"].items()):
                    print(f"{'':28s} {src:>10s} {s['mpjpe']:9.1f} {s['angle']:9.1f} "
                          f"{s['jitter']:8.0f} {s['jitter_truth']:8.0f} {s['lag_ms']:7.1f}")
    print(f"({time.perf_counter() - t0:.0f} s; the first setting of each mode is the "
          f"reference of 'added')")
    return 0


if __name__ == "__main__":
    sys.exit(main())
