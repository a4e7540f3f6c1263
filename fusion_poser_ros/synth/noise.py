"""Sensor error model: what real IMUs and a real head tracker add to the ideal signals.

Profiles live in ``config/synth.yaml`` (``NoiseProfile``): ``clean`` sets every number to
zero and is exactly noise-free (no operation here touches a value or draws a random number
when its number is zero); ``realistic`` takes its numbers from datasheets and published
measurements, cited in the YAML file and below next to their use.

Error sources and how they enter (``sensors.synthesize`` applies them in this order):

session (drawn once per take and sensor, ``draw_session``)
  * IMU world heading: a game rotation vector (no magnetometer) starts with an arbitrary
    yaw, so the IMUs' world is the tracker's world turned by ``imu_world_yaw`` about +z.
    Eq. 7 (``bodyframe.heading_offset``) estimates it.
  * mounting error: the sensor sits on the bone turned by a small random rotation (the
    residual after T-pose calibration), in the bone's frame. The head IMU and the head
    tracker are one rigid headset and share theirs.
  * heading drift rate (constant per sensor), accelerometer bias (constant, sensor frame),
    clock offset (per IMU and for the tracker), head tracker offset (floor height, x/y).
per sample
  * orientation: world-frame tilt error (first-order Gauss-Markov, ``orientation_error``),
    yaw drift plus angle random walk.
  * accelerometer white noise (noise density times sqrt(bandwidth)).
  * timing jitter of every sample (``sample_times``), packet loss (``packet_loss_mask``,
    the consumer holds the last sample), tracker jitter and dropouts (the tracker holds
    its last pose while lost).

Randomness: one ``numpy.random.Generator`` per take, ``rng_for(seed, take_id)``, so a
(seed, take) pair always gives the same errors, whatever else runs before it.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .. import rotations as rot
from .settings import NoiseProfile

STANDARD_GRAVITY = 9.80665   # m/s^2 per g: converts datasheet micro-g to m/s^2
DEG = np.pi / 180.0


def rng_for(seed: int, take_id: str) -> np.random.Generator:
    """Generator for one take: deterministic in (seed, take_id), independent across takes.

    Python's ``hash`` is salted per process, so the take id is hashed with SHA-256.
    """
    digest = int.from_bytes(hashlib.sha256(take_id.encode("utf-8")).digest()[:8], "little")
    return np.random.default_rng([int(seed), digest])


def _normal(rng: np.random.Generator, sigma: float, shape: tuple[int, ...]) -> np.ndarray:
    """N(0, sigma^2) samples; exact zeros and no draw at all when sigma is zero."""
    if sigma == 0:
        return np.zeros(shape)
    return rng.normal(0.0, sigma, shape)


def random_rotations(rng: np.random.Generator, rms_angle: float, n: int) -> np.ndarray:
    """n isotropic random rotations whose angle has RMS ``rms_angle`` (radians).

    Rotation vector ~ N(0, s^2 I3) with s = rms / sqrt(3), so E|rotvec|^2 = rms^2.
    """
    if rms_angle == 0:
        return rot.identity((n,))
    return rot.from_rotvec(rng.normal(0.0, rms_angle / np.sqrt(3.0), (n, 3)))


@dataclass
class SessionErrors:
    """Errors fixed for one take (one "session" of wearing the rig)."""

    imu_world_yaw: float          # phi, rad: v_tracker = R_z(phi) v_imu (what eq. 7 recovers)
    mounting_error: np.ndarray    # (S, 4) rotation in the bone frame: true mounting = E * nominal
    heading_drift_rate: np.ndarray  # (S,) rad/s, yaw drift of each sensor's world
    acc_bias: np.ndarray          # (S, 3) m/s^2, sensor frame
    clock_offset: np.ndarray      # (S,) s: sample i of IMU k describes time t_i + offset_k
    tracker_clock_offset: float   # s
    tracker_offset: np.ndarray    # (3,) m, tracker world (x, y horizontal; z floor height)


def draw_session(profile: NoiseProfile, num_sites: int,
                 rng: np.random.Generator) -> SessionErrors:
    p = profile
    yaw = 0.0
    if p.imu_world_yaw_deg:
        yaw = float(rng.uniform(-p.imu_world_yaw_deg, p.imu_world_yaw_deg) * DEG)
        yaw = float(np.arctan2(np.sin(yaw), np.cos(yaw)))
    # Residual sensor-to-bone error: a few degrees per sensor per session.
    mounting = random_rotations(rng, p.mounting_error_deg * DEG, num_sites)
    # BNO080/BNO085 datasheet 1000-3927 (game rotation vector): heading drift 0.5 deg/min;
    # used as the std of a constant drift rate per sensor.
    drift = _normal(rng, p.heading_drift_deg_per_min * DEG / 60.0, (num_sites,))
    # BNO080/BNO085 datasheet 1000-3927: accelerometer accuracy 0.3 m/s^2, here the RMS
    # magnitude of a constant bias vector, i.e. 0.3 / sqrt(3) per axis.
    bias = _normal(rng, p.acc_bias_mps2 / np.sqrt(3.0), (num_sites, 3))
    # Clock offsets of a few milliseconds.
    clock = _normal(rng, p.clock_offset_ms * 1e-3, (num_sites,))
    tracker_clock = float(_normal(rng, p.clock_offset_ms * 1e-3, (1,))[0])
    # Sansone et al. 2021 (SteamVR 1.0, doi:10.1007/s10055-021-00584-5): accuracy
    # 0.5 cm in the floor plane, 1.7 cm vertically, a random offset per acquisition.
    offset = np.concatenate([_normal(rng, p.tracker_offset_xy_m, (2,)),
                             _normal(rng, p.tracker_floor_offset_m, (1,))])
    return SessionErrors(yaw, mounting, drift, bias, clock, tracker_clock, offset)


def sample_times(times: np.ndarray, errors: SessionErrors, profile: NoiseProfile,
                 rng: np.random.Generator, lo: float, hi: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """True times the samples describe: (T, S) for the IMUs and (T,) for the tracker.

    Sample i is stamped t_i (the model clock) but was taken at t_i + clock offset + jitter,
    clipped to [lo, hi] (the span of the source take). Jitter: a few milliseconds; a BLE
    link delivers on a connection interval of >= 7.5 ms.
    """
    t = np.asarray(times, dtype=np.float64)
    s = errors.clock_offset.shape[0]
    jitter = profile.timing_jitter_ms * 1e-3
    imu = t[:, None] + errors.clock_offset[None, :] + _normal(rng, jitter, (t.size, s))
    trk = t + errors.tracker_clock_offset + _normal(rng, jitter, (t.size,))
    if profile.clock_offset_ms or profile.timing_jitter_ms:
        imu = np.clip(imu, lo, hi)
        trk = np.clip(trk, lo, hi)
    else:
        imu = np.repeat(t[:, None], s, axis=1)
        trk = t.copy()
    return imu, trk


def gauss_markov(rng: np.random.Generator, sigma: float, tau: float, dt: float,
                 shape: tuple[int, ...]) -> np.ndarray:
    """First-order Gauss-Markov process along axis 0, stationary from the first sample.

    x_i = rho x_{i-1} + sqrt(1 - rho^2) sigma n_i, rho = exp(-dt / tau): std ``sigma`` at
    every sample, autocorrelation exp(-|lag| / tau).
    """
    if sigma == 0:
        return np.zeros(shape)
    rho = float(np.exp(-dt / tau))
    x = rng.normal(0.0, sigma, shape)
    x[1:] *= np.sqrt(1.0 - rho * rho)
    for i in range(1, x.shape[0]):       # (scipy.signal.lfilter would cost a 3 s import)
        x[i] += rho * x[i - 1]
    return x


def orientation_error(times: np.ndarray, errors: SessionErrors, profile: NoiseProfile,
                      rng: np.random.Generator, rate_hz: float) -> np.ndarray:
    """(T, S, 4) world-frame error rotations E: measured = E * true (IMU world).

    E = R_z(yaw error) * R(tilt error about x and y). Tilt: CEVA BNO080/BNO085 datasheet
    1000-3927, game rotation vector dynamic error 2.5 deg (RMS tilt angle, so 2.5 / sqrt(2)
    per axis), correlated over ``orientation_tilt_tau_s`` (an assumption, see the YAML).
    Yaw: constant drift rate (BNO08x: 0.5 deg/min) plus the angle random walk of the gyro
    rate noise (Xsens MTi-1: 0.007 deg/s/sqrt(Hz)), both zero at the take's start.
    """
    t = np.asarray(times, dtype=np.float64)
    n, s = t.size, errors.heading_drift_rate.shape[0]
    dt = 1.0 / rate_hz
    p = profile
    tilt_sigma = p.orientation_tilt_deg * DEG / np.sqrt(2.0)
    tilt = gauss_markov(rng, tilt_sigma, p.orientation_tilt_tau_s, dt, (n, s, 2))
    yaw = errors.heading_drift_rate[None, :] * (t - t[0])[:, None]
    if p.gyro_noise_dps_rthz:
        # Angle random walk: the ARW coefficient (deg/sqrt(s)) equals the rate noise density.
        steps = rng.normal(0.0, p.gyro_noise_dps_rthz * DEG * np.sqrt(dt), (n, s))
        steps[0] = 0.0
        yaw = yaw + np.cumsum(steps, axis=0)
    if not (tilt_sigma or np.any(yaw)):
        return rot.identity((n, s))
    tilt_q = rot.from_rotvec(np.concatenate([tilt, np.zeros((n, s, 1))], axis=-1))
    return rot.multiply(rot.from_yaw(yaw), tilt_q)


def accel_white_noise(rng: np.random.Generator, profile: NoiseProfile, rate_hz: float,
                      shape: tuple[int, ...]) -> np.ndarray:
    """Accelerometer white noise, m/s^2, std = density * sqrt(noise bandwidth).

    TDK InvenSense ICM-20948 datasheet DS-000189: 230 ug/sqrt(Hz). The output is low-passed
    to the stream rate, so the bandwidth defaults to half the model rate (15 Hz at 30 Hz:
    0.0087 m/s^2).
    """
    bw = profile.acc_bandwidth_hz or rate_hz / 2.0
    sigma = profile.acc_noise_ug_rthz * 1e-6 * STANDARD_GRAVITY * np.sqrt(bw)
    return _normal(rng, sigma, shape)


def accel_noise_std(profile: NoiseProfile, rate_hz: float) -> float:
    bw = profile.acc_bandwidth_hz or rate_hz / 2.0
    return float(profile.acc_noise_ug_rthz * 1e-6 * STANDARD_GRAVITY * np.sqrt(bw))


def tracker_jitter(rng: np.random.Generator, profile: NoiseProfile, n: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample head tracker noise: position (n, 3) m and world-frame rotation (n, 4).

    Position: ``tracker_jitter_m`` per axis, millimetre level (Niehorster et al. 2017:
    high precision on the HTC Vive; Bauer et al. 2021: Vive Pro readings reproducible
    within a few mm; Kulozik & Jarrasse 2024: inside-out tracker precision 4.98 mm).
    Orientation: ``tracker_orientation_jitter_deg`` per axis (an assumption).
    """
    pos = _normal(rng, profile.tracker_jitter_m, (n, 3))
    if not profile.tracker_orientation_jitter_deg:
        return pos, rot.identity((n,))
    rv = rng.normal(0.0, profile.tracker_orientation_jitter_deg * DEG, (n, 3))
    return pos, rot.from_rotvec(rv)


def dropout_mask(rng: np.random.Generator, profile: NoiseProfile, rate_hz: float,
                 n: int) -> np.ndarray:
    """(n,) True where the head tracker has lost tracking.

    Losses arrive as a Poisson process (``tracker_dropouts_per_min``) and last
    U(tracker_dropout_s) seconds each: a fraction of a second (Niehorster et al. 2017 saw
    brief losses on the HTC Vive). The rate is an assumption.
    """
    lost = np.zeros(n, dtype=bool)
    if not profile.tracker_dropouts_per_min or n == 0:
        return lost
    duration = n / rate_hz
    count = rng.poisson(profile.tracker_dropouts_per_min / 60.0 * duration)
    starts = rng.uniform(0.0, duration, count)
    lengths = rng.uniform(profile.tracker_dropout_s[0], profile.tracker_dropout_s[1], count)
    t = np.arange(n) / rate_hz
    for a, d in zip(starts, lengths, strict=True):
        lost |= (t >= a) & (t < a + d)
    return lost


def packet_loss_mask(rng: np.random.Generator, profile: NoiseProfile,
                     shape: tuple[int, ...]) -> np.ndarray:
    """True where an IMU sample never arrived (independent losses; rate is an assumption)."""
    if not profile.packet_loss:
        return np.zeros(shape, dtype=bool)
    return rng.random(shape) < profile.packet_loss


def hold_last(values: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """Replace lost samples (axis 0) by the last one received, as a streaming consumer does.

    ``lost`` is (T,) or (T, S) matching the leading axes of ``values``. Samples lost before
    the first one received take that first one.
    """
    if not np.any(lost):
        return values
    n = lost.shape[0]
    idx = np.where(lost, 0, np.arange(n).reshape((n,) + (1,) * (lost.ndim - 1)))
    idx = np.maximum.accumulate(idx, axis=0)
    first = np.argmax(~lost, axis=0)            # first received sample per stream
    idx = np.where(lost & (np.cumsum(~lost, axis=0) == 0), first, idx)
    if lost.ndim == 1:
        return values[idx]
    cols = np.arange(lost.shape[1])[None, :]
    return values[idx, cols]
