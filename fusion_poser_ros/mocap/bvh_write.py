"""BVH writer: a motion of the 21-joint skeleton as a BVH file for animation tools.

No ROS import. ``export_motion`` is the whole path from an estimate (positions and
orientations per frame, tracking frame) to a file; ``fit_to_skeleton`` and ``bvh_text`` are
its two steps.

The skeleton. A BVH file has one fixed skeleton (an OFFSET per joint) and per frame the
root position and every joint's local rotation, so FK of the file is rigid. The network
predicts positions and orientations separately, and its bone lengths vary from frame to
frame (about 1-5 cm standard deviation per bone on a held-out CMU take), so no fixed
skeleton reproduces every estimated position. ``fit_to_skeleton`` puts the estimate on the
user's bones: the root at the estimated Hips; a joint with one child keeps the estimated
orientation turned by the smallest rotation that points its bone from where the joint is
in the fit at the estimated child (so a child misses its estimate only by the bone-length
difference, which does not add up down the chain); a joint with several children (Hips,
Spine1) takes the rotation that best aligns its bones with the estimated children, the
estimated orientation deciding what they leave free (Spine1's children are nearly
collinear); end joints (head, hands, toes) keep the estimated orientation. FK of the
written file reproduces the fitted positions to float printing precision (micrometres),
and a motion that is rigid to begin with (mocap ground truth) comes out unchanged.

The user's bones: ``bone_offsets`` (21, 3), each joint in its parent's frame as
``body_model`` and the URDF use (a YAML bones file: ``body_model.load_bone_offsets``);
default: the estimate's own median bones (``body_model.bone_offsets_from_positions``).

File conventions (what ``mocap.bvh`` reads back): Y up (the BVH convention; ``up="z"``
writes REP-103 axes as they are), metres (Blender's importer at its default scale 1.0 gives
a life-size armature; ``unit_scale`` metres per file unit, e.g. 0.01 for centimetres).
Y-up axes: file x = the body's left (REP-103 y), file y = up (z), file z = forward (x), the
inverse of ``mocap.bvh.P_YUP_TO_ZUP``, a proper rotation (no mirroring); Blender's default
import (Forward -Z, Up Y) turns it into Blender's Z up. Rotation channels compose
intrinsically in the order listed, per joint the order of ``body_model.EULER_ORDERS``
(chosen so the middle, gimbal-locking axis stays small in real motion) in file axes, in
degrees; the root has Xposition Yposition Zposition first. End Sites: the head's top and
the hand and toe tips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import body_model, skeleton
from .. import rotations as rot
from ..atomic import write_atomic
from .bvh import P_YUP_TO_ZUP

# Weight of each estimated frame axis against a child bone (weight 1) in the several-
# children fit: small, so the bones decide where they can and the orientation fills in
# only what they leave free (the twist about Spine1's nearly collinear children).
ORIENTATION_PRIOR_WEIGHT = 0.1
# End Site offsets (metres, in the joint's frame, along its bone axis): head top, finger
# and toe tips (the URDF's visuals draw the same segments).
END_SITE_M = {"Head": 0.2, "LeftHand": 0.08, "RightHand": 0.08, "LeftToeBase": 0.06,
              "RightToeBase": 0.06}
ROOT_ORDER = "zxy"        # heading outermost, sideways tilt in the middle (body_model)
DECIMALS = 6              # 1e-6 deg and 1e-6 file units: micrometres at body scale
_REP_TO_YUP_AXIS = {"x": "z", "y": "x", "z": "y"}   # REP-103 axis -> file axis (P^T)


@dataclass(frozen=True)
class SkeletonMotion:
    """A rigid motion of the 21-joint skeleton (REP-103 axes, metres)."""

    offsets: np.ndarray          # (21, 3) each joint in its parent's frame
    root_positions: np.ndarray   # (N, 3)
    local_rotations: np.ndarray  # (N, 21, 4) each joint relative to its parent (root: global)
    positions: np.ndarray        # (N, 21, 3) FK of the above
    orientations: np.ndarray     # (N, 21, 4) global


@dataclass(frozen=True)
class BvhExport:
    """What ``export_motion`` wrote."""

    path: Path
    frames: int
    fps: float
    held_frames: int             # model frames without a pose, filled with the one before
    residual_mm_mean: float      # fitted vs estimated joint positions (bone-length mismatch)
    residual_mm_max: float
    motion: SkeletonMotion


def _wahba(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rotations (N, 4) R minimising sum_i w_i |b_i - R a_i|^2 (a, b: (N, K, 3) unit
    vectors, w: (K,)): Kabsch/SVD with the determinant fixed to +1."""
    m = np.einsum("k,nki,nkj->nij", w, b, a)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[:, None]
    return rot.from_matrix(u @ vt)


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-9, v / np.where(n > 1e-9, n, 1.0), fallback)


def fit_to_skeleton(positions: np.ndarray, orientations: np.ndarray,
                    bone_offsets: np.ndarray) -> SkeletonMotion:
    """An estimate (N, 21, 3) positions and (N, 21, 4) global orientations (w, x, y, z) on
    fixed bones (21, 3): the rigid motion closest to it (module doc)."""
    p = np.asarray(positions, dtype=np.float64)
    n, j = p.shape[0], skeleton.NUM_JOINTS
    if p.shape != (n, j, 3) or not np.all(np.isfinite(p)):
        raise ValueError(f"fit_to_skeleton: expected finite (N, {j}, 3) positions, got "
                         f"shape {p.shape}")
    q = np.asarray(orientations, dtype=np.float64)
    if q.shape != (n, j, 4):
        raise ValueError(f"fit_to_skeleton: expected (N, {j}, 4) orientations, got {q.shape}")
    q = rot.normalize(q)
    off = np.asarray(bone_offsets, dtype=np.float64)
    if off.shape != (j, 3) or not np.all(np.isfinite(off)):
        raise ValueError(f"fit_to_skeleton: expected finite ({j}, 3) bone offsets, got "
                         f"shape {off.shape}")
    g = np.empty_like(q)
    fit = np.empty_like(p)
    for k in range(j):
        par = int(skeleton.PARENTS[k])
        fit[:, k] = p[:, 0] if par < 0 else fit[:, par] + rot.rotate(g[:, par], off[k])
        kids = skeleton.children(k)
        if not kids:
            g[:, k] = q[:, k]
        elif len(kids) == 1:
            bone = rot.rotate(q[:, k], off[kids[0]])
            aim = _unit(p[:, kids[0]] - fit[:, k], _unit(bone, bone))
            g[:, k] = rot.multiply(rot.between_vectors(bone, aim), q[:, k])
        else:
            rest = np.stack([_unit(off[c], np.eye(3)[0]) for c in kids]
                            + list(np.eye(3)))                         # (K, 3) joint frame
            est_axes = rot.rotate(q[:, k, None], np.eye(3))            # (N, 3, 3)
            targets = np.stack([_unit(p[:, c] - fit[:, k],
                                      rot.rotate(q[:, k], rest[i]))
                                for i, c in enumerate(kids)], axis=1)
            a = np.broadcast_to(rest, (n,) + rest.shape)
            b = np.concatenate([targets, est_axes], axis=1)
            w = np.array([1.0] * len(kids) + [ORIENTATION_PRIOR_WEIGHT] * 3)
            g[:, k] = _wahba(a, b, w)
    g = rot.canonical(g)
    local = skeleton.local_from_global(g)
    return SkeletonMotion(offsets=off.copy(), root_positions=fit[:, 0].copy(),
                          local_rotations=local, positions=fit, orientations=g)


def channel_order(joint: str, up: str = "y") -> str:
    """Rotation channel axes of a joint in file axes, outermost first, e.g. "YZX"."""
    order = ROOT_ORDER if joint == skeleton.JOINTS[0] else body_model.EULER_ORDERS[joint]
    return "".join(_REP_TO_YUP_AXIS[a] if up == "y" else a for a in order).upper()


def _check_up(up: str, unit_scale: float) -> np.ndarray:
    if up not in ("y", "z"):
        raise ValueError(f"BVH up axis must be 'y' or 'z', not {up!r}")
    if not (math.isfinite(unit_scale) and unit_scale > 0):
        raise ValueError(f"unit_scale must be a positive number of metres, not {unit_scale!r}")
    return P_YUP_TO_ZUP.T if up == "y" else np.eye(3)


def _fmt(v: float) -> str:
    text = f"{v:.{DECIMALS}f}"
    return "0.000000" if text == "-0.000000" else text


def bvh_text(motion: SkeletonMotion, fps: float, up: str = "y", unit_scale: float = 1.0) -> str:
    """The BVH text of a rigid motion (module doc for axes, units and channels)."""
    perm = _check_up(up, unit_scale)                    # v_file = perm @ v_rep
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"BVH frame rate must be positive, not {fps!r}")
    n = motion.local_rotations.shape[0]
    if n == 0:
        raise ValueError("no frames to write")
    off = motion.offsets @ perm.T / unit_scale
    root = motion.root_positions @ perm.T / unit_scale
    local = motion.local_rotations
    local = np.concatenate([local[..., :1], local[..., 1:] @ perm.T], axis=-1)
    mats = rot.to_matrix(local)

    lines = ["HIERARCHY"]
    columns: list[np.ndarray] = [root]

    def write(k: int, depth: int) -> None:
        name = skeleton.JOINTS[k]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if k == 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {' '.join(_fmt(v) for v in (off[k] if k else 0 * off[k]))}")
        order = channel_order(name, up)
        rot_channels = " ".join(f"{a}rotation" for a in order)
        if k == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rot_channels}")
        angles = body_model.euler_from_matrix(mats[:, k], order.lower())
        # Each angle is defined modulo 360 deg on its own: unwrap so that keyframe
        # interpolation in an animation tool never spins the long way round.
        columns.append(np.degrees(np.unwrap(angles, axis=0)))
        kids = skeleton.children(k)
        for c in kids:
            write(c, depth + 1)
        if not kids:
            axis = np.asarray(skeleton.BONE_AXIS[name], dtype=np.float64)
            tip = perm @ (END_SITE_M.get(name, 0.05) * axis) / unit_scale
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {' '.join(_fmt(v) for v in tip)}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    write(0, 0)
    data = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / fps:.9f}"]
    lines += [" ".join(_fmt(v) for v in row) for row in data]
    return "\n".join(lines) + "\n"


def on_clock(frames: np.ndarray, *arrays: np.ndarray) -> tuple[int, list[np.ndarray]]:
    """Arrays of poses at model frames ``frames`` (increasing ints, gaps where there was
    no pose) on every frame from the first to the last, a gap holding the pose before it.
    Returns (held frame count, arrays)."""
    f = np.asarray(frames, dtype=np.int64)
    if f.ndim != 1 or f.size == 0:
        raise ValueError("no poses to export")
    if np.any(np.diff(f) <= 0):
        raise ValueError("pose frames must be strictly increasing")
    full = np.arange(f[0], f[-1] + 1)
    src = np.searchsorted(f, full, side="right") - 1          # the latest pose at or before
    return int(full.size - f.size), [np.asarray(a)[src] for a in arrays]


def export_motion(path: str | Path, positions: np.ndarray, orientations: np.ndarray,
                  fps: float, frames: np.ndarray | None = None,
                  bone_offsets: np.ndarray | None = None, up: str = "y",
                  unit_scale: float = 1.0) -> BvhExport:
    """Write an estimate as BVH on the user's bones (module doc).

    positions (N, 21, 3), orientations (N, 21, 4) (w, x, y, z) in the tracking frame;
    frames: their model frame numbers (default 0..N-1; gaps are held); bone_offsets
    (21, 3): default the estimate's median bones.
    """
    p = np.asarray(positions, dtype=np.float64)
    q = np.asarray(orientations, dtype=np.float64)
    if p.ndim != 3 or p.shape[0] == 0:
        raise ValueError(f"no poses to export (positions of shape {p.shape})")
    held, (p, q) = on_clock(np.arange(p.shape[0]) if frames is None else frames, p, q)
    off = (body_model.bone_offsets_from_positions(p, q) if bone_offsets is None
           else np.asarray(bone_offsets, dtype=np.float64))
    motion = fit_to_skeleton(p, q, off)
    text = bvh_text(motion, fps, up, unit_scale)
    out = Path(path)
    if out.parent and not out.parent.exists():
        raise FileNotFoundError(f"{out}: folder {out.parent} does not exist")
    write_atomic(out, text, mkdir=False)
    err = np.linalg.norm(motion.positions - p, axis=-1) * 1e3
    return BvhExport(path=out, frames=int(p.shape[0]), fps=float(fps), held_frames=held,
                     residual_mm_mean=float(err.mean()), residual_mm_max=float(err.max()),
                     motion=motion)
