"""The 21-joint skeleton of the paper (fig. 4), its evaluation joints and batched FK.

A joint's position is where its bone starts (LeftLeg = knee). Rest pose (all rotations
identity) is the canonical T-pose in REP-103 axes: facing +x, left +y, up +z, arms
straight out sideways with palms down, legs straight down, feet pointing forward.
"""

from __future__ import annotations

import numpy as np

from . import rotations as rot

JOINTS: tuple[str, ...] = (
    "Hips", "Spine", "Spine1", "Neck", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand",
    "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
)
NUM_JOINTS = len(JOINTS)
JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}

_PARENT_NAMES = {
    "Spine": "Hips", "Spine1": "Spine", "Neck": "Spine1", "Head": "Neck",
    "LeftShoulder": "Spine1", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm",
    "LeftHand": "LeftForeArm",
    "RightShoulder": "Spine1", "RightArm": "RightShoulder", "RightForeArm": "RightArm",
    "RightHand": "RightForeArm",
    "LeftUpLeg": "Hips", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg",
    "LeftToeBase": "LeftFoot",
    "RightUpLeg": "Hips", "RightLeg": "RightUpLeg", "RightFoot": "RightLeg",
    "RightToeBase": "RightFoot",
}
PARENTS: np.ndarray = np.array(
    [-1] + [JOINT_INDEX[_PARENT_NAMES[j]] for j in JOINTS[1:]], dtype=np.int64
)

# The paper's 15 evaluation joints (no shoulders, hip joints or toes).
EVAL_JOINTS: tuple[str, ...] = (
    "Hips", "Spine", "Spine1", "Neck", "Head",
    "LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand",
    "LeftLeg", "LeftFoot", "RightLeg", "RightFoot",
)
EVAL_INDEX: np.ndarray = np.array([JOINT_INDEX[j] for j in EVAL_JOINTS], dtype=np.int64)

# Direction of each joint's main bone (towards its main child) in the canonical T-pose.
# Retargeting aligns every source skeleton's reference T-pose to these.
BONE_AXIS: dict[str, tuple[float, float, float]] = {
    "Hips": (0, 0, 1), "Spine": (0, 0, 1), "Spine1": (0, 0, 1), "Neck": (0, 0, 1),
    "Head": (0, 0, 1),
    "LeftShoulder": (0, 1, 0), "LeftArm": (0, 1, 0), "LeftForeArm": (0, 1, 0),
    "LeftHand": (0, 1, 0),
    "RightShoulder": (0, -1, 0), "RightArm": (0, -1, 0), "RightForeArm": (0, -1, 0),
    "RightHand": (0, -1, 0),
    "LeftUpLeg": (0, 0, -1), "LeftLeg": (0, 0, -1), "LeftFoot": (1, 0, 0),
    "LeftToeBase": (1, 0, 0),
    "RightUpLeg": (0, 0, -1), "RightLeg": (0, 0, -1), "RightFoot": (1, 0, 0),
    "RightToeBase": (1, 0, 0),
}

# The child whose bone defines BONE_AXIS for joints with several children.
MAIN_CHILD: dict[str, str] = {
    "Hips": "Spine", "Spine": "Spine1", "Spine1": "Neck", "Neck": "Head",
    "LeftShoulder": "LeftArm", "LeftArm": "LeftForeArm", "LeftForeArm": "LeftHand",
    "RightShoulder": "RightArm", "RightArm": "RightForeArm", "RightForeArm": "RightHand",
    "LeftUpLeg": "LeftLeg", "LeftLeg": "LeftFoot", "LeftFoot": "LeftToeBase",
    "RightUpLeg": "RightLeg", "RightLeg": "RightFoot", "RightFoot": "RightToeBase",
}

SENSOR_SITES: tuple[str, ...] = (
    "head", "pelvis", "left_wrist", "right_wrist", "left_leg", "right_leg",
)
# The bone each site's IMU is strapped to (config/synth.yaml sites.<site>.bone; the
# estimator's rig check holds the two equal).
SITE_BONES: dict[str, str] = {
    "head": "Head", "pelvis": "Hips", "left_wrist": "LeftHand", "right_wrist": "RightHand",
    "left_leg": "LeftLeg", "right_leg": "RightLeg",
}


def children(joint: int) -> list[int]:
    return [int(i) for i in np.flatnonzero(PARENTS == joint)]


def forward_kinematics(
    local_rotations: np.ndarray, offsets: np.ndarray, root_positions: np.ndarray,
    parents: np.ndarray = PARENTS,
) -> tuple[np.ndarray, np.ndarray]:
    """Global positions (..., J, 3) and orientations (..., J, 4) from local rotations.

    local_rotations: (..., J, 4) each joint relative to its parent; offsets: (J, 3) or
    (..., J, 3), each joint's position in its parent's frame; root_positions: (..., 3).
    Works for any tree whose parents precede their children.
    """
    local_rotations = np.asarray(local_rotations, dtype=np.float64)
    num = local_rotations.shape[-2]
    offsets = np.broadcast_to(offsets, local_rotations.shape[:-1] + (3,))
    g_rot = np.empty_like(local_rotations)
    g_pos = np.empty(local_rotations.shape[:-1] + (3,))
    for j in range(num):
        p = parents[j]
        if p < 0:
            g_rot[..., j, :] = local_rotations[..., j, :]
            g_pos[..., j, :] = root_positions + offsets[..., j, :]
        else:
            g_rot[..., j, :] = rot.multiply(g_rot[..., p, :], local_rotations[..., j, :])
            g_pos[..., j, :] = g_pos[..., p, :] + rot.rotate(g_rot[..., p, :], offsets[..., j, :])
    return g_pos, g_rot


def positions_from_global(
    global_rotations: np.ndarray, offsets: np.ndarray, root_positions: np.ndarray,
    parents: np.ndarray = PARENTS,
) -> np.ndarray:
    """Joint positions from global orientations and bone offsets (FK without the chain product)."""
    pos = np.empty(np.shape(global_rotations)[:-1] + (3,))
    for j in range(np.shape(global_rotations)[-2]):
        p = parents[j]
        if p < 0:
            pos[..., j, :] = root_positions
        else:
            pos[..., j, :] = pos[..., p, :] + rot.rotate(global_rotations[..., p, :], offsets[j])
    return pos


def local_from_global(global_rotations: np.ndarray, parents: np.ndarray = PARENTS) -> np.ndarray:
    g = np.asarray(global_rotations, dtype=np.float64)
    local = g.copy()
    child = np.flatnonzero(np.asarray(parents) >= 0)      # every joint but the root, at once
    local[..., child, :] = rot.multiply(rot.conjugate(g[..., np.asarray(parents)[child], :]),
                                        g[..., child, :])
    return local
