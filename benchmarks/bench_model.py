"""Model speed: ONNX Runtime latency per window, batch throughput, training throughput.

    .venv/bin/python benchmarks/bench_model.py [--variant low_latency] [--ckpt A.pt B.pt]
        [--ensemble 3]

Measures the default variant of config/train.yaml and one chosen variant side by side in
one run, on this machine:
- latency of one window (batch 1) on ONE intra-op thread, ONNX Runtime CPU: p50, p99 (ms);
  the goal is p50 <= 1 ms. One window is one output frame, so this is the per-frame cost.
- batch throughput (frames/s): batches of --batch windows, one thread and all threads.
- training throughput (windows/s): forward + backward + Adam step on batches of the
  config's batch size, torch on --train-threads threads.
- with --ensemble N: latency of an N-member ensemble of each variant as ``export.Ensemble``
  (every member its own operations) and as ``grouped_ensemble.GroupedEnsemble`` (what
  ``fusion-poser export A B C`` writes), one window and two (mirror averaging),
  alternating in rounds so that both see the same machine.
Weights do not change the timing: without --ckpt the networks are freshly initialised
from the config. Numbers only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from fusion_poser_ros.model import export as E
from fusion_poser_ros.model import settings as S
from fusion_poser_ros.model.grouped_ensemble import GroupedEnsemble
from fusion_poser_ros.model.networks import build_model, count_parameters
from fusion_poser_ros.model.train import losses, model_from_checkpoint

STORED = [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6]


def _model(variant: str, config: Path, ckpt: Path | None):
    if ckpt is not None:
        model, c = model_from_checkpoint(ckpt)
        return model, S.from_plain(c["config"])
    settings = S.load_settings(config, {"variant": variant})
    torch.manual_seed(0)
    return build_model(settings, STORED).eval(), settings


def _feeds(model, batch: int) -> dict:
    args = E.example_inputs(model, batch)
    names = E.INPUT_NAMES
    return {n: a.numpy() for n, a in zip(names, args, strict=False)}


def latency(sess, feeds: dict, runs: int) -> tuple[float, float]:
    for _ in range(min(200, runs)):
        sess.run(None, feeds)
    t = np.empty(runs)
    for i in range(runs):
        t0 = time.perf_counter()
        sess.run(None, feeds)
        t[i] = time.perf_counter() - t0
    return float(np.percentile(t, 50) * 1e3), float(np.percentile(t, 99) * 1e3)


def throughput(sess, feeds: dict, seconds: float = 2.0) -> float:
    n = next(iter(feeds.values())).shape[0]
    sess.run(None, feeds)
    done, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        sess.run(None, feeds)
        done += n
    return done / (time.perf_counter() - t0)


def train_throughput(model, settings, steps: int, threads: int) -> float:
    torch.set_num_threads(threads)
    model = model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    bs = settings.batch_size
    args = E.example_inputs(model, bs)
    g = torch.Generator().manual_seed(1)
    batch = {"positions": 0.3 * torch.randn(bs, 21, 3, generator=g),
             "root_velocity": torch.randn(bs, 2, generator=g),
             "rotations": torch.eye(3).expand(bs, 21, 3, 3).contiguous()}
    times = []
    for i in range(steps + 2):
        t0 = time.perf_counter()
        loss, _ = losses(model(*args), batch, settings)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    model.eval()
    return bs / float(np.median(times))


def ensemble_latency(name: str, config: Path, members: int, runs: int, rounds: int,
                     tmp: str) -> None:
    """Plain against grouped ensemble, batch 1 and 2, alternating rounds; prints a table."""
    import onnx

    nets = []
    for k in range(members):
        settings = S.load_settings(config, {"variant": name, "seed": k})
        torch.manual_seed(k)
        nets.append(build_model(settings, STORED).eval())
    sessions = {}
    for kind, model in (("plain", E.Ensemble(nets)), ("grouped", GroupedEnsemble(nets))):
        path = Path(tmp) / f"{name}_{kind}.onnx"
        path.write_bytes(E.to_onnx_bytes(model))
        sessions[kind] = (E.onnx_session(path, threads=1),
                          len(onnx.load(str(path)).graph.node))
    times: dict[tuple[str, int], list[tuple[float, float]]] = {}
    for _ in range(rounds):
        for kind, (sess, _n) in sessions.items():
            for batch in (1, 2):
                times.setdefault((kind, batch), []).append(
                    latency(sess, _feeds(nets[0], batch), runs))
    print(f"\n{name}, ensemble of {members}: ONNX Runtime latency p50 / p99 ms (1 thread), "
          f"{rounds} alternating rounds")
    for kind, (_sess, n_nodes) in sessions.items():
        cells = ["; ".join(f"{a:.3f} / {b:.3f}" for a, b in times[(kind, batch)])
                 for batch in (1, 2)]
        print(f"  {kind:8s} {n_nodes:5d} nodes   1 window: {cells[0]}   2 windows: {cells[1]}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", type=Path, default=S.DEFAULT_PATH)
    ap.add_argument("--variant", default="low_latency", help="compared with the default")
    ap.add_argument("--ckpt", type=Path, nargs="*", default=[],
                    help="checkpoints for the default and the chosen variant (optional)")
    ap.add_argument("--runs", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--train-steps", type=int, default=10)
    ap.add_argument("--train-threads", type=int, default=1)
    ap.add_argument("--ensemble", type=int, default=0,
                    help="also time an ensemble of this many members, plain and grouped")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (--ensemble)")
    args = ap.parse_args(argv)

    default = S.load_settings(args.config).variant
    names = [default, args.variant]
    ckpts = list(args.ckpt) + [None] * (2 - len(args.ckpt))
    rows: dict[str, list[str]] = {}
    print(f"host: {platform.machine()} {os.cpu_count()} cores, python {sys.version.split()[0]}"
          f", torch {torch.__version__}, onnxruntime {__import__('onnxruntime').__version__}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, ckpt in zip(names, ckpts, strict=True):
            model, settings = _model(name, args.config, ckpt)
            path = Path(tmp) / f"{name}.onnx"
            path.write_bytes(E.to_onnx_bytes(model))
            one = E.onnx_session(path, threads=1)
            p50, p99 = latency(one, _feeds(model, 1), args.runs)
            fps1 = throughput(one, _feeds(model, args.batch))
            fps_all = throughput(E.onnx_session(path, threads=0), _feeds(model, args.batch))
            wps = train_throughput(model, settings, args.train_steps, args.train_threads)
            look = max(0, max(model.window_offsets)) / 30.0 * 1000
            rows[model.variant] = [
                f"{count_parameters(model):,}", str(model.window), f"{look:.0f}",
                f"{path.stat().st_size / 1e6:.2f}", f"{p50:.3f}", f"{p99:.3f}",
                f"{fps1:,.0f}", f"{fps_all:,.0f}", f"{wps:,.0f}"]
    labels = ["parameters", "window frames", "lookahead ms (30 Hz)", "onnx MB",
              "latency p50 ms (1 thread)", "latency p99 ms (1 thread)",
              f"batch {args.batch} frames/s (1 thread)", f"batch {args.batch} frames/s (all)",
              f"training windows/s ({args.train_threads} thread)"]
    width = max(len(s) for s in labels) + 2
    print("".ljust(width) + "".join(v.rjust(16) for v in rows))
    for i, label in enumerate(labels):
        print(label.ljust(width) + "".join(r[i].rjust(16) for r in rows.values()))
    if args.ensemble > 1:
        with tempfile.TemporaryDirectory() as tmp:
            for name in names:
                ensemble_latency(name, args.config, args.ensemble, args.runs // 2,
                                 args.rounds, tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
