"""Model inputs held at a neutral value: what the network gets from each input (no ROS).

`fusion-poser eval --blank GROUP,...` runs the real estimator and model with some of the
network's inputs (eq. 1-3, ``bodyframe.INPUT_NAMES``) replaced in every window, so that
the error it adds says how much the network uses them. Neutral values: an orientation is
the identity in the body frame (the bone as in the skeleton's T-pose, facing the body's
heading: a sensor that reports no rotation), an acceleration zero (a body at rest or at
constant velocity), the head height the user's standing height (no crouch, no jump).
Only the network's input changes: calibration, the heading (eq. 9), the head tracker's
anchor (eq. 10) and the bones that take their IMU's orientation (``skeleton.measured``)
still see the sensors. With ``mirror_average`` the mirror image of a window has the other
side's input neutral (left and right swap): read one side's share with it off.

Groups: ``head_height``; a site (``head``, ``pelvis``, ``left_wrist``, ...: its orientation
and acceleration); ``SITE.orientation``, ``SITE.acceleration``; ``orientations`` and
``accelerations`` (all six sites).
"""

from __future__ import annotations

import numpy as np

from .. import skeleton
from ..bodyframe import INPUT_NAMES

_ORIENTATION = ("qw", "qx", "qy", "qz")
_ACCELERATION = ("ax", "ay", "az")
_IDENTITY = {"qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0}
HEAD_HEIGHT = INPUT_NAMES.index("head_height")


def _names(group: str) -> list[str]:
    sites = skeleton.SENSOR_SITES
    if group == "head_height":
        return ["head_height"]
    parts: dict[str, tuple[str, ...]] = {"": _ORIENTATION + _ACCELERATION,
                                         "orientation": _ORIENTATION,
                                         "acceleration": _ACCELERATION}
    if group in ("orientations", "accelerations"):
        return [f"{s}.{c}" for s in sites for c in parts[group[:-1]]]
    site, _, kind = group.partition(".")
    if site in sites and kind in parts:
        return [f"{site}.{c}" for c in parts[kind]]
    raise ValueError(f"--blank {group!r}: not an input group (head_height, orientations, "
                     f"accelerations, a site of {', '.join(sites)}, or SITE.orientation / "
                     "SITE.acceleration)")


class InputBlanking:
    """``(window (W, 43), standing height) -> window`` with ``groups`` held neutral; the
    estimator's ``input_transform``."""

    def __init__(self, groups: list[str] | tuple[str, ...]):
        names = sorted({n for g in groups for n in _names(g)}, key=INPUT_NAMES.index)
        self.groups = tuple(groups)
        self.columns = np.array([INPUT_NAMES.index(n) for n in names], dtype=np.int64)
        self.values = np.array([_IDENTITY.get(n.rpartition(".")[2], 0.0) for n in names])
        self._head_height = HEAD_HEIGHT in self.columns

    def __call__(self, window: np.ndarray, standing_height: float) -> np.ndarray:
        out = np.array(window, dtype=np.float64)
        out[:, self.columns] = self.values
        if self._head_height:
            out[:, HEAD_HEIGHT] = standing_height
        return out
