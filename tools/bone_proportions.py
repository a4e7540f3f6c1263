"""Each lab's and person's skeleton as the targets carry it: bone lengths between the 21
joints, shoulder and hip width, over the standing height, from the synthesised shards.

Bones are rigid, so each take's median over frames is its skeleton; the table is the
median over a person's takes (Bandai: one row per dataset, one body). Where two labs
differ far more than two people do, the joints sit at other points of the body for the
same names: a convention the network cannot read from the sensors.

    .venv/bin/python tools/bone_proportions.py [--shards out/shards] [--parts train val test]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from fusion_poser_ros.skeleton import JOINT_INDEX, PARENTS

COLUMNS: tuple[tuple[str, str, str], ...] = (   # label, joint, other end (its parent if "")
    ("hips-spine", "Spine", ""), ("spine-chest", "Spine1", ""), ("chest-neck", "Neck", ""),
    ("neck-head", "Head", ""), ("clavicle", "LeftArm", ""), ("upper arm", "LeftForeArm", ""),
    ("forearm", "LeftHand", ""), ("hips-hip joint", "LeftUpLeg", ""),
    ("thigh", "LeftLeg", ""), ("shank", "LeftFoot", ""),
    ("shoulder width", "LeftArm", "RightArm"), ("hip width", "LeftUpLeg", "RightUpLeg"),
)


def take_row(positions: np.ndarray, height: float) -> np.ndarray:
    out = []
    for _, joint, other in COLUMNS:
        j = JOINT_INDEX[joint]
        k = JOINT_INDEX[other] if other else int(PARENTS[j])
        out.append(np.median(np.linalg.norm(positions[:, j] - positions[:, k], axis=-1)))
    return np.array(out) / height


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shards", type=Path, default=Path("out/shards"))
    ap.add_argument("--parts", nargs="+", default=["train", "val", "test"])
    args = ap.parse_args(argv)
    rows: dict[str, list[np.ndarray]] = defaultdict(list)
    heights: dict[str, list[float]] = defaultdict(list)
    for part in args.parts:
        for f in sorted((args.shards / part).glob("*.npz")):
            if "__shape" in f.name:          # extra bodies: not a recorded skeleton
                continue
            with np.load(f, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                pos, ph = z["positions"], z["posture_height"]
            if len(pos) < 10:
                continue
            h = float(np.percentile(ph, 95))      # head height standing (posture height)
            who = meta["source"] + (f"/{meta['subject']}" if meta["source"] in ("cmu", "hdm05")
                                    else "")
            rows[f"{who} ({part})"].append(take_row(pos, h))
            heights[f"{who} ({part})"].append(h)
    if not rows:
        print(f"{args.shards}: no shards in {args.parts}", file=sys.stderr)
        return 2
    print("| person (part) | takes | head height m | "
          + " | ".join(c[0] for c in COLUMNS) + " |")
    print("|---|---:|---:|" + "---:|" * len(COLUMNS))
    for who, v in sorted(rows.items()):
        a = np.median(np.array(v), axis=0)
        print(f"| {who} | {len(v)} | {np.median(heights[who]):.2f} | "
              + " | ".join(f"{x:.3f}" for x in a) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
