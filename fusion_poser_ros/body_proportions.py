"""A body's proportions as a few numbers: the body input of a network that reads them.

The network's sensor inputs carry a body's size only through the standing height: bone
orientations do not change with bone length, and a longer limb moves its sensor only a
little further. A body with other proportions than the training bodies' average gets a
pose placed for the average (docs/results.md, "Diagnosis": +12-15 % bones, +12 % error),
and the labs' skeletons place joints of one name differently (shoulders 0.16 of the body
height apart in Bandai, 0.23-0.34 in CMU and HDM05). With ``model.body_input`` the network
also reads the user's bones, given as this descriptor; without a bone file the estimator
gives it the default skeleton's (``DEFAULT``), which training shows it too
(``augment.default_body``), so that case stays what it was.

The descriptor is scale-free (every bone over the body's rest height: the standing height
is the network's other input) and the same for a body and its mirror image (left and
right bones averaged, sideways components as magnitudes), so that mirroring, which
training augments with and ``mirror_average`` runs, leaves it as it is.
"""

from __future__ import annotations

import numpy as np

from . import body_model, skeleton

_CENTRE = ("Spine", "Spine1", "Neck", "Head")
_PAIRS = ("Shoulder", "Arm", "ForeArm", "Hand", "UpLeg", "Leg", "Foot", "ToeBase")

FEATURE_NAMES: tuple[str, ...] = (
    tuple(f"{j}.{c}" for j in _CENTRE for c in "xz")
    + tuple(f"{j}.{c}" for j in _PAIRS for c in "xyz"))
NUM_FEATURES = len(FEATURE_NAMES)       # 32

_C = np.array([skeleton.JOINT_INDEX[j] for j in _CENTRE])
_L = np.array([skeleton.JOINT_INDEX["Left" + j] for j in _PAIRS])
_R = np.array([skeleton.JOINT_INDEX["Right" + j] for j in _PAIRS])


def descriptor(bone_offsets: np.ndarray) -> np.ndarray:
    """(32,) float32 of (21, 3) bones (each joint in its parent's frame, canonical T-pose,
    metres): the central bones' forward and up components, each left/right pair's mean
    forward, sideways (magnitude) and up components, all over the rest height (head above
    the lowest joint). ValueError for bones that are not finite (21, 3) or not a body."""
    off = body_model.checked_offsets(bone_offsets)
    height = body_model.rest_height(off, eye_above_head_m=0.0)
    if not (np.isfinite(height) and height > 0.3):
        raise ValueError(f"bones of a rest height of {height:.3g} m are not a body's")
    centre = off[_C][:, [0, 2]]
    left, right = off[_L], off[_R]
    pairs = np.stack([(left[:, 0] + right[:, 0]) / 2,
                      (np.abs(left[:, 1]) + np.abs(right[:, 1])) / 2,
                      (left[:, 2] + right[:, 2]) / 2], axis=-1)
    return (np.concatenate([centre.ravel(), pairs.ravel()]) / height).astype(np.float32)


DEFAULT: np.ndarray = descriptor(body_model.DEFAULT_BONE_OFFSETS)
DEFAULT.setflags(write=False)
