"""One rigid skeleton per user from the network's two outputs (no ROS).

P1 predicts joint positions and P2 joint orientations, and nothing ties them to one body:
bone lengths drift from frame to frame, and forward kinematics of the rotations through
the URDF (what robot_state_publisher and RViz draw) lands elsewhere than the positions.
Each mode below gives positions that are exactly FK of the returned orientations through
the user's fixed bones, so every published form is the same skeleton:

- ``network``: P1's positions and P2's orientations as predicted (not rigid; for comparison).
- ``fk``: P2's orientations through the bones, the hips where P1 puts them.
- ``fit``: each long limb bone of P2's pose (upper arms, forearms, thighs, shanks) turned
  by the smallest rotation that points it from its (already fitted) start joint at P1's
  position of its end joint, parents first, then FK. P1 decides where elbows, wrists, knees
  and ankles are, P2 the twist about each bone, the torso, shoulders, head, hands and feet
  (short bones, whose direction from two predicted points is mostly noise), the bones
  their lengths.

``docs/results.md`` measures MPJPE and angle error of each on the validation split.
"""

from __future__ import annotations

import numpy as np

from .. import rotations as rot
from .. import skeleton

SKELETON_MODES = ("network", "fk", "fit")

# Per joint the main child its bone points at (-1: an end segment, orientation kept).
_MAIN_CHILD = np.array([skeleton.JOINT_INDEX.get(skeleton.MAIN_CHILD.get(j, ""), -1)
                        for j in skeleton.JOINTS], dtype=np.int64)


# The bones ``fit`` points at P1. Turning every bone instead (``every_bone``; 30 validation
# takes) gave 1.5 mm less MPJPE but 0.9 deg more joint angle error, from the short bones.
FIT_JOINTS = tuple(skeleton.JOINT_INDEX[j] for j in (
    "LeftArm", "LeftForeArm", "RightArm", "RightForeArm",
    "LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"))


def _levels(turned_joints) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per depth of the tree: (joints turned, their main children, every child, its parent)
    so that one level is a handful of batched operations."""
    depth = np.zeros(skeleton.NUM_JOINTS, dtype=np.int64)
    for j in range(1, skeleton.NUM_JOINTS):
        depth[j] = depth[skeleton.PARENTS[j]] + 1
    out = []
    for d in range(int(depth.max())):
        at = np.flatnonzero(depth == d)
        turned = at[(_MAIN_CHILD[at] >= 0) & np.isin(at, turned_joints)]
        kids = np.flatnonzero(depth == d + 1)
        out.append((turned, _MAIN_CHILD[turned], kids, skeleton.PARENTS[kids]))
    return out


_LEVELS = _levels(FIT_JOINTS)
_ALL_LEVELS = _levels(np.arange(skeleton.NUM_JOINTS))


def _turn_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) of the smallest rotations taking a onto b; identity where b is
    (nearly) zero against a, or a and b are (nearly) opposite (no unique smallest turn).
    Not ``rotations.between_vectors``: that one divides by |b| and picks an axis for
    opposite vectors, where keeping P2's bone is the right answer here."""
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    w = na * nb + np.sum(a * b, axis=-1)           # |a||b| (1 + cos): half-angle form
    ok = (nb > 1e-3 * na) & (w > 1e-3 * na * nb)
    q = np.concatenate([w[..., None], rot.cross(a, b)], axis=-1)
    q = np.where(ok[..., None], q, np.array([1.0, 0.0, 0.0, 0.0]))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def fk_positions(orientations: np.ndarray, bones: np.ndarray, hips: np.ndarray) -> np.ndarray:
    """Joint positions (..., 21, 3) of global orientations (..., 21, 4) through ``bones``
    (21, 3), each joint in its parent's frame, with the Hips at ``hips`` (..., 3): as
    ``skeleton.positions_from_global``, one tree depth per step (a live frame is small)."""
    q = np.asarray(orientations, dtype=np.float64)
    bones = np.asarray(bones, dtype=np.float64)
    out = np.empty(q.shape[:-1] + (3,))
    out[..., 0, :] = hips
    for _, _, kids, parents in _LEVELS:
        out[..., kids, :] = out[..., parents, :] + rot.rotate(q[..., parents, :], bones[kids])
    return out


def fit_to_positions(orientations: np.ndarray, positions: np.ndarray, bones: np.ndarray,
                     every_bone: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(orientations, positions) of the rigid skeleton nearest P1 in bone direction.

    orientations: (..., 21, 4) P2's global orientations; positions: (..., 21, 3) P1's.
    Parents first, each joint of ``FIT_JOINTS`` (every joint with a main child if
    ``every_bone``) is turned by the smallest rotation that
    takes its bone (``bones`` of the main child, rotated by the joint's orientation) onto
    the direction from the joint's fitted position to P1's main child; children are placed
    through the turned orientation. A bone whose target is too short (or exactly
    opposite) keeps P2's direction.
    """
    q = np.array(orientations, dtype=np.float64)
    p1 = np.asarray(positions, dtype=np.float64)
    bones = np.asarray(bones, dtype=np.float64)
    out = np.empty_like(p1)
    out[..., 0, :] = p1[..., 0, :]
    for turned, main, kids, parents in (_ALL_LEVELS if every_bone else _LEVELS):
        if len(turned):
            bone = rot.rotate(q[..., turned, :], bones[main])
            turn = _turn_between(bone, p1[..., main, :] - out[..., turned, :])
            q[..., turned, :] = rot.multiply(turn, q[..., turned, :])
        out[..., kids, :] = out[..., parents, :] + rot.rotate(q[..., parents, :], bones[kids])
    return rot.canonical(q), out


def rigid_pose(mode: str, orientations: np.ndarray, positions: np.ndarray,
               bones: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(orientations, positions) for ``mode`` (SKELETON_MODES); ``network`` or no bones
    returns the inputs unchanged."""
    if mode == "network" or bones is None:
        return orientations, positions
    if mode == "fk":
        return orientations, fk_positions(orientations, bones, positions[..., 0, :])
    if mode == "fit":
        return fit_to_positions(orientations, positions, bones)
    raise ValueError(f"unknown skeleton mode {mode!r} (expected one of {SKELETON_MODES})")
