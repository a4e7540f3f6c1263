"""One rigid skeleton per user from the network's two outputs (no ROS).

P1 predicts joint positions and P2 joint orientations, and nothing ties them to one body:
bone lengths drift from frame to frame, and forward kinematics of the rotations through
the URDF (what robot_state_publisher and RViz draw) lands elsewhere than the positions.
Each mode below gives positions that are exactly FK of the returned orientations through
the user's fixed bones, so every published form is the same skeleton:

- ``network``: P1's positions and P2's orientations as predicted (not rigid; for comparison).
- ``fk``: P2's orientations through the bones, the hips where P1 puts them.
- ``fit``: each bone of the chosen groups (``FIT_GROUPS``: the long limb bones, and
  optionally the spine and the pelvis) of P2's pose turned by the smallest rotation that
  points it from its (already fitted) start joint at P1's position of its end joint,
  parents first, then FK. P1 decides where those bones' end joints are, P2 the twist
  about each bone and the other bones (shoulders, head, hands and feet: short bones,
  whose direction from two predicted points is mostly noise), the bones their lengths.
- ``directions``: as ``fit``, but each of those bones takes the direction of P1's own bone
  (P1's end joint minus P1's start joint) instead of the direction from its fitted start
  joint. P1 places joints for the average body of the user's height; with the user's own
  bones (a bone file) a longer upper arm would otherwise aim the forearm at a wrist placed
  for a shorter arm, so the error of one bone's length bends the next bone.

``docs/results.md`` measures MPJPE and angle error of each on the validation split.
"""

from __future__ import annotations

import functools

import numpy as np

from .. import rotations as rot
from .. import skeleton

SKELETON_MODES = ("network", "fk", "fit", "directions")

# Per joint the main child its bone points at (-1: an end segment, orientation kept).
_MAIN_CHILD = np.array([skeleton.JOINT_INDEX.get(skeleton.MAIN_CHILD.get(j, ""), -1)
                        for j in skeleton.JOINTS], dtype=np.int64)


# The bones ``fit`` may point at P1, by group (``skeleton.fit`` in the estimator config).
# Turning every bone instead (``every_bone``; 30 validation takes) gave 1.5 mm less MPJPE
# but 0.9 deg more joint angle error, from the short bones (shoulders, hands, feet).
# ``spine``: where a source's spine has more segments than ours (HDM05, CMU), the truth's
# own rotations through fixed bones miss its upper body by 10-40 mm (tools/rigid_floor.py);
# P1 knows where the joints are.
FIT_GROUPS: dict[str, tuple[int, ...]] = {
    g: tuple(skeleton.JOINT_INDEX[j] for j in names) for g, names in (
        ("arms", ("LeftArm", "LeftForeArm", "RightArm", "RightForeArm")),
        ("legs", ("LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg")),
        ("spine", ("Spine", "Spine1", "Neck")),
        ("pelvis", ("Hips",)))}
FIT_JOINTS = FIT_GROUPS["arms"] + FIT_GROUPS["legs"]


def fit_joints(groups) -> tuple[int, ...]:
    """The joints of ``groups`` (names of FIT_GROUPS), in skeleton order."""
    unknown = sorted(set(groups) - set(FIT_GROUPS))
    if unknown:
        raise ValueError(f"unknown fit group(s) {unknown} (expected {sorted(FIT_GROUPS)})")
    return tuple(sorted({j for g in groups for j in FIT_GROUPS[g]}))


# FK with global orientations needs no chain product: each joint's offset from its parent,
# d[c] = R_parent(c) bones[c], depends on one orientation only, so every position is the
# Hips plus a sum of offsets, one 0/1 matmul: _ANCESTOR[j, c - 1] = 1 where joint c (not
# the root) is j or one of j's ancestors.
_PARENT = skeleton.PARENTS[1:]          # parent of joints 1..20, d's rows


def _ancestors() -> np.ndarray:
    a = np.zeros((skeleton.NUM_JOINTS, skeleton.NUM_JOINTS - 1))
    for j in range(1, skeleton.NUM_JOINTS):
        a[j] = a[skeleton.PARENTS[j]]
        a[j, j - 1] = 1.0
    return a


_ANCESTOR = _ancestors()


def _sum_offsets(d: np.ndarray) -> np.ndarray:
    """_ANCESTOR @ d for offsets d (..., 20, 3): one matmul for a frame, one gemm over all
    frames of a batch (a stacked matmul would be one small BLAS call per frame)."""
    if d.ndim == 2:
        return _ANCESTOR @ d
    return np.moveaxis(np.tensordot(_ANCESTOR, d, axes=(1, -2)), 0, -2)


def _stages(turned_joints) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                            np.ndarray, np.ndarray]]:
    """Turned joints grouped so that one group is a handful of batched operations: the
    stage of a turned joint is the number of turned joints on its path from the root,
    itself included. Turning a joint moves only its descendants, and no joint of a stage
    is another's ancestor, so a stage needs only the fitted positions of earlier ones (as
    parents first, depth by depth). Per stage: (joints turned, their main children, every
    child of a turned joint, that child's parent), children also as rows of d (joint - 1)."""
    turned = np.zeros(skeleton.NUM_JOINTS, dtype=bool)
    turned[np.asarray(turned_joints, dtype=np.int64)] = True
    turned &= _MAIN_CHILD >= 0
    stage = np.zeros(skeleton.NUM_JOINTS, dtype=np.int64)
    for j in range(skeleton.NUM_JOINTS):
        stage[j] = (stage[skeleton.PARENTS[j]] if j else 0) + turned[j]
    out = []
    for s in range(1, int(stage.max()) + 1):
        at = np.flatnonzero(turned & (stage == s))
        kids = np.flatnonzero(np.isin(skeleton.PARENTS, at))
        main = _MAIN_CHILD[at]
        out.append((at, main, main - 1, kids, kids - 1, skeleton.PARENTS[kids]))
    return out


_ALL_STAGES = _stages(np.arange(skeleton.NUM_JOINTS))
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
# (a . b, a x b) from the 9 products a_i b_j (row 3 i + j): one small matmul.
_DOT_CROSS = np.zeros((9, 4))
for _row, _col, _sign in ((0, 0, 1), (4, 0, 1), (8, 0, 1), (5, 1, 1), (7, 1, -1),
                          (6, 2, 1), (2, 2, -1), (1, 3, 1), (3, 3, -1)):
    _DOT_CROSS[_row, _col] = _sign


def _turn_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) of the smallest rotations taking a onto b; identity where b is
    (nearly) zero against a, or a and b are (nearly) opposite (no unique smallest turn).
    Not ``rotations.between_vectors``: that one divides by |b| and picks an axis for
    opposite vectors, where keeping P2's bone is the right answer here."""
    # sqrt(sum(x * x)) is what np.linalg.norm computes, without its per-call overhead.
    na = np.sqrt(np.sum(a * a, axis=-1))
    nb = np.sqrt(np.sum(b * b, axis=-1))
    nanb = na * nb
    o = a[..., :, None] * b[..., None, :]
    q = o.reshape(o.shape[:-2] + (9,)) @ _DOT_CROSS
    q[..., 0] += nanb                              # |a||b| (1 + cos): half-angle form
    ok = (nb > 1e-3 * na) & (q[..., 0] > 1e-3 * nanb)
    q = np.where(ok[..., None], q, _IDENTITY)
    return q / np.sqrt(np.sum(q * q, axis=-1, keepdims=True))


def fk_positions(orientations: np.ndarray, bones: np.ndarray, hips: np.ndarray) -> np.ndarray:
    """Joint positions (..., 21, 3) of global orientations (..., 21, 4) through ``bones``
    (21, 3), each joint in its parent's frame, with the Hips at ``hips`` (..., 3): as
    ``skeleton.positions_from_global``, all offsets in one batched rotation (a live frame
    is small)."""
    q = np.asarray(orientations, dtype=np.float64)
    bones = np.asarray(bones, dtype=np.float64)
    d = rot.rotate(q[..., _PARENT, :], bones[1:])
    return np.asarray(hips, dtype=np.float64)[..., None, :] + _sum_offsets(d)


@functools.cache
def _fit_stages(joints: tuple[int, ...], kept: frozenset[int]) -> list:
    """The stages of ``joints`` without the joints in ``kept`` (their orientations are
    measured), once per set."""
    return _stages([j for j in joints if j not in kept])


def fit_to_positions(orientations: np.ndarray, positions: np.ndarray, bones: np.ndarray,
                     every_bone: bool = False, kept: frozenset[int] = frozenset(),
                     p1_directions: bool = False, joints: tuple[int, ...] = FIT_JOINTS
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(orientations, positions) of the rigid skeleton nearest P1 in bone direction.

    orientations: (..., 21, 4) P2's global orientations; positions: (..., 21, 3) P1's.
    Parents first, each joint of ``joints`` (every joint with a main child if
    ``every_bone``) is turned by the smallest rotation that
    takes its bone (``bones`` of the main child, rotated by the joint's orientation) onto
    the direction from the joint's fitted position to P1's main child; children are placed
    through the turned orientation. A bone whose target is too short (or exactly
    opposite) keeps P2's direction. Joints in ``kept`` are never turned (a bone whose IMU
    measures its orientation: ``skeleton.measured``). ``p1_directions``: the direction is
    P1's own bone, from P1's position of the joint (mode ``directions``).
    """
    q = np.array(orientations, dtype=np.float64)
    p1 = np.asarray(positions, dtype=np.float64)
    bones = np.asarray(bones, dtype=np.float64)
    hips = p1[..., :1, :]
    d = rot.rotate(q[..., _PARENT, :], bones[1:])    # offsets, as in fk_positions
    out = hips + _sum_offsets(d)
    stages = _ALL_STAGES if every_bone else _fit_stages(tuple(joints), frozenset(kept))
    for turned, main, main_row, kids, kid_row, parents in stages:
        # d[main_row] is the turned joint's bone as P2 (and earlier stages) have it.
        start = p1 if p1_directions else out
        turn = _turn_between(d[..., main_row, :], p1[..., main, :] - start[..., turned, :])
        q[..., turned, :] = rot.multiply(turn, q[..., turned, :])
        d[..., kid_row, :] = rot.rotate(q[..., parents, :], bones[kids])
        out = hips + _sum_offsets(d)
    return rot.canonical(q), out


def rigid_pose(mode: str, orientations: np.ndarray, positions: np.ndarray,
               bones: np.ndarray | None, kept: frozenset[int] = frozenset(),
               joints: tuple[int, ...] = FIT_JOINTS) -> tuple[np.ndarray, np.ndarray]:
    """(orientations, positions) for ``mode`` (SKELETON_MODES); ``network`` or no bones
    returns the inputs unchanged. ``joints``: those ``fit`` and ``directions`` may turn
    (``fit_joints``), ``kept``: of those, the ones they do not."""
    if mode == "network" or bones is None:
        return orientations, positions
    if mode == "fk":
        return orientations, fk_positions(orientations, bones, positions[..., 0, :])
    if mode in ("fit", "directions"):
        return fit_to_positions(orientations, positions, bones, kept=kept,
                                p1_directions=mode == "directions", joints=joints)
    raise ValueError(f"unknown skeleton mode {mode!r} (expected one of {SKELETON_MODES})")
