"""End-to-end speed of the streaming estimator: what the ROS node will spend per body.

    .venv/bin/python benchmarks/bench_estimator.py [--model model.onnx] [--take ID|FILE]
                                                    [--imu-hz 60] [--tracker-hz 72]
                                                    [--paced [PERIOD]]

Replays one real take as live sensors: six IMUs at --imu-hz and the head tracker at
--tracker-hz (each synthesized at its own rate with the realistic noise profile and
interleaved in stamp order), through ``runtime.Estimator`` exactly as ``run_take`` and the
node drive it, and prints:
- processing latency per model frame (p50, p99, max; ms): from the arrival of the newest
  sample (the push that completes frame t + lookahead) to the pose of frame t being
  output; the pose's total latency adds the window's lookahead;
- ONNX Runtime time per frame (one intra-op thread unless --threads), and the rest
  (resampling, calibration, features, eq. 9-11) per frame;
- CPU per body: process CPU seconds per second of input, and the bodies one core and this
  machine could track (an estimate: one ONNX thread per body, linear scaling).
--paced: also replay the take at real time, the samples handed over in bursts every
PERIOD s (default 0.005, the node's ``input_poll_period_s``) with the thread asleep in
between, as the node's input thread runs; rounds alternate with the back-to-back ones, and
each way prints its CPU per frame, ONNX Runtime per run and the CPU of a sample that
completes no frame. The difference is what running in bursts costs on this machine
(caches gone cold between them), before any ROS.
Without --model the configured model is used, or else an untrained network of the
configured architecture (config/train.yaml, needs torch): weights do not change timing.
Numbers only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fusion_poser_ros import skeleton
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.paths import data_dir
from fusion_poser_ros.runtime import samples
from fusion_poser_ros.runtime.estimator import Estimator
from fusion_poser_ros.runtime.settings import load_estimator_settings
from fusion_poser_ros.synth import noise
from fusion_poser_ros.synth.sensors import synthesize
from fusion_poser_ros.synth.settings import load_settings

DEFAULT_TAKE = "cmu/asfamc/13/13_30.amc"      # the demo take: 20 s, locomotion and squats


def untrained_model(out: Path) -> Path:
    """The configured architecture, freshly initialised, exported by model/export.py."""
    import torch

    from fusion_poser_ros import bodyframe, skeleton
    from fusion_poser_ros.model import export as E
    from fusion_poser_ros.model import settings as S
    from fusion_poser_ros.model.networks import build_model

    est = load_estimator_settings()
    torch.manual_seed(0)
    model = build_model(S.load_settings(), list(est.window_offsets)).eval()
    offs = list(model.window_offsets)
    meta = {"format_version": 1, "variant": "untrained (benchmark)", "rate_hz": est.rate_hz,
            "window_offsets": offs, "lookahead_s": max(0, max(offs)) / est.rate_hz,
            "feature_names": list(bodyframe.INPUT_NAMES), "joints": list(skeleton.JOINTS),
            "sites": list(skeleton.SENSOR_SITES),
            "inputs": {"inputs": {"shape": ["batch", len(offs), 43]}},
            "outputs": {n: {} for n in E.OUTPUT_NAMES}, "standing_height": None}
    if model.uses_standing_height:
        meta["inputs"]["standing_height"] = {"shape": ["batch", 1]}
        meta["standing_height"] = E.STANDING_HEIGHT_DEFINITION
    return E.export_model(model, meta, out)


def load(take: str):
    p = Path(take)
    if p.exists():
        refs = sources.discover(p)
        return sources.load_take(refs[0])
    ref = sources.classify(str(data_dir() / "cmu.tar.xz"), take)
    if ref is None:
        raise SystemExit(f"{take}: neither a file nor a member of cmu.tar.xz")
    return sources.load_take(ref)


def events(take, synth, imu_hz: float, tracker_hz: float, seed: int, acceleration: str):
    """IMU samples at imu_hz and tracker samples at tracker_hz, merged in stamp order."""
    rng = lambda: noise.rng_for(seed, take.take_id)          # noqa: E731 (same session)
    imu = synthesize(take, dataclasses.replace(synth, rate_hz=imu_hz), "realistic", rng())
    trk = synthesize(take, dataclasses.replace(synth, rate_hz=tracker_hz), "realistic", rng())
    a = samples.from_streams(imu, acceleration=acceleration)
    b = samples.from_streams(trk, acceleration=acceleration)
    table = samples.SampleTable.merged([a.rows(a.sensor < samples.TRACKER),
                                        b.rows(b.sensor == samples.TRACKER)])
    return imu, table


class TimedSession:
    """An ONNX Runtime session that records the time of each run."""

    def __init__(self, session):
        self._s = session
        self.times: list[float] = []

    def run(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = self._s.run(*args, **kwargs)
        self.times.append(time.perf_counter() - t0)
        return out

    def __getattr__(self, name):
        return getattr(self._s, name)


def feed(est, table, period: float | None = None) -> tuple[list, float, int]:
    """Every row of ``table`` into ``est``, popping after each, as ``samples.feed`` does;
    with ``period``, paced at real time: the rows whose stamp has come are handed over
    every ``period`` s of wall time, asleep in between. Returns the outputs and the thread
    CPU seconds and count of the pushes that completed no frame."""
    sites, kind = skeleton.SENSOR_SITES, table.acceleration
    stamps, sensors = table.stamp.tolist(), table.sensor.tolist()
    q, v = table.quaternion, table.vector
    outputs: list = []
    sample_cpu, sample_count = 0.0, 0
    start, w0, j, n = stamps[0], time.perf_counter(), 0, len(stamps)
    while j < n:
        due = math.inf
        if period:
            due = start + time.perf_counter() - w0
            if stamps[j] > due:
                time.sleep(period)
                continue
        while j < n and stamps[j] <= due:
            c0 = time.thread_time()
            if sensors[j] < samples.TRACKER:
                est.push_imu(sites[sensors[j]], stamps[j], q[j], v[j], kind)
            else:
                est.push_tracker(stamps[j], v[j], q[j])
            out = est.pop()
            if not out:
                sample_cpu += time.thread_time() - c0
                sample_count += 1
            outputs.extend(out)
            j += 1
    return outputs, sample_cpu, sample_count


def replay_once(settings, model, table, period: float | None = None):
    est = Estimator(settings, model=model)
    session = est._model                                  # noqa: SLF001
    sess = TimedSession(session._session)                 # noqa: SLF001
    session._session = sess                               # noqa: SLF001
    c0, w0 = time.process_time(), time.perf_counter()
    outputs, sample_cpu, sample_count = feed(est, table, period)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    proc = [o.processing_ms for o in outputs if o.has_pose]
    states = [int(o.state) for o in outputs]
    return (est, np.array(proc), np.array(sess.times) * 1e3, cpu, wall, states,
            sample_cpu / max(sample_count, 1))


def summary(runs) -> dict:
    """CPU per frame and per body, ONNX Runtime per run and a sample's CPU, over runs."""
    frames = float(np.mean([len(r[1]) for r in runs]))
    cpu = float(np.mean([r[3] for r in runs]))
    onnx = np.concatenate([r[2] for r in runs])
    return {"cpu_ms_per_frame": cpu / frames * 1e3, "frames": frames, "cpu_s": cpu,
            "onnx_ms_p50": float(np.percentile(onnx, 50)),
            "sample_us": float(np.mean([r[6] for r in runs])) * 1e6}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, help="ONNX model (default: config, else untrained)")
    ap.add_argument("--config", type=Path, help="estimator settings (config/estimator.yaml)")
    ap.add_argument("--take", default=DEFAULT_TAKE, help="mocap file or cmu.tar.xz member")
    ap.add_argument("--imu-hz", type=float, default=60.0)
    ap.add_argument("--tracker-hz", type=float, default=72.0)
    ap.add_argument("--threads", type=int, default=None, help="ONNX intra-op threads")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--paced", type=float, nargs="?", const=0.005, default=None,
                    metavar="PERIOD", help="also replay paced at real time, inputs every "
                    "PERIOD s (default 0.005), rounds alternating with the back-to-back ones")
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    args = ap.parse_args(argv)

    settings = load_estimator_settings(args.config)
    if args.threads is not None:
        settings.threads = args.threads
    tmp = tempfile.TemporaryDirectory()
    model, model_note = args.model, "given"
    if model is None:
        model = settings.model_path()
        model_note = "configured"
        if not model.is_file():
            try:
                model = untrained_model(Path(tmp.name) / "untrained.onnx")
            except ImportError:
                raise SystemExit(f"no model at {settings.model_path()} and no torch to build "
                                 "an untrained one: pass --model") from None
            model_note = "untrained, configured architecture"
    take = load(args.take)
    synth = load_settings()
    imu, table = events(take, synth, args.imu_hz, args.tracker_hz, args.seed,
                        settings.inputs.acceleration)
    duration = float(imu.times[-1] - imu.times[0])

    if args.paced is not None and not args.paced > 0:
        ap.error("--paced: the period must be > 0 s")
    replay_once(settings, model, table)                  # warm-up, not counted
    runs, paced = [], []
    for _ in range(args.repeat):
        runs.append(replay_once(settings, model, table))
        if args.paced:
            paced.append(replay_once(settings, model, table, args.paced))
    est = runs[-1][0]
    proc = np.concatenate([r[1] for r in runs])
    onnx_ms = np.concatenate([r[2] for r in runs])
    cpu = float(np.mean([r[3] for r in runs]))
    frames = float(np.mean([len(r[1]) for r in runs]))
    per_body = cpu / duration                                # cores per body
    cores = os.cpu_count() or 1
    lookahead_ms = est.lookahead_s * 1e3
    out = {
        "machine": f"{platform.processor() or platform.machine()}, {cores} cores, "
                   f"{platform.python_implementation()} {platform.python_version()}",
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "model": str(model), "model_kind": model_note,
        "variant": est.model_info.get("variant"), "onnx_threads": settings.threads,
        "take": take.take_id, "duration_s": duration,
        "imu_hz": args.imu_hz, "tracker_hz": args.tracker_hz, "model_hz": settings.rate_hz,
        "pose_frames_per_run": frames, "runs": args.repeat,
        "processing_ms": {"p50": float(np.percentile(proc, 50)),
                          "p99": float(np.percentile(proc, 99)), "max": float(proc.max())},
        "onnx_ms": {"p50": float(np.percentile(onnx_ms, 50)),
                    "p99": float(np.percentile(onnx_ms, 99))},
        "lookahead_ms": lookahead_ms,
        "latency_ms_p50": lookahead_ms + float(np.percentile(proc, 50)),
        "cpu_ms_per_frame": cpu / frames * 1e3,
        "cpu_cores_per_body": per_body,
        "bodies_per_core": 1.0 / per_body,
        "bodies_per_machine": cores / per_body,
        "calibration_ok": bool(est.calibration and est.calibration.ok),
    }
    p, o = out["processing_ms"], out["onnx_ms"]
    print(f"machine: {out['machine']} (load {out['load_average']:.2f})")
    print(f"model: {model} ({model_note}, variant {out['variant']}), ONNX threads "
          f"{settings.threads}")
    print(f"input: {take.take_id}, {duration:.1f} s; 6 IMUs at {args.imu_hz:g} Hz + tracker at "
          f"{args.tracker_hz:g} Hz -> model clock {settings.rate_hz:g} Hz; {args.repeat} runs")
    print(f"processing latency per frame: p50 {p['p50']:.2f} ms  p99 {p['p99']:.2f} ms  "
          f"max {p['max']:.2f} ms (newest sample -> pose)")
    print(f"  of which ONNX Runtime:        p50 {o['p50']:.2f} ms  p99 {o['p99']:.2f} ms")
    print(f"pose latency (lookahead {lookahead_ms:.0f} ms + processing): "
          f"p50 {out['latency_ms_p50']:.1f} ms")
    print(f"CPU: {out['cpu_ms_per_frame']:.2f} ms per model frame, "
          f"{100 * per_body:.1f} % of one core per body -> about "
          f"{out['bodies_per_core']:.0f} bodies per core, {out['bodies_per_machine']:.0f} on "
          f"this {cores}-core machine (estimate)")
    if paced:
        ways = {"back to back": summary(runs), "paced": summary(paced)}
        out["paced"] = {"period_s": args.paced, **ways}
        print(f"paced at real time, inputs every {args.paced * 1e3:g} ms ({len(paced)} runs, "
              "alternating with the back-to-back ones):")
        for name, w in ways.items():
            print(f"  {name:12s}: {w['cpu_ms_per_frame']:.2f} ms CPU per frame "
                  f"({100 * w['cpu_s'] / duration:.1f} % of one core), ONNX Runtime p50 "
                  f"{w['onnx_ms_p50']:.2f} ms a run, a sample that completes no frame "
                  f"{w['sample_us']:.0f} us")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
