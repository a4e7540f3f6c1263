"""The left-right mirror image of a body, in the model's inputs and outputs (no torch).

Sensors and joints change sides and every vector is reflected in the x-z plane of the
body frame (M = diag(1, -1, 1); x forward, y left, z up). The canonical T-pose bone frames
are all identity, so a mirrored orientation is M R M: quaternion (w, -x, y, -z), matrix
R * R_SIGN elementwise. Training mirrors windows with these (``model.data.mirror``);
the estimator can average the network's answer with its answer for the mirror image
(``mirror_average``, ``runtime.model_session``). Mirroring twice is the identity.
"""

from __future__ import annotations

import numpy as np

from . import bodyframe, skeleton


def _swap_index(names: tuple[str, ...], left: str, right: str) -> list[int]:
    out = []
    for n in names:
        if n.startswith(left):
            out.append(names.index(right + n[len(left):]))
        elif n.startswith(right):
            out.append(names.index(left + n[len(right):]))
        else:
            out.append(names.index(n))
    return out


JOINT_SWAP = _swap_index(skeleton.JOINTS, "Left", "Right")
SITE_SWAP = _swap_index(skeleton.SENSOR_SITES, "left_", "right_")
Q_SIGN = np.array([1.0, -1.0, 1.0, -1.0])          # (w, x, y, z) -> (w, -x, y, -z)
V_SIGN = np.array([1.0, -1.0, 1.0])
R_SIGN = V_SIGN[:, None] * V_SIGN[None, :]          # M R M elementwise
IMU_SIGN = np.concatenate([Q_SIGN, V_SIGN])         # one IMU's (quaternion, acceleration)


def inputs(x: np.ndarray) -> np.ndarray:
    """Raw model inputs (..., 43) (``bodyframe.INPUT_NAMES``) of the mirror image."""
    per = x[..., 1:].reshape(x.shape[:-1] + (bodyframe.NUM_IMUS, bodyframe.FEATURES_PER_IMU))
    per = per[..., SITE_SWAP, :] * IMU_SIGN
    return np.concatenate([x[..., :1], per.reshape(x.shape[:-1] + (-1,))], axis=-1)


def pose(positions: np.ndarray, root_velocity: np.ndarray, rotations: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A pose (..., 21, 3) positions, (..., 2) root velocity, (..., 21, 3, 3) rotations
    of the mirror image."""
    return (positions[..., JOINT_SWAP, :] * V_SIGN, root_velocity * V_SIGN[:2],
            rotations[..., JOINT_SWAP, :, :] * R_SIGN)
