"""The 21-joint skeleton as the ROS world expects it: URDF, JointState angles, TF transforms.

No ROS import: plain numpy and xml, so it runs and is tested anywhere.

URDF layout. The root link ``body_root`` is the Hips bone frame (the estimator publishes TF
tracking -> ``body_<id>/body_root``); a fixed joint puts link ``Hips`` on it at identity,
and every skeleton joint is a link named after it. Each ball joint (every non-root joint)
is three revolute joints in a chain, ``<Joint>_r<a>``, ``<Joint>_r<b>``, ``<Joint>_r<c>``
(axes outermost first, EULER_ORDERS), with two massless intermediate links
``<Joint>_r<a>_link`` and ``<Joint>_r<b>_link``. The first joint's origin is the bone offset
from the parent joint in the parent's frame, so FK through the chain gives
R_child = R_parent Ra(qa) Rb(qb) Rc(qc) and the skeleton FK positions.

Publish a body's joint frames one way only: either TF from ``skeleton_transforms`` (joint to
joint) or JointState through robot_state_publisher (via the intermediate links); both at
once would give every joint frame two parents.
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import rotations as rot
from . import skeleton

ROOT_LINK = "body_root"
ROBOT_NAME = "fusion_poser_body"

# Default bones (metres, each joint in its parent's frame, canonical T-pose): the rounded,
# left-right symmetric mean of the per-source medians of the shared data's retargeted
# skeletons (Bandai 1, CMU, HDM05); about 1.70 m tall, hips 0.97 m above the floor.
_LEFT_SIDE = {
    "LeftShoulder": (0.0, 0.02, 0.13), "LeftArm": (0.0, 0.16, 0.0),
    "LeftForeArm": (0.0, 0.27, 0.0), "LeftHand": (0.0, 0.20, 0.0),
    "LeftUpLeg": (0.02, 0.08, -0.08), "LeftLeg": (0.0, 0.0, -0.40),
    "LeftFoot": (0.0, 0.0, -0.42), "LeftToeBase": (0.13, 0.0, 0.0),
}
_CENTRE = {"Hips": (0.0, 0.0, 0.0), "Spine": (0.0, 0.0, 0.14), "Spine1": (0.0, 0.0, 0.12),
           "Neck": (0.0, 0.0, 0.14), "Head": (0.0, 0.0, 0.15)}


def _default_offsets() -> np.ndarray:
    table = dict(_CENTRE)
    for name, (x, y, z) in _LEFT_SIDE.items():
        table[name] = (x, y, z)
        table["Right" + name[len("Left"):]] = (x, -y, z)   # mirror in the sagittal plane
    return np.array([table[j] for j in skeleton.JOINTS], dtype=np.float64)


DEFAULT_BONE_OFFSETS: np.ndarray = _default_offsets()

# Decomposition of each ball joint into three revolute joints, axes outermost first
# (R = Ra Rb Rc, intrinsic). Gimbal lock is at a middle angle of +-90 deg, so the middle
# axis is the one that stays small in real motion. Measured over 22,838 frames of the
# shared data (Bandai 1, CMU, HDM05 at 10 Hz), share of frames with |middle| > 80 deg:
# - "zxy" (middle x: sideways tilt): 0.00 % for spine, neck, head, hip joints (UpLeg),
#   knees, ankles, toes and elbows; "zyx" would lock on every 90 deg knee bend (3.1 %).
# - upper arms: both swing axes reach 90 deg (arms down, forward, up), so the middle is y,
#   the twist: "zyx" 0.39 % (the best order; "zxy" 6.0 %, "yxz" 2.5 %).
# - clavicles and wrists, "xzy" (middle z): 0.00 % (hands: "zxy" 0.01 %, "zyx" 0.53 %).
# At a lock the orientation is still exact; only the split between outer and inner angle
# jumps.
_ARM_ORDER = "zyx"
_LIMB_END_ORDER = "xzy"
_DEFAULT_ORDER = "zxy"
EULER_ORDERS: dict[str, str] = {
    j: (_ARM_ORDER if j in ("LeftArm", "RightArm")
        else _LIMB_END_ORDER if j in ("LeftShoulder", "RightShoulder", "LeftHand", "RightHand")
        else _DEFAULT_ORDER)
    for j in skeleton.JOINTS[1:]
}

# Skeleton joints with a ball joint (all but the root), in skeleton order.
BALL_JOINTS: tuple[str, ...] = skeleton.JOINTS[1:]
_BALL_INDEX = np.array([skeleton.JOINT_INDEX[j] for j in BALL_JOINTS], dtype=np.int64)
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}

# Visuals: what RViz's RobotModel draws (radii and end segments in metres).
_JOINT_RADIUS = 0.03
_BONE_RADIUS = 0.022
_HEAD_RADIUS = 0.1
_END_SEGMENT = {"LeftHand": 0.08, "RightHand": 0.08, "LeftToeBase": 0.06,
                "RightToeBase": 0.06}
_RGBA = "0.75 0.78 0.82 1"
# URDF needs effort and velocity for revolute joints; this is not a dynamics model.
_EFFORT_NM = 100.0
_VELOCITY_RPS = 30.0


def revolute_joint_names(prefix: str = "") -> list[str]:
    """The revolute joints in JointState order: per ball joint (skeleton order) its three
    axes outermost first, e.g. ``LeftArm_rz, LeftArm_ry, LeftArm_rx``."""
    return [f"{prefix}{j}_r{a}" for j in BALL_JOINTS for a in EULER_ORDERS[j]]


REVOLUTE_JOINTS: tuple[str, ...] = tuple(revolute_joint_names())


# --------------------------------------------------------------------------- angles


def euler_from_matrix(m: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Tait-Bryan angles (..., 3) with R = Ra(q0) Rb(q1) Rc(q2), ``order`` = "abc".

    The inverse of ``rotations.from_euler`` for three distinct axes. Middle angle in
    [-pi/2, pi/2], the others in [-pi, pi]; at gimbal lock the inner angle is set to 0.
    """
    if sorted(order) != ["x", "y", "z"]:
        raise ValueError(f"order must name x, y and z once each, got {order!r}")
    i, j, k = (_AXIS_INDEX[c] for c in order)
    s = 1.0 if (j - i) % 3 == 1 else -1.0       # +1 for cyclic orders (xyz, yzx, zxy)
    m = np.asarray(m, dtype=np.float64)
    return _euler((m[..., i, i], m[..., i, j], m[..., i, k], m[..., k, j], m[..., k, i],
                   m[..., j, j], m[..., j, i]), s)


def _euler(entries: Sequence[np.ndarray] | np.ndarray, s: float | np.ndarray) -> np.ndarray:
    """``euler_from_matrix`` from the 7 entries it reads, m_ii m_ij m_ik m_kj m_ki m_jj m_ji
    (s: +1 for cyclic orders), so that joints of different orders go in one batch."""
    m_ii, m_ij, m_ik, m_kj, m_ki, m_jj, m_ji = entries
    cos_mid = np.hypot(m_ii, m_ij)
    mid = np.arctan2(s * m_ik, cos_mid)
    inner = np.where(cos_mid < 1e-12, 0.0, np.arctan2(-s * m_ij, m_ii))
    # The outer angle from what is left once the inner one is undone: column j of
    # M Rc(inner)^T is Ra(outer) e_j whatever the middle angle, so near gimbal lock (where
    # outer and inner are ill-conditioned apart) the three still reproduce M to rounding.
    cos_in, sin_in = np.cos(inner), s * np.sin(inner)
    col_k = cos_in * m_kj + sin_in * m_ki
    col_j = cos_in * m_jj + sin_in * m_ji
    outer = np.arctan2(s * col_k, col_j)
    return np.stack([outer, mid, inner], axis=-1)


def _ball_entries() -> tuple[np.ndarray, np.ndarray]:
    """Per ball joint the row-major indices of the 7 matrix entries ``_euler`` reads and
    its sign s, for one gather over all joints whatever their Euler order."""
    idx, sign = [], []
    for j in BALL_JOINTS:
        a, b, c = (_AXIS_INDEX[x] for x in EULER_ORDERS[j])
        idx.append([3 * a + a, 3 * a + b, 3 * a + c, 3 * c + b, 3 * c + a, 3 * b + b,
                    3 * b + a])
        sign.append(1.0 if (b - a) % 3 == 1 else -1.0)
    return np.array(idx, dtype=np.int64), np.array(sign)


_BALL_ENTRIES, _BALL_SIGN = _ball_entries()
_BALL_ENTRIES = _BALL_ENTRIES.T                   # entry-major: each entry's 20 joints contiguous
_BALL_ROWS = np.arange(len(BALL_JOINTS))[None, :]
_BALL_PARENTS = skeleton.PARENTS[_BALL_INDEX]
_BONE_NAMES = tuple((skeleton.JOINTS[int(skeleton.PARENTS[c])], skeleton.JOINTS[int(c)])
                    for c in _BALL_INDEX)


def _as_orientations(orientations_wxyz: np.ndarray, what: str) -> np.ndarray:
    q = np.asarray(orientations_wxyz, dtype=np.float64)
    if q.ndim < 2 or q.shape[-2:] != (skeleton.NUM_JOINTS, 4):
        raise ValueError(f"{what}: expected (..., {skeleton.NUM_JOINTS}, 4) quaternions "
                         f"(w, x, y, z), got shape {q.shape}")
    try:
        return rot.normalize(q)
    except ValueError as err:
        raise ValueError(f"{what}: {err}") from None


def joint_state(orientations_wxyz: np.ndarray, prefix: str = ""
                ) -> tuple[list[str], np.ndarray]:
    """Revolute joint names and angles (rad) that reproduce a pose through the URDF.

    orientations_wxyz: (21, 4) or (..., 21, 4) global (or body-frame: any common rotation
    cancels) joint orientations. Angles (..., 60) in ``revolute_joint_names`` order, so
    that FK through the URDF chain gives each joint's orientation relative to its parent,
    R_parent^-1 R_child. The root's orientation is not a joint: it is the TF to body_root.
    """
    q = _as_orientations(orientations_wxyz, "joint_state")
    # R_parent^-1 R_child of the ball joints only (skeleton.local_from_global's product).
    local = rot.multiply(rot.conjugate(q[..., _BALL_PARENTS, :]), q[..., _BALL_INDEX, :])
    m = rot.to_matrix(local).reshape(local.shape[:-1] + (9,))
    e = m[..., _BALL_ROWS, _BALL_ENTRIES]          # (..., 7, 20): all joints in one batch
    angles = _euler(np.moveaxis(e, -2, 0), _BALL_SIGN)
    names = list(REVOLUTE_JOINTS) if not prefix else revolute_joint_names(prefix)
    return names, angles.reshape(q.shape[:-2] + (3 * len(BALL_JOINTS),))


def local_rotations(joint_positions: np.ndarray) -> np.ndarray:
    """Inverse of ``joint_state``: (..., 60) angles -> (..., 21, 4) local rotations (root
    identity), each joint relative to its parent."""
    a = np.asarray(joint_positions, dtype=np.float64)
    if a.shape[-1:] != (3 * len(BALL_JOINTS),):
        raise ValueError(f"expected (..., {3 * len(BALL_JOINTS)}) joint angles, got {a.shape}")
    a = a.reshape(a.shape[:-1] + (len(BALL_JOINTS), 3))
    out = rot.identity(a.shape[:-2] + (skeleton.NUM_JOINTS,))
    for n, j in enumerate(BALL_JOINTS):
        out[..., _BALL_INDEX[n], :] = rot.from_euler(a[..., n, :], EULER_ORDERS[j])
    return out


# --------------------------------------------------------------------------- TF and offsets


def skeleton_transforms(positions: np.ndarray, orientations: np.ndarray
                        ) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """Parent -> child transforms of the 20 bones for TF: (parent, child, translation (3,),
    rotation (w, x, y, z)), parents first.

    translation = R_parent^T (p_child - p_parent), rotation = R_parent^-1 R_child, so a TF
    tree with Hips at (positions[0], orientations[0]) reproduces every given position and
    orientation exactly (whatever the bone lengths). Names are unprefixed joint names.
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (skeleton.NUM_JOINTS, 3) or not np.all(np.isfinite(p)):
        raise ValueError(f"skeleton_transforms: expected finite ({skeleton.NUM_JOINTS}, 3) "
                         f"positions, got shape {p.shape}")
    q = _as_orientations(orientations, "skeleton_transforms")
    if q.shape != (skeleton.NUM_JOINTS, 4):
        raise ValueError(f"skeleton_transforms: one pose only, got {q.shape}")
    inverse = rot.conjugate(q[_BALL_PARENTS])     # R_parent^-1 of every bone at once
    tr = rot.rotate(inverse, p[_BALL_INDEX] - p[_BALL_PARENTS])
    local = rot.multiply(inverse, q[_BALL_INDEX])
    return [(par, child, tr[n], local[n]) for n, (par, child) in enumerate(_BONE_NAMES)]


def bone_offsets_from_positions(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """A user's bones (21, 3) from frames of joint positions (N, 21, 3) and orientations
    (N, 21, 4): per joint the median over frames of R_parent^T (p_child - p_parent).

    Frames with non-finite values are ignored per joint; the root's row is 0.
    """
    p = np.asarray(positions, dtype=np.float64)
    q = np.asarray(orientations, dtype=np.float64)
    j = skeleton.NUM_JOINTS
    if p.ndim != 3 or p.shape[1:] != (j, 3) or q.shape != p.shape[:2] + (4,):
        raise ValueError(f"bone_offsets_from_positions: expected (N, {j}, 3) positions and "
                         f"(N, {j}, 4) orientations, got {p.shape} and {q.shape}")
    parents = skeleton.PARENTS[_BALL_INDEX]
    qp = q[:, parents]
    norm = np.linalg.norm(qp, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        qp = qp / norm
        rel = rot.rotate(rot.conjugate(qp), p[:, _BALL_INDEX] - p[:, parents])
    rel[~np.all(np.isfinite(rel), axis=-1) | (norm[..., 0] < 1e-12)] = np.nan
    missing = np.all(np.isnan(rel[..., 0]), axis=0)
    if np.any(missing):
        names = [BALL_JOINTS[i] for i in np.flatnonzero(missing)]
        raise ValueError(f"bone_offsets_from_positions: no valid frame for {names}")
    out = np.zeros((j, 3))
    out[_BALL_INDEX] = np.nanmedian(rel, axis=0)
    return out


# --------------------------------------------------------------------------- URDF


def _num(v: float) -> str:
    """Shortest round-trip text of a float, so a parsed URDF has the exact offsets."""
    text = repr(float(v) + 0.0)            # + 0.0 turns -0.0 into 0.0
    return text[:-2] if text.endswith(".0") else text


def _vec(v: Sequence[float] | np.ndarray) -> str:
    return " ".join(_num(c) for c in v)


def _short(v: Sequence[float] | np.ndarray) -> str:
    """Visual sizes and placements: micrometres are plenty."""
    return " ".join(_num(round(float(c), 6)) for c in v)


def _rpy_z_onto(direction: np.ndarray) -> np.ndarray:
    """URDF rpy (R = Rz(yaw) Ry(pitch) Rx(roll)) turning +z onto ``direction``
    (cylinders in URDF lie along z)."""
    q = rot.between_vectors(np.array([0.0, 0.0, 1.0]), direction)
    yaw, pitch, roll = euler_from_matrix(rot.to_matrix(q), "zyx")
    return np.array([roll, pitch, yaw])


def _visual(link: ET.Element, material: str, xyz: np.ndarray, rpy: np.ndarray | None,
            shape: str, **size: float) -> None:
    vis = ET.SubElement(link, "visual")
    attrs = {"xyz": _short(xyz), "rpy": _short(rpy if rpy is not None else np.zeros(3))}
    ET.SubElement(vis, "origin", attrs)
    geometry = ET.SubElement(vis, "geometry")
    ET.SubElement(geometry, shape, {k: _short([v]) for k, v in size.items()})
    ET.SubElement(vis, "material", {"name": material})


def _bone_visual(link: ET.Element, material: str, vector: np.ndarray) -> None:
    """A cylinder from the link's origin to ``vector`` (skipped for a zero-length bone)."""
    length = float(np.linalg.norm(vector))
    if length < 1e-6:
        return
    _visual(link, material, 0.5 * vector, _rpy_z_onto(vector), "cylinder",
            radius=_BONE_RADIUS, length=length)


def _skeleton_link(robot: ET.Element, joint: int, offsets: np.ndarray, prefix: str,
                   material: str) -> None:
    name = skeleton.JOINTS[joint]
    link = ET.SubElement(robot, "link", {"name": prefix + name})
    _visual(link, material, np.zeros(3), None, "sphere", radius=_JOINT_RADIUS)
    kids = skeleton.children(joint)
    for c in kids:
        _bone_visual(link, material, offsets[c])
    axis = np.array(skeleton.BONE_AXIS[name], dtype=np.float64)
    if name == "Head":
        _visual(link, material, _HEAD_RADIUS * axis, None, "sphere", radius=_HEAD_RADIUS)
    elif not kids and name in _END_SEGMENT:
        _bone_visual(link, material, _END_SEGMENT[name] * axis)


def _revolute(robot: ET.Element, name: str, parent: str, child: str, axis: str,
              xyz: np.ndarray | None) -> None:
    joint = ET.SubElement(robot, "joint", {"name": name, "type": "revolute"})
    if xyz is not None:
        ET.SubElement(joint, "origin", {"xyz": _vec(xyz), "rpy": "0 0 0"})
    ET.SubElement(joint, "parent", {"link": parent})
    ET.SubElement(joint, "child", {"link": child})
    ET.SubElement(joint, "axis", {"xyz": _vec(np.eye(3)[_AXIS_INDEX[axis]])})
    ET.SubElement(joint, "limit", {"lower": _num(-math.pi), "upper": _num(math.pi),
                                   "effort": _num(_EFFORT_NM), "velocity": _num(_VELOCITY_RPS)})


def checked_offsets(bone_offsets: np.ndarray | None) -> np.ndarray:
    """(21, 3) finite bones as float64 (None: the default ones); ValueError otherwise."""
    if bone_offsets is None:
        return DEFAULT_BONE_OFFSETS
    off = np.asarray(bone_offsets, dtype=np.float64)
    if off.shape != (skeleton.NUM_JOINTS, 3) or not np.all(np.isfinite(off)):
        raise ValueError(f"bone_offsets: expected finite ({skeleton.NUM_JOINTS}, 3) metres, "
                         f"got shape {off.shape}")
    return off


def urdf_xml(bone_offsets: np.ndarray | None = None, prefix: str = "",
             name: str = ROBOT_NAME) -> str:
    """URDF of the skeleton (module docstring): default bones, or a user's (21, 3) offsets
    (each joint in its parent's frame, metres; the root's row is ignored). ``prefix`` goes
    before every link, joint and material name (for several bodies in one description;
    with robot_state_publisher prefer its frame_prefix parameter)."""
    off = checked_offsets(bone_offsets)
    robot = ET.Element("robot", {"name": name})
    robot.append(ET.Comment(
        " Generated by `python -m fusion_poser_ros.body_model`; do not edit. "
        "Ball joints are three revolute joints (axes outermost first); "
        "links without inertial are massless. "))
    material = prefix + "fusion_poser_body"
    ET.SubElement(ET.SubElement(robot, "material", {"name": material}), "color",
                  {"rgba": _RGBA})
    ET.SubElement(robot, "link", {"name": prefix + ROOT_LINK})
    for j in range(skeleton.NUM_JOINTS):
        _skeleton_link(robot, j, off, prefix, material)
    hips = skeleton.JOINTS[0]
    fixed = ET.SubElement(robot, "joint", {"name": prefix + hips + "_fixed", "type": "fixed"})
    ET.SubElement(fixed, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
    ET.SubElement(fixed, "parent", {"link": prefix + ROOT_LINK})
    ET.SubElement(fixed, "child", {"link": prefix + hips})
    for c in _BALL_INDEX:
        child = skeleton.JOINTS[c]
        parent = prefix + skeleton.JOINTS[skeleton.PARENTS[c]]
        axes = EULER_ORDERS[child]
        for n, a in enumerate(axes):
            link = prefix + child if n == 2 else f"{prefix}{child}_r{a}_link"
            if n < 2:
                robot.append(ET.Element("link", {"name": link}))
            _revolute(robot, f"{prefix}{child}_r{a}", parent, link, a,
                      off[c] if n == 0 else None)
            parent = link
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def rest_positions(bone_offsets: np.ndarray | None = None) -> np.ndarray:
    """Joint positions (21, 3) in the rest pose (every rotation identity), Hips at 0."""
    off = checked_offsets(bone_offsets)
    p = np.zeros((skeleton.NUM_JOINTS, 3))
    for j in range(1, skeleton.NUM_JOINTS):
        p[j] = p[skeleton.PARENTS[j]] + off[j]
    return p


def rest_height(bone_offsets: np.ndarray | None = None, eye_above_head_m: float = 0.08) -> float:
    """Height of the eyes (head joint + ``eye_above_head_m``) above the lowest joint in the
    rest pose: what a head tracker reads standing upright (calibration's standing height)."""
    p = rest_positions(bone_offsets)
    return float(p[skeleton.JOINT_INDEX["Head"], 2] + eye_above_head_m - p[:, 2].min())


def scaled_offsets(standing_height_m: float, bone_offsets: np.ndarray | None = None,
                   eye_above_head_m: float = 0.08) -> np.ndarray:
    """A user's bones from the standing height measured at calibration: the default (or
    given) skeleton scaled uniformly so that its rest eye height matches."""
    off = checked_offsets(bone_offsets)
    if not (math.isfinite(standing_height_m) and 0.5 < standing_height_m < 2.6):
        raise ValueError(f"standing height {standing_height_m!r} m is not a person's")
    body = rest_height(off, eye_above_head_m) - eye_above_head_m    # lowest joint to head
    return off * ((standing_height_m - eye_above_head_m) / body)


# --------------------------------------------------------------------------- generator


def load_bone_offsets(path: str | Path) -> np.ndarray:
    """(21, 3) offsets from a YAML mapping ``joint name: [x, y, z]`` (metres, in the parent's
    frame); joints not named keep the defaults."""
    import yaml  # only the generator needs it

    text = Path(path).read_text(encoding="utf-8")
    data = yaml.safe_load(text) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of joint names to [x, y, z]")
    off = DEFAULT_BONE_OFFSETS.copy()
    for key, value in data.items():
        if key not in skeleton.JOINT_INDEX:
            raise ValueError(f"{path}: unknown joint {key!r} (known: {', '.join(skeleton.JOINTS)})")
        v = np.asarray(value, dtype=np.float64)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{path}: {key}: expected [x, y, z] metres, got {value!r}")
        off[skeleton.JOINT_INDEX[key]] = v
    return off


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m fusion_poser_ros.body_model",
        description="Write the URDF of the 21-joint skeleton (default or a user's bones).")
    ap.add_argument("--out", help="output file (default: standard output)")
    ap.add_argument("--offsets", help="YAML of a user's bones: joint name -> [x, y, z] m")
    ap.add_argument("--prefix", default="", help="prefix of every link and joint name")
    ap.add_argument("--name", default=ROBOT_NAME, help="robot name")
    args = ap.parse_args(argv)
    try:
        off = load_bone_offsets(args.offsets) if args.offsets else None
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    xml = urdf_xml(off, prefix=args.prefix, name=args.name)
    if args.out:
        Path(args.out).write_text(xml, encoding="utf-8")
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        sys.stdout.write(xml)
    return 0


if __name__ == "__main__":
    sys.exit(main())
