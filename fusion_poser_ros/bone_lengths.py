"""A user's bones from a tape measure: a few lengths put onto a skeleton.

A bone file (``body_model.load_bone_offsets``) gives every joint's offset, which nobody
measures on a person. What a tape measures are the long bones, the two widths and the
torso; these lengths (metres) are set on a skeleton here, every other offset (the
clavicles' shape, the spine's split into segments, hands and feet) kept as it was. Both
sides get the same length (a body and its mirror image alike). The lengths are those of
the skeleton's joints (docs/ros.md, "A tape measure"):

- ``upper_arm``: shoulder joint to elbow, ``forearm``: elbow to wrist;
- ``thigh``: hip joint to knee, ``shank``: knee to ankle;
- ``shoulder_width``: between the two shoulder joints, ``hip_width``: between the two hip
  joints (sideways, standing);
- ``torso``: hips joint to neck joint, straight (the spine's bones scaled alike, so a
  spine that leans keeps its lean); ``neck``: neck joint to head joint.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from . import skeleton
from .body_model import rest_positions

_J = skeleton.JOINT_INDEX
# A length: the offset of these joints (from their parents).
BONES: dict[str, tuple[str, ...]] = {
    "upper_arm": ("LeftForeArm", "RightForeArm"),
    "forearm": ("LeftHand", "RightHand"),
    "thigh": ("LeftLeg", "RightLeg"),
    "shank": ("LeftFoot", "RightFoot"),
    "neck": ("Head",),
}
# A width: the sideways distance between these two joints, set by their own offsets.
WIDTHS: dict[str, tuple[str, str]] = {
    "shoulder_width": ("LeftArm", "RightArm"),
    "hip_width": ("LeftUpLeg", "RightUpLeg"),
}
SPINE = ("Spine", "Spine1", "Neck")
# What a person's measurement can be (m); outside it is a typo or another unit.
RANGES: dict[str, tuple[float, float]] = {
    "upper_arm": (0.15, 0.50), "forearm": (0.12, 0.45), "thigh": (0.25, 0.65),
    "shank": (0.25, 0.65), "neck": (0.04, 0.30), "shoulder_width": (0.15, 0.60),
    "hip_width": (0.08, 0.45), "torso": (0.25, 0.90),
}
NAMES = tuple(RANGES)
# What a user should measure: the long bones and the two widths. A person's torso and
# neck curve, and the network's own reading of them was better on the validation split's
# HDM05 actors (56.9 mm against 60.1 with the lab skeletons' torso and neck set); on the
# test split these six alone gave 60.4 mm of source mean against 60.6 with all eight and
# 62.7 with none (docs/results.md, "A tape measure").
TAPE = ("upper_arm", "forearm", "thigh", "shank", "shoulder_width", "hip_width")


def checked(lengths: Mapping[str, float], where: str = "bone_lengths") -> dict[str, float]:
    """The lengths as floats; ValueError naming the entry for an unknown name or a value
    that is not a person's (RANGES)."""
    out = {}
    for name, value in lengths.items():
        if name not in RANGES:
            raise ValueError(f"{where}.{name}: unknown length (known: {', '.join(NAMES)})")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{where}.{name}: expected metres, got {value!r}") from None
        lo, hi = RANGES[name]
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{where}.{name}: {value!r} m is not a person's "
                             f"({lo:g}-{hi:g} m)")
        out[name] = v
    return out


def measure(bones: np.ndarray, names=NAMES) -> dict[str, float]:
    """The lengths ``names`` of ``bones`` (21, 3), both sides averaged: what a tape gives."""
    b = np.asarray(bones, dtype=np.float64)
    p = rest_positions(b)
    out = {n: float(np.mean([np.linalg.norm(b[_J[j]]) for j in js])) for n, js in BONES.items()}
    for n, (left, right) in WIDTHS.items():
        out[n] = float(abs(p[_J[left], 1] - p[_J[right], 1]))
    out["torso"] = float(np.linalg.norm(p[_J["Neck"]] - p[_J["Hips"]]))
    return {n: out[n] for n in names}


def with_lengths(bones: np.ndarray, lengths: Mapping[str, float]) -> np.ndarray:
    """``bones`` (21, 3) with the given lengths (``checked``); each bone keeps its
    direction, each width moves its two joints sideways, the torso scales the spine's
    bones alike. ValueError for a skeleton that cannot take them (a zero-length bone or
    spine)."""
    want = checked(lengths)
    b = np.array(bones, dtype=np.float64)
    for name, joints in BONES.items():
        if name in want:
            for j in joints:
                n = np.linalg.norm(b[_J[j]])
                if n < 1e-6:
                    raise ValueError(f"bone_lengths.{name}: the skeleton's {j} has no length")
                b[_J[j]] *= want[name] / n
    if "torso" in want:
        p = rest_positions(b)
        spine = np.linalg.norm(p[_J["Neck"]] - p[_J["Hips"]])
        if spine < 1e-3:
            raise ValueError("bone_lengths.torso: the skeleton's spine has no length")
        for j in SPINE:
            b[_J[j]] *= want["torso"] / spine
    p = rest_positions(b)
    for name, (left, right) in WIDTHS.items():
        if name in want:
            half = (want[name] - abs(p[_J[left], 1] - p[_J[right], 1])) / 2
            sign = 1.0 if p[_J[left], 1] >= p[_J[right], 1] else -1.0
            b[_J[left], 1] += sign * half
            b[_J[right], 1] -= sign * half
    return b
