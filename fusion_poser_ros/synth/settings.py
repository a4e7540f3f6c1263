"""Typed settings of the virtual sensors (``config/synth.yaml``), read by ``config.load``.

Every number a user may want to change lives in the YAML file; the defaults here only make
the dataclasses constructible in tests. Units: metres, seconds, Hz; angles in degrees in
the file (converted to radians where used). Bone frames are the canonical T-pose frames of
``skeleton.py`` (x forward, y left, z up when the body stands in the T-pose facing +x).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import bodyframe as bf
from .. import config, skeleton
from .. import rotations as rot

DEFAULT_PATH = config.CONFIG_DIR / "synth.yaml"


@dataclass
class SiteSettings:
    """Where a sensor sits: a bone, a point on it and how the sensor's axes are turned.

    point (bone frame) = along * (offset of the bone's main child) + offset_m, so a site
    "40 % down the shank" is ``along: 0.4`` whatever the subject's shank length.
    mounting_deg: rotation vector (degrees) of the sensor's frame in the bone's frame, so
    sensor orientation = bone orientation * R(mounting_deg).
    """

    bone: str
    along: float = 0.0
    offset_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mounting_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @property
    def bone_index(self) -> int:
        return skeleton.JOINT_INDEX[self.bone]

    @property
    def mounting(self) -> np.ndarray:
        """Nominal sensor-in-bone rotation (w, x, y, z)."""
        return rot.from_rotvec(np.radians(np.asarray(self.mounting_deg, dtype=np.float64)))

    def point_in_bone(self, offsets: np.ndarray) -> np.ndarray:
        """The site's position in its bone's frame for a subject with bone ``offsets``."""
        p = np.asarray(self.offset_m, dtype=np.float64).copy()
        if self.along:
            child = skeleton.MAIN_CHILD[self.bone]
            p += self.along * np.asarray(offsets[skeleton.JOINT_INDEX[child]], dtype=np.float64)
        return p

    def check(self, where: str) -> None:
        if self.bone not in skeleton.JOINT_INDEX:
            raise config.ConfigError(f"{where}.bone: unknown joint {self.bone!r} "
                                     f"(known: {', '.join(skeleton.JOINTS)})")
        for key in ("offset_m", "mounting_deg"):
            if len(getattr(self, key)) != 3:
                raise config.ConfigError(f"{where}.{key}: expected 3 numbers")
        if self.along and self.bone not in skeleton.MAIN_CHILD:
            raise config.ConfigError(f"{where}.along: {self.bone} has no child joint, so a "
                                     "fraction of its length is undefined; use offset_m")


@dataclass
class SplineSettings:
    """Smoothing B-spline fitted to every position trajectory (sites, tracker, joints).

    ``scipy.interpolate.make_smoothing_spline`` (cubic, natural ends) minimises
    sum (y_i - f(t_i))^2 + lam * integral f''(t)^2 dt. For samples h seconds apart this is a
    low-pass filter with gain 1 / (1 + lam h w^4), so lam = 1 / (h (2 pi cutoff_hz)^4) puts
    the gain at 1/2 at ``cutoff_hz`` whatever the source's frame rate: changing the source
    rate does not change the physics. Acceleration is the spline's second derivative.
    """

    cutoff_hz: float = 8.0
    drop_held_frames: bool = True   # frames that repeat the previous one exactly (frozen mocap)
    positions: str = "spline"       # ground-truth joint positions: spline | linear

    def check(self, where: str) -> None:
        if not self.cutoff_hz > 0:
            raise config.ConfigError(f"{where}.cutoff_hz: must be > 0")
        if self.positions not in ("spline", "linear"):
            raise config.ConfigError(f"{where}.positions: expected spline or linear, "
                                     f"got {self.positions!r}")


@dataclass
class NoiseProfile:
    """Sensor error model. Every field 0 (the defaults) is the noise-free profile.

    Sources of the realistic numbers are cited in ``config/synth.yaml`` and in
    ``synth/noise.py`` next to where each is used.
    """

    imu_world_yaw_deg: float = 0.0            # IMU world heading vs tracker world: U(-x, x)
    mounting_error_deg: float = 0.0           # RMS angle of residual sensor-to-bone error
    orientation_tilt_deg: float = 0.0         # RMS roll/pitch error of the fused orientation
    orientation_tilt_tau_s: float = 2.0       # correlation time of that error
    heading_drift_deg_per_min: float = 0.0    # std of each sensor's constant yaw drift rate
    gyro_noise_dps_rthz: float = 0.0          # yaw angle random walk (gyro rate noise density)
    acc_noise_ug_rthz: float = 0.0            # accelerometer noise density
    acc_bandwidth_hz: float | None = None     # noise bandwidth; None = half the model rate
    acc_bias_mps2: float = 0.0                # RMS magnitude of each sensor's bias vector
    tracker_jitter_m: float = 0.0             # head tracker position noise, std per axis
    tracker_orientation_jitter_deg: float = 0.0  # std per axis
    tracker_offset_xy_m: float = 0.0          # per-session horizontal offset, std per axis
    tracker_floor_offset_m: float = 0.0       # per-session vertical (floor height) offset, std
    tracker_dropouts_per_min: float = 0.0     # tracking losses (Poisson rate)
    tracker_dropout_s: list[float] = field(default_factory=lambda: [0.1, 0.5])  # U(min, max)
    clock_offset_ms: float = 0.0              # per-sensor clock offset, std
    timing_jitter_ms: float = 0.0             # per-sample timing jitter, std
    packet_loss: float = 0.0                  # probability that an IMU sample is lost

    def check(self, where: str) -> None:
        for name, value in vars(self).items():
            if name in ("tracker_dropout_s", "acc_bandwidth_hz"):
                continue
            if value < 0:
                raise config.ConfigError(f"{where}.{name}: must be >= 0, got {value}")
        if not 0 <= self.packet_loss < 1:
            raise config.ConfigError(f"{where}.packet_loss: must be in [0, 1)")
        lo_hi = self.tracker_dropout_s
        if len(lo_hi) != 2 or not 0 <= lo_hi[0] <= lo_hi[1]:
            raise config.ConfigError(f"{where}.tracker_dropout_s: expected [min, max] seconds")
        if self.orientation_tilt_tau_s <= 0:
            raise config.ConfigError(f"{where}.orientation_tilt_tau_s: must be > 0")
        if self.acc_bandwidth_hz is not None and self.acc_bandwidth_hz <= 0:
            raise config.ConfigError(f"{where}.acc_bandwidth_hz: must be > 0")


@dataclass
class BodyShapeSettings:
    """Extra bodies per take (``synth/body_shape.py``): ``realisations`` more shards of each
    take of ``parts``, each the same motion on a random skeleton with its own sensor-error
    draw. 0 (the default) writes only the take as recorded."""

    realisations: int = 0
    parts: list[str] = field(default_factory=lambda: ["train"])
    size_std: float = 0.06          # log-normal std of overall size
    proportion_std: float = 0.05    # log-normal std of each bone group's factor
    # Each extra body also moves at a random speed, log-uniform in [speed_min, speed_max]
    # (a time warp: the same motion played faster or slower); 1, 1: as recorded.
    speed_min: float = 1.0
    speed_max: float = 1.0
    # The share of extra bodies that also carry another take's upper body (spine, head,
    # arms: synth/recombine.py), drawn per extra body from the same part; 0: none.
    recombine: float = 0.0

    def check(self, where: str) -> None:
        if self.realisations < 0:
            raise config.ConfigError(f"{where}.realisations: must be >= 0")
        if not 0.0 <= self.recombine <= 1.0:
            raise config.ConfigError(f"{where}.recombine: expected a share in [0, 1], got "
                                     f"{self.recombine}")
        if not 0.5 <= self.speed_min <= self.speed_max <= 2.0:
            raise config.ConfigError(f"{where}.speed_min, speed_max: expected 0.5 <= "
                                     f"speed_min <= speed_max <= 2, got {self.speed_min}, "
                                     f"{self.speed_max}")
        if "test" in self.parts:
            raise config.ConfigError(f"{where}.parts: never the test part (it measures the "
                                     f"bodies as recorded)")
        for key in ("size_std", "proportion_std"):
            if not 0 <= getattr(self, key) <= 0.3:
                raise config.ConfigError(f"{where}.{key}: expected 0 to 0.3")


@dataclass
class SynthSettings:
    rate_hz: float = 30.0
    window_offsets: list[int] = field(
        default_factory=lambda: [-15, -10, -7, -4, -2, -1, 0, 2, 4, 6])
    gravity_mps2: float = 9.81
    spline: SplineSettings = field(default_factory=SplineSettings)
    sites: dict[str, SiteSettings] = field(default_factory=dict)
    tracker: SiteSettings = field(default_factory=lambda: SiteSettings(bone="Head"))
    calibration_s: float = 1.0      # heading calibration (eq. 7) over the first seconds
    heading: str = "twist"          # eq. 9's yaw of the body frame (bodyframe.HEADINGS)
    profiles: dict[str, NoiseProfile] = field(
        default_factory=lambda: {"clean": NoiseProfile()})
    body_shapes: BodyShapeSettings = field(default_factory=BodyShapeSettings)

    def site_list(self) -> list[SiteSettings]:
        """Sites in ``skeleton.SENSOR_SITES`` order (the feature order everywhere)."""
        return [self.sites[name] for name in skeleton.SENSOR_SITES]

    def profile(self, name: str) -> NoiseProfile:
        try:
            return self.profiles[name]
        except KeyError:
            raise config.ConfigError(f"unknown noise profile {name!r} "
                                     f"(known: {', '.join(self.profiles)})") from None

    def check(self, where: str = "synth") -> None:
        if not self.rate_hz > 0:
            raise config.ConfigError(f"{where}.rate_hz: must be > 0")
        offs = self.window_offsets
        if not offs or sorted(set(offs)) != list(offs):
            raise config.ConfigError(f"{where}.window_offsets: expected strictly increasing "
                                     f"frame offsets, got {offs}")
        if set(self.sites) != set(skeleton.SENSOR_SITES):
            missing = sorted(set(skeleton.SENSOR_SITES) - set(self.sites))
            extra = sorted(set(self.sites) - set(skeleton.SENSOR_SITES))
            raise config.ConfigError(f"{where}.sites: need exactly "
                                     f"{', '.join(skeleton.SENSOR_SITES)}"
                                     f" (missing {missing}, unknown {extra})")
        for name, site in self.sites.items():
            site.check(f"{where}.sites.{name}")
        self.tracker.check(f"{where}.tracker")
        if self.sites["head"].bone != self.tracker.bone:
            raise config.ConfigError(f"{where}.tracker.bone: the head IMU and the tracker are "
                                     f"one rigid headset, so both sit on one bone (sites.head "
                                     f"is on {self.sites['head'].bone}, the tracker on "
                                     f"{self.tracker.bone})")
        self.spline.check(f"{where}.spline")
        for name, prof in self.profiles.items():
            prof.check(f"{where}.profiles.{name}")
        if "clean" not in self.profiles:
            raise config.ConfigError(f"{where}.profiles: a 'clean' profile is required")
        if self.calibration_s < 0:
            raise config.ConfigError(f"{where}.calibration_s: must be >= 0")
        self.body_shapes.check(f"{where}.body_shapes")
        if self.heading not in bf.HEADINGS:
            raise config.ConfigError(f"{where}.heading: {self.heading!r} is not one of "
                                     f"{', '.join(bf.HEADINGS)}")


def load_settings(path: str | Path | None = None, section: str | None = None) -> SynthSettings:
    """Read and check ``config/synth.yaml`` (or ``path``); errors name the file and key."""
    path = Path(path) if path is not None else DEFAULT_PATH
    settings = config.load(SynthSettings, path, section)
    settings.check(f"{path}:{section}" if section else str(path))
    return settings
