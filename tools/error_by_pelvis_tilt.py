"""MPJPE of one `fusion-poser eval` run by how far the recorded pelvis is tipped over.

Eq. 9 takes the body frame's heading as the yaw of the pelvis: its forward axis projected
on the ground. Lying on the back or front, that axis is nearly vertical and its projection
short, so the heading (and with it every body-frame input and target) swings with small
changes. This groups each source's evaluated frames by the length of that projection (1:
upright, 0: the forward axis vertical) from the recorded pelvis orientation, to see what
such frames cost.

    .venv/bin/python tools/error_by_pelvis_tilt.py out/eval/<run> [--data ../shared/data]

Reads the per-take caches an eval writes (``<eval out>/takes/*.npz``, without pickle) and
each take's mocap file again (the model frame k is the source frame k * fps / 30).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from fusion_poser_ros import rotations as rot
from fusion_poser_ros.evaluation.metrics import source_group
from fusion_poser_ros.mocap.sources import discover, load_take
from fusion_poser_ros.paths import data_dir

BINS = ((0.0, 0.25), (0.25, 0.5), (0.5, 0.8), (0.8, 1.01))
MODEL_RATE_HZ = 30.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="an eval's --out folder")
    ap.add_argument("--data", type=Path, default=None,
                    help="the shared data (default: ../shared/data)")
    args = ap.parse_args(argv)
    caches = sorted((args.run / "takes").glob("*.npz"))
    if not caches:
        print(f"{args.run}/takes: no per-take caches (run fusion-poser eval --out {args.run})",
              file=sys.stderr)
        return 2
    refs = {r.take_id: r for r in discover(args.data or data_dir())}
    rows: dict[str, list[np.ndarray]] = defaultdict(list)
    for f in caches:
        with np.load(f, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            frames, mpjpe, world = z["frames"], z["mpjpe_mm"], z["global_mpjpe_mm"]
        ref = refs.get(meta["take_id"])
        if ref is None:
            print(f"{f.name}: take {meta['take_id']} not in the data; skipped", file=sys.stderr)
            continue
        take = load_take(ref)
        idx = np.clip(np.round(frames * take.fps / MODEL_RATE_HZ).astype(int), 0,
                      take.num_frames - 1)
        fwd = rot.rotate(take.rotations[idx, 0], np.array([1.0, 0.0, 0.0]))
        rows[source_group(meta["source"])].append(
            np.stack([np.hypot(fwd[:, 0], fwd[:, 1]), mpjpe, world], axis=1))
    # MPJPE is in each pose's body frame, whose heading the model's definition (eq. 9)
    # sets; the tracking frame's is the same for every definition.
    print("source | pelvis forward axis on the ground | frames | MPJPE mm | tracking-frame mm")
    for source, parts in sorted(rows.items()):
        a = np.concatenate(parts)
        for lo, hi in BINS:
            m = (a[:, 0] >= lo) & (a[:, 0] < hi)
            err = f"{a[m, 1].mean():.1f} | {a[m, 2].mean():.1f}" if m.any() else "- | -"
            print(f"{source} | {lo:.2f}-{min(hi, 1.0):.2f} | {int(m.sum())} | {err}")
        print(f"{source} | all | {len(a)} | {a[:, 1].mean():.1f} | {a[:, 2].mean():.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
