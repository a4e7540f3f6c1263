"""A take as the time-ordered sample stream of a live rig (IMUs and tracker at their own rates).

The mocap player node publishes these samples in real time and ``synth --bag`` writes them
into a bag. A rig's IMUs and head tracker run at different rates (60 Hz and 72 Hz by
default), so the take is synthesized twice, once per rate, from the same random
generator state: the session's errors (IMU world heading, mounting errors, tracker offset)
are drawn first and are therefore the same in both, as they would be on one rig.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..take import Take
from .noise import rng_for
from .sensors import SensorStreams, synthesize
from .settings import SynthSettings

TRACKER = 6          # sensor index of the head tracker in ``SensorEvents.sensor``


@dataclass
class SensorEvents:
    """Every sample that arrived, in stamp order.

    sensor: 0-5 the IMUs in ``sites`` order, ``TRACKER`` the head tracker. For an IMU,
    orientation is its IMU-world orientation and vector its measured acceleration
    (``acceleration`` says which kind); for the tracker, its pose in the tracker world.
    """

    take_id: str
    profile: str
    sites: tuple[str, ...]
    acceleration: str                  # specific_force (REP-145) | free
    stamps: np.ndarray                 # (M,) s
    sensor: np.ndarray                 # (M,) int
    orientation: np.ndarray            # (M, 4) w, x, y, z
    vector: np.ndarray                 # (M, 3)
    truth: Take                        # ground truth at the IMU rate, tracker world
    truth_times: np.ndarray            # (T,) s
    imu_rate_hz: float
    tracker_rate_hz: float
    imu_streams: SensorStreams         # what the events were drawn from (tests, reports)
    tracker_streams: SensorStreams

    @property
    def num_events(self) -> int:
        return int(self.stamps.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.truth_times[-1] - self.truth_times[0]) if len(self.truth_times) else 0.0


def _arrived(streams: SensorStreams, acceleration: str, imus: bool):
    """(stamp, sensor, orientation, vector) of the samples of one stream that arrived."""
    if imus:
        valid = streams.imu_valid
        n, k = valid.shape
        acc = streams.specific_force if acceleration == "specific_force" else streams.free_acc
        sensor = np.broadcast_to(np.arange(k)[None, :], (n, k))
        return (streams.imu_times[valid], sensor[valid], streams.orientation[valid],
                acc[valid])
    valid = streams.tracker_valid
    return (streams.tracker_times[valid], np.full(int(valid.sum()), TRACKER),
            streams.tracker_orientation[valid], streams.tracker_position[valid])


def live_events(take: Take, settings: SynthSettings, profile: str = "realistic",
                seed: int = 0, imu_rate_hz: float = 60.0, tracker_rate_hz: float = 72.0,
                acceleration: str = "specific_force") -> SensorEvents:
    """The sample stream a rig wearing ``take`` would deliver (module doc)."""
    if acceleration not in ("specific_force", "free"):
        raise ValueError(f"acceleration must be specific_force or free, got {acceleration!r}")
    if imu_rate_hz <= 0 or tracker_rate_hz <= 0:
        raise ValueError(f"rates must be positive (imu {imu_rate_hz}, tracker {tracker_rate_hz})")
    imu = synthesize(take, dataclasses.replace(settings, rate_hz=float(imu_rate_hz)), profile,
                     rng_for(seed, take.take_id))
    trk = synthesize(take, dataclasses.replace(settings, rate_hz=float(tracker_rate_hz)), profile,
                     rng_for(seed, take.take_id))
    parts = [_arrived(imu, acceleration, True), _arrived(trk, acceleration, False)]
    stamps, sensor, q, v = (np.concatenate([p[i] for p in parts]) for i in range(4))
    order = np.lexsort((sensor, stamps))
    return SensorEvents(
        take_id=take.take_id, profile=imu.profile, sites=imu.sites, acceleration=acceleration,
        stamps=stamps[order], sensor=sensor[order].astype(np.int64), orientation=q[order],
        vector=v[order], truth=imu.truth, truth_times=imu.times,
        imu_rate_hz=float(imu_rate_hz), tracker_rate_hz=float(tracker_rate_hz),
        imu_streams=imu, tracker_streams=trk)
