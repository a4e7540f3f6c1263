"""Typed settings of the streaming estimator (``config/estimator.yaml``), read by ``config.load``.

Units: metres, seconds, Hz; angles in degrees in the file (radians inside the code).
The rig description (sensor mountings, the tracked point on the head) must describe the
rig that produced the data: for evaluation on synthesized streams that is
``config/synth.yaml`` (``rig_mismatches`` names any difference).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import bone_lengths, config, skeleton
from .. import rotations as rot
from .output_filter import OutputFilterSettings

DEFAULT_PATH = config.CONFIG_DIR / "estimator.yaml"
CALIBRATION_POSES = ("nominal", "tpose", "npose")
ACCELERATION_KINDS = ("specific_force", "free")
BONE_SOURCES = ("network", "standing_height")


@dataclass
class ImuSettings:
    """One IMU: where its samples come from and how it is strapped to its bone."""

    topic: str
    # Rotation vector (degrees) of the sensor's axes in its bone's frame, as in synth.yaml:
    # sensor orientation = bone orientation * R(mounting_deg).
    mounting_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @property
    def mounting(self) -> np.ndarray:
        return rot.from_rotvec(np.radians(np.asarray(self.mounting_deg, dtype=np.float64)))


@dataclass
class TrackerSettings:
    """The head tracker: a rigid offset from the Head joint (between the eyes)."""

    topic: str = "head_tracker/pose"
    offset_m: list[float] = field(default_factory=lambda: [0.10, 0.0, 0.08])  # head frame
    mounting_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @property
    def point(self) -> np.ndarray:
        return np.asarray(self.offset_m, dtype=np.float64)

    @property
    def mounting(self) -> np.ndarray:
        return rot.from_rotvec(np.radians(np.asarray(self.mounting_deg, dtype=np.float64)))


@dataclass
class CalibrationSettings:
    """How the rig is calibrated (eq. 7-8), started automatically once every input is in.

    pose: ``nominal`` estimates the heading offset phi (eq. 7) from the head IMU against the
    tracker and takes the sensor-to-bone rotations from ``mounting_deg`` (what training's
    ``bodyframe.stream_calibration`` does; any pose, the user may move). ``tpose``: the user
    holds the canonical T-pose facing any direction, and each IMU's sensor-to-bone rotation
    is measured too (``bodyframe.calibrate``). ``npose``: the same with the arms hanging at
    the sides, palms in (``bodyframe.npose_bones``).
    """

    pose: str = "nominal"
    duration_s: float = 1.0
    # "User moved": an IMU turned more than this from its mean over the calibration, or the
    # tracker moved more than max_tracker_motion_m. null: not checked (nominal calibration
    # needs no stillness).
    max_motion_deg: float | None = None
    max_tracker_motion_m: float | None = None
    # Per-frame eq. 7 estimates may spread this much (RMS) before the head IMU and the
    # tracker are taken to disagree (not one rigid headset, or a bad clock).
    max_heading_spread_deg: float = 10.0
    # Standing height supplied to a model that asks for it (the head tracker's height above
    # the floor with the user upright, as the model's metadata defines it): null = measured
    # at calibration (median tracker height over the calibration frames).
    standing_height_m: float | None = None


@dataclass
class TimeoutSettings:
    max_wait_s: float = 0.05     # how long a model frame waits for a late sensor
    degraded_s: float = 0.1      # an input older than this at a frame: state degraded
    lost_s: float = 1.0          # an IMU older than this: state lost
    clock_jump_s: float = 1.0    # a stamp this far behind (or ahead of) the stream: clock jump


@dataclass
class InputSettings:
    # What push_imu's vector is: specific_force (REP-145 linear_acceleration: sensor frame,
    # +g up at rest) or free (gravity removed, IMU world frame).
    acceleration: str = "specific_force"
    gravity_mps2: float = 9.81
    unit_tolerance: float = 0.01     # | |q| - 1 | above this: the quaternion is rejected
    max_acceleration_mps2: float = 160.0   # 16 g: the range of consumer accelerometers


@dataclass
class SkeletonSettings:
    """How the published skeleton is made one rigid body (``runtime.rigid_body``)."""

    positions: str = "fit"      # network | fk | fit | directions (rigid_body.SKELETON_MODES)
    # Where the user's bones come from without a bone file: "network", the median bones of
    # the network's poses over the calibration frames (its reading of this body);
    # "standing_height", the default skeleton scaled to the calibrated standing height.
    bones: str = "network"
    # The user's measured bones: YAML joint -> [x, y, z] (body_model.load_bone_offsets),
    # relative to this file's folder; overrides ``bones``.
    bones_file: str | None = None
    # Lengths measured on the user with a tape (bone_lengths.NAMES, metres: upper_arm,
    # forearm, thigh, shank, shoulder_width, hip_width, torso, neck), set onto the bones
    # the estimator has otherwise (the bone file's, or ``bones``'); {}: none.
    bone_lengths: dict[str, float] = field(default_factory=dict)
    # Sites whose bone takes the IMU's own calibrated orientation instead of P2's (and is
    # then not turned towards P1): [] none, e.g. [left_leg, right_leg]. docs/results.md
    # measures it.
    measured: list[str] = field(default_factory=list)
    # The bone groups ``fit`` and ``directions`` turn towards P1 (rigid_body.FIT_GROUPS):
    # arms, legs, spine, pelvis. The dataclass keeps the limbs; config/estimator.yaml
    # turns all four.
    fit: list[str] = field(default_factory=lambda: ["arms", "legs"])


@dataclass
class EstimatorSettings:
    model: str = "../models/fusion_poser.onnx"   # relative to this file's folder
    rate_hz: float = 30.0
    window_offsets: list[int] = field(
        default_factory=lambda: [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6])
    sites: dict[str, ImuSettings] = field(default_factory=dict)
    tracker: TrackerSettings = field(default_factory=TrackerSettings)
    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    timeouts: TimeoutSettings = field(default_factory=TimeoutSettings)
    inputs: InputSettings = field(default_factory=InputSettings)
    smoothing_alpha: float = 0.3     # eq. 11 (paper: 0.1; config/estimator.yaml says why)
    skeleton: SkeletonSettings = field(default_factory=SkeletonSettings)
    output_filter: OutputFilterSettings = field(default_factory=OutputFilterSettings)
    threads: int = 1                 # ONNX Runtime intra-op threads
    # Average the network's pose with its pose of the mirror image (``fusion_poser_ros.
    # mirror``): one run of two windows; docs/results.md, "Mirror averaging".
    mirror_average: bool = False
    source: str | None = config.source_field()   # the file read (relative paths, messages)

    def site_list(self) -> list[ImuSettings]:
        return [self.sites[name] for name in skeleton.SENSOR_SITES]

    @property
    def mountings(self) -> np.ndarray:
        """(6, 4) nominal sensor-in-bone rotations, ``skeleton.SENSOR_SITES`` order."""
        return np.stack([s.mounting for s in self.site_list()])

    @property
    def head_imu_in_tracker(self) -> np.ndarray:
        """The head IMU's frame in the tracker's frame (both on one rigid headset)."""
        head = self.sites["head"].mounting
        return rot.multiply(rot.conjugate(self.tracker.mounting), head)

    def replaced(self, **changes) -> EstimatorSettings:
        """A copy with ``changes`` (dataclasses.replace: it keeps ``source``, so relative
        paths and error messages keep working)."""
        return dataclasses.replace(self, **changes)

    def _from_here(self, name: str) -> Path:
        """A path named in the settings file: a relative one is from the file's folder."""
        p = Path(name)
        if p.is_absolute() or self.source is None:
            return p
        return Path(self.source).parent / p

    def model_path(self) -> Path:
        return self._from_here(self.model)

    def bones_path(self) -> Path | None:
        """The user's bone file, None if the bones come from the standing height."""
        b = self.skeleton.bones_file
        return None if b is None else self._from_here(b)

    def check(self, where: str = "estimator") -> None:
        err = config.ConfigError
        if not self.rate_hz > 0:
            raise err(f"{where}.rate_hz: must be > 0")
        offs = self.window_offsets
        if not offs or sorted(set(offs)) != list(offs):
            raise err(f"{where}.window_offsets: expected strictly increasing frame offsets, "
                      f"got {offs}")
        if set(self.sites) != set(skeleton.SENSOR_SITES):
            missing = sorted(set(skeleton.SENSOR_SITES) - set(self.sites))
            extra = sorted(set(self.sites) - set(skeleton.SENSOR_SITES))
            raise err(f"{where}.sites: need exactly {', '.join(skeleton.SENSOR_SITES)} "
                      f"(missing {missing}, unknown {extra})")
        for name, s in self.sites.items():
            if len(s.mounting_deg) != 3:
                raise err(f"{where}.sites.{name}.mounting_deg: expected 3 numbers")
        for key in ("offset_m", "mounting_deg"):
            if len(getattr(self.tracker, key)) != 3:
                raise err(f"{where}.tracker.{key}: expected 3 numbers")
        topics = [s.topic for s in self.sites.values()] + [self.tracker.topic]
        if len(set(topics)) != len(topics):
            raise err(f"{where}: two inputs share one topic ({topics})")
        c = self.calibration
        if c.pose not in CALIBRATION_POSES:
            raise err(f"{where}.calibration.pose: expected one of {CALIBRATION_POSES}, "
                      f"got {c.pose!r}")
        if not c.duration_s > 0:
            raise err(f"{where}.calibration.duration_s: must be > 0")
        for key in ("max_motion_deg", "max_tracker_motion_m", "standing_height_m"):
            v = getattr(c, key)
            if v is not None and not v > 0:
                raise err(f"{where}.calibration.{key}: must be > 0 or null")
        if not c.max_heading_spread_deg > 0:
            raise err(f"{where}.calibration.max_heading_spread_deg: must be > 0")
        t = self.timeouts
        if not 0 <= t.max_wait_s:
            raise err(f"{where}.timeouts.max_wait_s: must be >= 0")
        if not 0 < t.degraded_s < t.lost_s:
            raise err(f"{where}.timeouts: need 0 < degraded_s < lost_s "
                      f"(got {t.degraded_s}, {t.lost_s})")
        if not t.clock_jump_s > 0:
            raise err(f"{where}.timeouts.clock_jump_s: must be > 0")
        i = self.inputs
        if i.acceleration not in ACCELERATION_KINDS:
            raise err(f"{where}.inputs.acceleration: expected one of {ACCELERATION_KINDS}, "
                      f"got {i.acceleration!r}")
        if not 0 < i.unit_tolerance < 1:
            raise err(f"{where}.inputs.unit_tolerance: must be in (0, 1)")
        if not 0 <= self.smoothing_alpha <= 1:
            raise err(f"{where}.smoothing_alpha: must be in [0, 1]")
        from .rigid_body import FIT_GROUPS, SKELETON_MODES

        if self.skeleton.positions not in SKELETON_MODES:
            raise err(f"{where}.skeleton.positions: expected one of {SKELETON_MODES}, "
                      f"got {self.skeleton.positions!r}")
        unknown = sorted(set(self.skeleton.measured) - set(skeleton.SENSOR_SITES))
        if unknown or len(set(self.skeleton.measured)) != len(self.skeleton.measured):
            raise err(f"{where}.skeleton.measured: distinct sites of "
                      f"{', '.join(skeleton.SENSOR_SITES)}, got {self.skeleton.measured}")
        groups = self.skeleton.fit
        if not isinstance(groups, list) or len(set(groups)) != len(groups) \
                or not set(groups) <= set(FIT_GROUPS):
            raise err(f"{where}.skeleton.fit: distinct groups of {', '.join(FIT_GROUPS)}, "
                      f"got {groups!r}")
        try:
            bone_lengths.checked(self.skeleton.bone_lengths, f"{where}.skeleton.bone_lengths")
        except ValueError as e:
            raise err(str(e)) from None
        if self.skeleton.bones not in BONE_SOURCES:
            raise err(f"{where}.skeleton.bones: expected one of {BONE_SOURCES}, "
                      f"got {self.skeleton.bones!r}")
        for problem in self.output_filter.check(f"{where}.output_filter"):
            raise err(problem)
        if self.threads < 0:
            raise err(f"{where}.threads: must be >= 0 (0: ONNX Runtime's default)")


def load_estimator_settings(path: str | Path | None = None) -> EstimatorSettings:
    """Read and check ``config/estimator.yaml`` (or ``path``); errors name the file and key."""
    return config.load_settings_file(EstimatorSettings, path, DEFAULT_PATH)


def rig_mismatches(settings: EstimatorSettings, synth) -> list[str]:
    """Differences between the estimator's rig and a ``SynthSettings`` one (empty: none).

    Evaluation on synthesized streams is only meaningful with the rig that made them.
    """
    out = []
    if abs(settings.rate_hz - synth.rate_hz) > 1e-9:
        out.append(f"rate_hz {settings.rate_hz:g} vs synth {synth.rate_hz:g}")
    if list(settings.window_offsets) != list(synth.window_offsets):
        out.append(f"window_offsets {settings.window_offsets} vs synth {synth.window_offsets}")
    for name in skeleton.SENSOR_SITES:
        a, b = settings.sites[name].mounting_deg, synth.sites[name].mounting_deg
        if not np.allclose(a, b):
            out.append(f"sites.{name}.mounting_deg {a} vs synth {b}")
        if synth.sites[name].bone != skeleton.SITE_BONES[name]:
            out.append(f"sites.{name}: the estimator's IMU is on {skeleton.SITE_BONES[name]}, "
                       f"synth's on {synth.sites[name].bone}")
    trk = synth.tracker
    if trk.along or not np.allclose(settings.tracker.offset_m, trk.offset_m):
        out.append(f"tracker.offset_m {settings.tracker.offset_m} vs synth {trk.offset_m}"
                   + (f" (along {trk.along})" if trk.along else ""))
    if not np.allclose(settings.tracker.mounting_deg, trk.mounting_deg):
        out.append(f"tracker.mounting_deg {settings.tracker.mounting_deg} vs synth "
                   f"{trk.mounting_deg}")
    if abs(settings.inputs.gravity_mps2 - synth.gravity_mps2) > 1e-9:
        out.append(f"inputs.gravity_mps2 {settings.inputs.gravity_mps2} vs synth "
                   f"{synth.gravity_mps2}")
    return out
