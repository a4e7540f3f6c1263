"""Calibration of the rig (eq. 7-8): from still frames to a ``bodyframe.Calibration``,
its quality report, and its saved form (plain data, one JSON file per user).

``calibrate`` judges a set of frames (each IMU's orientation in its world and the head
tracker's pose): the heading offset phi (eq. 7), the sensor-to-bone offsets (eq. 8, from a
known pose or the nominal mountings), how much the user moved, and the standing height the
model is given. ``calibration_state`` / ``calibration_from_state`` turn a calibration into
plain data and back; ``save_calibration`` / ``read_calibration`` keep it in a file.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import bodyframe as bf
from .. import rotations as rot
from .. import skeleton
from ..atomic import write_atomic
from .settings import EstimatorSettings


@dataclass(frozen=True)
class CalibrationReport:
    """What a calibration attempt found. quality: 1 = perfect, 0 = at a limit."""

    ok: bool
    pose: str                            # nominal | tpose
    frame: int                           # last model frame used
    frames: int                          # frames used
    reason: str = ""                     # why it failed, empty when ok
    phi_deg: float = math.nan            # eq. 7 heading offset IMU world -> tracker world
    heading_spread_deg: float = math.nan  # RMS spread of the per-frame eq. 7 estimates
    motion_deg: dict[str, float] = field(default_factory=dict)   # per IMU, max from mean
    tracker_motion_m: float = math.nan
    standing_height_m: float = math.nan
    quality: float = 0.0


def calibrate(imu_q: np.ndarray, tracker: np.ndarray, settings: EstimatorSettings, k: int
              ) -> tuple[CalibrationReport, bf.Calibration | None]:
    """Calibrate on N frames: imu_q (N, 6, 4) IMU world, tracker (N, 7) position +
    orientation in the tracker world; k: the last model frame used (for the report).

    The calibration is None when the report says it failed.
    """
    c = settings.calibration
    trk_p, trk_q = tracker[:, :3], tracker[:, 3:]
    h = settings.head_imu_in_tracker
    head = bf.HEAD
    if c.pose in ("tpose", "npose"):
        head_q = rot.multiply(trk_q, rot.conjugate(settings.tracker.mounting))
        heading = bf.circular_mean(rot.yaw(head_q))
        known = bf.tpose_bones(heading) if c.pose == "tpose" else bf.npose_bones(heading)
        calib = bf.calibrate(imu_q, trk_q, known, h)
    else:
        phi = bf.heading_offset(trk_q, imu_q[:, head], h)
        calib = bf.Calibration(phi=phi, offsets=rot.conjugate(settings.mountings))
    n = imu_q.shape[0]
    per_frame = np.array([bf.heading_offset(trk_q[i:i + 1], imu_q[i:i + 1, head], h)
                          for i in range(n)])
    dev = np.angle(np.exp(1j * (per_frame - calib.phi)))
    spread = float(np.degrees(np.sqrt(np.mean(dev ** 2))))
    motion = {}
    for j, name in enumerate(skeleton.SENSOR_SITES):
        mean = bf.mean_rotation(imu_q[:, j])
        motion[name] = float(np.degrees(rot.angle_between(imu_q[:, j], mean).max()))
    trk_motion = float(np.linalg.norm(trk_p - trk_p.mean(axis=0), axis=1).max())
    # The model's standing height: the head tracker's height above the floor with the
    # user upright, the same quantity as the head_height feature (model.export).
    standing = (float(c.standing_height_m) if c.standing_height_m is not None
                else float(np.median(trk_p[:, 2])))
    ratios = [spread / c.max_heading_spread_deg]
    problems = []
    if spread > c.max_heading_spread_deg:
        problems.append(f"head IMU and head tracker disagree (heading spread "
                        f"{spread:.1f} deg > {c.max_heading_spread_deg:g})")
    if c.max_motion_deg is not None:
        worst = max(motion, key=lambda name: motion[name])
        ratios.append(motion[worst] / c.max_motion_deg)
        if motion[worst] > c.max_motion_deg:
            problems.append(f"user moved ({worst} turned {motion[worst]:.1f} deg > "
                            f"{c.max_motion_deg:g})")
    if c.max_tracker_motion_m is not None:
        ratios.append(trk_motion / c.max_tracker_motion_m)
        if trk_motion > c.max_tracker_motion_m:
            problems.append(f"user moved (head tracker moved {trk_motion:.3f} m > "
                            f"{c.max_tracker_motion_m:g})")
    if not (math.isfinite(standing) and standing > 0.3):
        problems.append(f"implausible standing height {standing:.2f} m")
    ok = not problems
    report = CalibrationReport(
        ok=ok, pose=c.pose, frame=k, frames=n, reason="; ".join(problems),
        phi_deg=float(np.degrees(calib.phi)), heading_spread_deg=spread,
        motion_deg=motion, tracker_motion_m=trk_motion, standing_height_m=standing,
        quality=float(np.clip(1.0 - max(ratios), 0.0, 1.0)))
    return report, (calib if ok else None)


def realign_heading(calib: bf.Calibration, tracker_q: np.ndarray, head_imu_q: np.ndarray,
                    head_imu_in_tracker: np.ndarray) -> tuple[bf.Calibration, float]:
    """Eq. 7 again on (N, 4) tracker and head IMU orientations, offsets kept:
    (new calibration, heading change in degrees)."""
    phi = bf.heading_offset(tracker_q, head_imu_q, head_imu_in_tracker)
    change = float(np.degrees(np.angle(np.exp(1j * (phi - calib.phi)))))
    return bf.Calibration(phi=phi, offsets=calib.offsets), change


# --------------------------------------------------------------------------------------
# saved per user


def calibration_state(calib: bf.Calibration, standing_height_m: float, pose: str,
                      quality: float, model_name: str, bones: np.ndarray | None = None
                      ) -> dict:
    """A calibration as plain data (JSON-ready); ``bones`` (21, 3) the user's, if measured."""
    out = {"phi_rad": float(calib.phi),
           "offsets_wxyz": {name: [float(v) for v in q] for name, q in
                            zip(skeleton.SENSOR_SITES, calib.offsets, strict=True)},
           "standing_height_m": float(standing_height_m),
           "pose": pose, "quality": float(quality), "model": model_name}
    if bones is not None:
        out["bones_m"] = {name: [float(v) for v in b]
                          for name, b in zip(skeleton.JOINTS, bones, strict=True)}
    return out


def bones_from_state(state: dict) -> np.ndarray | None:
    """The user's (21, 3) bones of ``calibration_state``'s data (None if it has none);
    ValueError naming the bad key."""
    if "bones_m" not in state:
        return None
    try:
        b = np.array([state["bones_m"][name] for name in skeleton.JOINTS], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"calibration: bones_m: missing or malformed joint {e}") from None
    if b.shape != (skeleton.NUM_JOINTS, 3) or not np.isfinite(b).all():
        raise ValueError("calibration: bones_m must be [x, y, z] metres per joint")
    return b


def calibration_from_state(state: dict) -> tuple[bf.Calibration, float]:
    """(calibration, standing height) of ``calibration_state``'s data; ValueError naming
    the bad key."""
    try:
        phi = float(state["phi_rad"])
        offsets = np.array([state["offsets_wxyz"][name] for name in skeleton.SENSOR_SITES],
                           dtype=np.float64)
        standing = float(state["standing_height_m"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"calibration: missing or malformed key {e}") from None
    norms = np.linalg.norm(offsets, axis=1) if offsets.shape == (6, 4) else None
    if norms is None or not (np.isfinite(offsets).all() and np.allclose(norms, 1, atol=1e-3)):
        raise ValueError("calibration: offsets_wxyz must be six unit quaternions")
    if not (math.isfinite(phi) and math.isfinite(standing) and standing > 0.3):
        raise ValueError(f"calibration: implausible phi_rad {phi} or standing_height_m "
                         f"{standing}")
    return bf.Calibration(phi=phi, offsets=offsets / norms[:, None]), standing


def save_calibration(path: Path, state: dict) -> None:
    """Write ``state`` to ``path`` (atomically), with the user (the file's stem) and the
    time it was saved. Raises OSError."""
    state = dict(state, user=path.stem, saved_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    write_atomic(path, json.dumps(state, indent=1))


def read_calibration(path: Path) -> dict:
    """The saved state in ``path``; OSError or ValueError (bad JSON) as they come."""
    state = json.loads(path.read_text())
    if not isinstance(state, dict):
        raise ValueError("not a JSON object")
    return state
