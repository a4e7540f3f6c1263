"""How far apart the body frame's input and target headings are, by eq. 9's definition.

The inputs are turned into T(t) by the heading of the calibrated pelvis IMU, the targets
by the recorded pelvis's (``bodyframe.body_frame_features``); what lies between them is
the rig's heading error, which the network cannot see. This prints that angle for each
definition in ``bodyframe.HEADINGS``, over the CMU and HDM05 takes of the given split
parts synthesised with sensor errors, grouped by how far the recorded pelvis is tipped
over (the length of its forward axis projected on the ground: 1 upright, 0 lying).

    .venv/bin/python tools/heading_mismatch.py [--parts val test] [--noise realistic]
"""

from __future__ import annotations

import argparse

import numpy as np

from fusion_poser_ros import bodyframe as bf
from fusion_poser_ros import rotations as rot
from fusion_poser_ros.mocap.sources import discover, load_take
from fusion_poser_ros.paths import data_dir
from fusion_poser_ros.progress import progress
from fusion_poser_ros.split import read_split
from fusion_poser_ros.synth import noise, sensors
from fusion_poser_ros.synth.settings import load_settings

BINS = ((0.0, 0.25), (0.25, 0.5), (0.5, 0.8), (0.8, 1.01))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", default=["val", "test"])
    ap.add_argument("--noise", default="realistic")
    ap.add_argument("--sources", nargs="+", default=["cmu", "hdm05"])
    args = ap.parse_args(argv)
    settings = load_settings()
    split = read_split()
    refs = [r for r in discover(data_dir()) if split.get(r.take_id) in args.parts
            and r.source in args.sources]
    rows = []
    for ref in progress(refs, desc="takes", unit="take"):
        take = load_take(ref)
        streams = sensors.synthesize(take, settings, args.noise, noise.rng_for(0, take.take_id))
        pelvis = bf.stream_calibration(streams, settings.calibration_s).bones(
            streams.orientation)[:, bf.PELVIS]
        root = streams.truth.rotations[:, 0]
        fwd = rot.rotate(root, np.array([1.0, 0.0, 0.0]))
        apart = [np.abs(np.angle(np.exp(1j * (bf.root_heading(pelvis, h)
                                              - bf.root_heading(root, h)))))
                 for h in bf.HEADINGS]
        rows.append(np.stack([np.hypot(fwd[:, 0], fwd[:, 1]), *apart], axis=1))
    a = np.concatenate(rows)
    print(f"{len(refs)} takes ({', '.join(args.sources)}; {', '.join(args.parts)}), "
          f"noise {args.noise}: input against target heading, deg, median / p90")
    print("pelvis forward axis on the ground | frames | " + " | ".join(bf.HEADINGS))
    for lo, hi in BINS:
        m = (a[:, 0] >= lo) & (a[:, 0] < hi)
        if m.any():
            cells = [f"{np.degrees(np.median(a[m, k])):.1f} / "
                     f"{np.degrees(np.percentile(a[m, k], 90)):.1f}"
                     for k in range(1, a.shape[1])]
            print(f"{lo:.2f}-{min(hi, 1.0):.2f} | {int(m.sum())} | " + " | ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
