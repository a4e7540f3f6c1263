"""New motions from two takes: one take's pelvis and legs with another take's upper body.

CMU's worst test takes (jumping jacks, side twists: 45 % of its test frames at ~91 mm) and
HDM05's (elbow to knee) move arms and legs together in ways no training take shows, and
the network learned whole-body motions it has seen. ``upper_body_from`` keeps the lower
take's root, pelvis and legs as recorded and carries the other take's spine, head and
arms over *relative to its pelvis*: each upper joint's orientation and bone vector are
turned by the rotation from the upper take's pelvis to the lower take's, frame by frame,
and each bone keeps the lower take's length, so the result is one body. Sensors and
targets are then synthesized from it as from any take (``synth/shards.py``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .. import rotations as R
from .. import skeleton
from ..take import Take
from . import sensors


def _subtree(root: str) -> tuple[int, ...]:
    out, todo = [], [skeleton.JOINT_INDEX[root]]
    while todo:
        j = todo.pop(0)
        out.append(j)
        todo.extend(skeleton.children(j))
    return tuple(out)       # parents before their children


# Bumped when ``upper_body_from`` changes what it makes (the mixed shards are redone).
VERSION = 1

# The spine and everything it carries: head, shoulders, arms, hands.
UPPER_JOINTS = _subtree("Spine")
# A mix shorter than this (and than the lower take) is not made: a shard needs the 1 s
# calibration and a few windows after it. HDM05's clips are 1-3 s long.
MIN_SECONDS = 1.5


def resample(take: Take, fps: float, frames: int, start_s: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """(frames, 21, 3) positions and (frames, 21, 4) orientations of ``take`` at ``fps``
    from ``start_s`` on: linear in position, slerp in orientation (``sensors``' own)."""
    t = start_s + np.arange(frames) / fps
    if frames < 1 or t[-1] * take.fps > take.num_frames - 1 + 1e-6:
        raise ValueError(f"{take.take_id}: {frames} frames at {fps} Hz from {start_s:.3f} s "
                         f"run past its {take.duration:.3f} s")
    t_src = np.arange(take.num_frames) / take.fps
    return (sensors.linear_at(t_src, take.positions, t),
            sensors.slerp_at(t_src, take.rotations, t))


def _mean_bone_lengths(positions: np.ndarray) -> np.ndarray:
    """(21,) mean distance of each joint from its parent over the take (the root's: 0)."""
    out = np.zeros(skeleton.NUM_JOINTS)
    for j in range(1, skeleton.NUM_JOINTS):
        out[j] = np.linalg.norm(positions[:, j] - positions[:, skeleton.PARENTS[j]],
                                axis=-1).mean()
    return out


def upper_body_from(lower: Take, upper: Take, start_s: float = 0.0) -> Take:
    """``lower``'s root, pelvis and legs with ``upper``'s spine, head and arms from
    ``start_s`` of it on, relative to each take's pelvis; as long as both allow."""
    span = (upper.num_frames - 1) / upper.fps - start_s      # first to last frame, s
    frames = min(lower.num_frames, int(np.floor(span * lower.fps + 1e-6)) + 1)
    if frames < min(lower.num_frames, int(np.ceil(MIN_SECONDS * lower.fps))):
        raise ValueError(f"{upper.take_id} from {start_s:.2f} s covers {frames} frames of "
                         f"{lower.take_id}: under {MIN_SECONDS} s")
    up_pos, up_rot = resample(upper, lower.fps, frames, start_s)
    positions = lower.positions[:frames].copy()
    rotations = lower.rotations[:frames].copy()
    # The rotation taking the upper take's pelvis onto the lower take's, every frame.
    turn = R.multiply(rotations[:, 0], R.conjugate(up_rot[:, 0]))
    ratio = _mean_bone_lengths(lower.positions) / np.maximum(
        _mean_bone_lengths(upper.positions), 1e-6)
    for j in UPPER_JOINTS:
        p = skeleton.PARENTS[j]
        rotations[:, j] = R.normalize(R.multiply(turn, up_rot[:, j]))
        positions[:, j] = positions[:, p] + ratio[j] * R.rotate(turn, up_pos[:, j] - up_pos[:, p])
    meta = dict(lower.meta, upper_body_from=upper.take_id,
                upper_body_start_s=round(float(start_s), 3))
    return replace(lower, positions=positions, rotations=rotations, meta=meta)
