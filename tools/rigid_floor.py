"""How near the published rigid skeleton can come to a source's recorded joints at best.

The estimator publishes FK of orientations through fixed 21-joint bones
(``runtime/rigid_body.py``). Here the recording itself stands in for a perfect network:
P1 = the recorded joint positions, P2 = the recorded joint orientations. What is left
after the rigid fit is what the skeleton cannot represent: a source whose spine has more
segments than ours bends between two of our joints, and no fixed bone follows that. Per
source, MPJPE (mm, the 15 evaluation joints) and joint angle error (deg) of each skeleton
mode and set of fit groups, on the file's own bones (``Take.offsets``) and on each take's
median bone vectors. The angle is against the recorded orientations, which on such a
source are not the directions of its bones: pointing the bones at the joints costs it.

    .venv/bin/python tools/rigid_floor.py [--parts val] [--every 2] [--step 4]
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from fusion_poser_ros import rotations as rot
from fusion_poser_ros import skeleton
from fusion_poser_ros.evaluation import metrics as M
from fusion_poser_ros.mocap.sources import discover, load_take
from fusion_poser_ros.paths import data_dir
from fusion_poser_ros.progress import progress
from fusion_poser_ros.runtime import rigid_body as rb
from fusion_poser_ros.split import read_split

VARIANTS = (("fk", ()), ("fit", ("arms", "legs")), ("fit", ("arms", "legs", "spine")),
            ("fit", ("arms", "legs", "spine", "pelvis")))


def median_bones(take, q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(21, 3) each joint in its parent's frame, the median over the frames."""
    par = skeleton.PARENTS[1:]
    local = rot.rotate(rot.conjugate(q[:, par]), p[:, 1:] - p[:, par])
    return np.vstack([take.offsets[:1], np.median(local, axis=0)])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", default=["val"])
    ap.add_argument("--every", type=int, default=2, help="every Nth take of the parts")
    ap.add_argument("--step", type=int, default=4, help="every Nth frame of a take")
    args = ap.parse_args(argv)
    split = read_split()
    refs = [r for r in discover(data_dir()) if split.get(r.take_id) in args.parts]
    refs = refs[::args.every]
    rows: dict[str, list] = defaultdict(list)
    for ref in progress(refs, desc="takes", unit="take"):
        take = load_take(ref)
        p, q = take.positions[::args.step], take.rotations[::args.step]
        row = []
        for bones in (take.offsets, median_bones(take, q, p)):
            for mode, groups in VARIANTS:
                q_out, out = rb.rigid_pose(mode, q, p, bones, joints=rb.fit_joints(groups))
                row.append((M.mpjpe_mm(out, p), M.angle_deg(q_out, q)))
        rows[M.source_group(take.source)].append(row)
    names = [f"{m}:{','.join(g) or '-'}" for m, g in VARIANTS]
    print(f"{len(refs)} takes of {' '.join(args.parts)}, every {args.step}th frame; "
          "MPJPE mm / angle deg of the rigid skeleton against the recording, P1 and P2 "
          "perfect")
    print(f"{'source':8s} {'takes':>5s} {'bones':7s} " + " ".join(f"{n:>26s}" for n in names))
    for src in sorted(rows):
        a = np.mean(rows[src], axis=0)
        for k, label in enumerate(("file", "median")):
            vals = a[k * len(VARIANTS):(k + 1) * len(VARIANTS)]
            print(f"{src:8s} {len(rows[src]):5d} {label:7s} "
                  + " ".join(f"{f'{v[0]:.1f} / {v[1]:.1f}':>26s}" for v in vals))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
