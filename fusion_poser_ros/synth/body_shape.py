"""Other bodies from one take: the same motion on a skeleton with other bone lengths.

All 1294 Bandai files share one skeleton, so without this 80 % of the training windows
show one body, and the model learns that body's proportions (a person with 12-15 % longer
limbs gets a 7-13 % worse pose). ``reshape`` keeps every joint's global orientation and
rebuilds positions by forward kinematics on scaled bones; the root trajectory scales with
the legs (stride and pelvis height follow leg length), so feet stay on the floor and the
body's speed stays plausible. Sensors and targets are then synthesized from the new take
as from any other, so inputs and targets agree exactly.

Proportions (``sample_factors``): one overall size factor and one factor per bone group,
each log-normal, left and right alike. Anthropometric surveys give a stature standard
deviation of about 4 % within one sex and 7 % across both, and segment-to-stature ratios
vary by about 3-5 % (Drillis & Contini 1966; NASA-STD-3000 vol. I sec. 3); the defaults in
``config/synth.yaml`` stay within that range.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import skeleton
from ..take import Take

# Bumped when ``reshape`` changes what it makes (the extra bodies' shards are redone).
VERSION = 2

# Bone groups: the joints whose offset (the bone from the parent to that joint) scales.
BONE_GROUPS: dict[str, tuple[str, ...]] = {
    "legs": ("LeftLeg", "LeftFoot", "RightLeg", "RightFoot"),        # thigh, shank
    "feet": ("LeftToeBase", "RightToeBase"),
    "hips": ("LeftUpLeg", "RightUpLeg"),                              # hip width
    "torso": ("Spine", "Spine1", "Neck"),                             # pelvis to neck
    "head": ("Head",),                                                # neck to head
    "shoulders": ("LeftShoulder", "RightShoulder", "LeftArm", "RightArm"),
    "arms": ("LeftForeArm", "LeftHand", "RightForeArm", "RightHand"),  # upper arm, forearm
}


def sample_factors(rng: np.random.Generator, size_std: float,
                   proportion_std: float) -> dict[str, float]:
    """One random body: ``size`` for the whole skeleton and one factor per group."""
    out = {"size": float(np.exp(rng.normal(0.0, size_std)))}
    for group in BONE_GROUPS:
        out[group] = float(np.exp(rng.normal(0.0, proportion_std)))
    return out


def joint_scales(factors: dict[str, float]) -> np.ndarray:
    """(21,) scale of each joint's offset: overall size times its group's factor."""
    unknown = set(factors) - set(BONE_GROUPS) - {"size"}
    if unknown:
        raise ValueError(f"unknown bone groups {sorted(unknown)} (known: size, "
                         f"{', '.join(BONE_GROUPS)})")
    scales = np.full(skeleton.NUM_JOINTS, factors.get("size", 1.0))
    for group, joints in BONE_GROUPS.items():
        for j in joints:
            scales[skeleton.JOINT_INDEX[j]] *= factors.get(group, 1.0)
    return scales


def rest_posture_height(offsets: np.ndarray) -> float:
    """Head above the lower ankle in the T-pose (identity rotations): the body's height in
    the data README's posture-height sense."""
    zero = np.zeros((1, skeleton.NUM_JOINTS, 4))
    zero[..., 0] = 1.0
    p = skeleton.positions_from_global(zero, offsets, np.zeros((1, 3)))[0]
    ankles = [skeleton.JOINT_INDEX["LeftFoot"], skeleton.JOINT_INDEX["RightFoot"]]
    return float(p[skeleton.JOINT_INDEX["Head"], 2] - p[ankles, 2].min())


def sample_speed(rng: np.random.Generator, speed_min: float, speed_max: float) -> float:
    """A playback speed, log-uniform in [speed_min, speed_max] (1.0 when they are equal,
    drawing nothing, so that takes without a time warp keep their random streams)."""
    if speed_min == speed_max:
        return float(speed_min)
    return float(np.exp(rng.uniform(np.log(speed_min), np.log(speed_max))))


def time_warp(take: Take, speed: float) -> Take:
    """The same motion played ``speed`` times as fast: every frame ``speed`` times sooner
    (velocities scale by speed, accelerations by its square; poses and bodies unchanged)."""
    if speed == 1.0:
        return take
    return replace(take, fps=take.fps * speed, meta=dict(take.meta, speed=round(speed, 4)))


def reshape(take: Take, factors: dict[str, float]) -> tuple[Take, float]:
    """The take on a body with scaled bones, and the ratio of its rest height to the
    original's (standing heights scale by it).

    Each joint is placed at its new parent plus its own bone vector *as recorded*, scaled:
    not FK of the rotations with scaled offsets. Where the source spine has more segments
    than the 21-joint one (CMU, HDM05: FK misses the file's joints by 15-38 mm on average)
    FK targets would teach the network another convention than the recorded bodies' (it
    made HDM05 validation 15 % worse); for Bandai the two are the same.
    """
    scales = joint_scales(factors)
    offsets = take.offsets * scales[:, None]
    # Pelvis height and stride follow leg length (thigh + shank).
    legs = [skeleton.JOINT_INDEX[j] for j in ("LeftLeg", "LeftFoot")]
    leg_scale = float(np.linalg.norm(offsets[legs], axis=-1).sum()
                      / np.linalg.norm(take.offsets[legs], axis=-1).sum())
    positions = np.empty_like(take.positions)
    positions[:, 0] = take.positions[:, 0] * leg_scale
    for j in range(1, skeleton.NUM_JOINTS):      # parents precede their children
        p = skeleton.PARENTS[j]
        positions[:, j] = positions[:, p] + scales[j] * (take.positions[:, j]
                                                         - take.positions[:, p])
    ratio = rest_posture_height(offsets) / rest_posture_height(take.offsets)
    meta = dict(take.meta, body_shape={k: round(v, 4) for k, v in factors.items()},
                height_ratio=ratio)
    return replace(take, positions=positions, offsets=offsets, meta=meta), ratio
