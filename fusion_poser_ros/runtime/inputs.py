"""What every input sample is checked for before the estimator takes it, and the one
place gravity is removed (specific force -> free acceleration)."""

from __future__ import annotations

import math

import numpy as np

from .. import rotations as rot


def unit_norm(q, tolerance: float) -> float | None:
    """|q| if within ``tolerance`` of 1 (a unit quaternion up to rounding), else None."""
    norm = math.hypot(*q)           # (no overflow for huge components: they fail the check)
    return norm if abs(norm - 1.0) <= tolerance else None


def _floats(values, n: int) -> list[float]:
    """The ``n`` numbers of ``values`` (any nesting) as floats; ValueError if not ``n``."""
    flat = np.asarray(values, dtype=np.float64).ravel()
    if flat.size != n:
        raise ValueError(f"{flat.size} values, not {n}")
    return flat.tolist()


def parse_sample(stamp, orientation_wxyz, vector, tolerance: float
                 ) -> tuple[float, list[float], list[float]] | str:
    """(stamp, unit quaternion, 3-vector) of one sample, or the reason it is rejected
    (a ``SampleStream.reject`` key): the checks every input shares. Python floats, not
    arrays: ~430 samples a second per body, where numpy's per-call cost was most of it."""
    try:
        stamp = float(stamp)
        q = _floats(orientation_wxyz, 4)
        v = _floats(vector, 3)
    except (TypeError, ValueError):
        return "non_finite"
    if not math.isfinite(stamp):
        return "bad_stamp"
    if not all(map(math.isfinite, q + v)):
        return "non_finite"
    norm = unit_norm(q, tolerance)
    if norm is None:
        return "non_unit_quaternion"
    return stamp, [c / norm for c in q], v


def free_acceleration(q: np.ndarray, specific_force: np.ndarray, gravity: float) -> np.ndarray:
    """REP-145 accelerometer reading (sensor frame, +g up at rest) -> free acceleration.

    a = R f + g in the IMU's world, g = (0, 0, -gravity): how the sensors' own fusion (and
    ``synth.sensors``) derives it. The one place the runtime removes gravity.
    """
    return rot.rotate(q, specific_force) + np.array([0.0, 0.0, -gravity])
