"""MPJPE and angle error of one `fusion-poser eval` run by motion class and source.

Reads the per-take caches an eval writes (``<eval out>/takes/*.npz``: per-frame errors and
the take's metadata; loaded without pickle) and groups their frames by a motion class
read from the take's name: Bandai's content word, HDM05's motion name, and for CMU the
description in ``cmu/takes.tsv`` of the shared CMU archive.

    .venv/bin/python tools/error_by_motion_class.py out/eval/<run> [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import sys
import tarfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from fusion_poser_ros.evaluation.metrics import source_group

# First match wins: a take that lies down and reaches counts as lying down.
CLASSES: tuple[tuple[str, str], ...] = (
    ("lie down / floor", r"lie|floor|sit"),
    ("squat / bend", r"squat|bend|elbowtoknee|crouch"),
    ("jump / hop", r"jump|hop"),
    ("kick", r"kick"),
    ("run / jog", r"run|jog|dash"),
    ("walk", r"walk|step|sneak|stride|guide"),
    ("arms: reach, raise, wave, throw", r"grab|reach|raise|throw|wave|bye|bow|rotatearms"),
)


def motion_class(text: str) -> str:
    text = text.lower()
    return next((name for name, rx in CLASSES if re.search(rx, text)), "other")


def cmu_descriptions(data: Path) -> dict[str, str]:
    """CMU take number (e.g. 13_30) -> CMU's description, from the shared archive."""
    archive = data / "cmu.tar.xz"
    try:
        with tarfile.open(archive, "r:xz") as tf:
            f = tf.extractfile("cmu/takes.tsv")
            if f is None:
                raise KeyError("cmu/takes.tsv")
            rows = csv.DictReader(io.TextIOWrapper(f, encoding="utf-8"), delimiter="\t")
            return {r["take"]: r["description"] for r in rows}
    except (OSError, KeyError, tarfile.TarError) as e:
        print(f"{archive}: no CMU descriptions ({e}); CMU takes count as 'other'",
              file=sys.stderr)
        return {}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dir", type=Path, help="an eval's output folder (with takes/)")
    ap.add_argument("--data", type=Path, default=Path("../shared/data"))
    args = ap.parse_args(argv)
    files = sorted((args.eval_dir / "takes").glob("*.npz"))
    if not files:
        print(f"{args.eval_dir / 'takes'}: no per-take results", file=sys.stderr)
        return 2
    cmu = cmu_descriptions(args.data)
    groups: dict[tuple[str, str], list] = defaultdict(lambda: [[], [], 0])
    for f in files:
        try:
            with np.load(f, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                mpjpe, angle = z["mpjpe_mm"], z["angle_deg"]
        except (OSError, KeyError, ValueError) as e:
            print(f"{f}: unreadable ({e}); skipped", file=sys.stderr)
            continue
        take_id, source = meta["take_id"], source_group(meta["source"])
        text = cmu.get(take_id.rsplit("/", 1)[-1], "") if source == "cmu" else take_id
        g = groups[(motion_class(text), source)]
        g[0].append(mpjpe)
        g[1].append(angle)
        g[2] += 1
    print("| motion class | source | takes | frames | MPJPE mm | angle deg |")
    print("|---|---|---:|---:|---:|---:|")
    for (cls, src), (m, a, n) in sorted(groups.items()):
        m, a = np.concatenate(m), np.concatenate(a)
        print(f"| {cls} | {src} | {n} | {m.size} | {m.mean():.1f} | {a.mean():.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
