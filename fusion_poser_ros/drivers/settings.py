"""Typed settings of the live rig (``config/live.yaml``): serial drivers and head tracker.

Read by ``config.load`` (unknown keys refused, file and key named). Angles in degrees in the
file, radians inside. Every body site (``skeleton.SENSOR_SITES``) must be served by exactly
one sensor of one driver.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from .. import config, skeleton
from . import PROTOCOLS, SINGLE_SENSOR_PROTOCOLS

DEFAULT_PATH = config.CONFIG_DIR / "live.yaml"
HEAD_TRACKER_SOURCES = ("topic", "tf")
_ROS_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_ROS_TOPIC = re.compile(r"^~?/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")


def valid_node_name(name: str) -> bool:
    return bool(_ROS_NAME.match(name))


@dataclass
class SensorSettings:
    """One IMU on a port: its body site, and where its samples are published."""

    site: str
    topic: str | None = None        # null: imu/<site>/data (ros/topics.py)
    frame_id: str | None = None     # null: imu_<site>

    @property
    def topic_name(self) -> str:
        return self.topic or f"imu/{self.site}/data"

    @property
    def frame(self) -> str:
        return self.frame_id or f"imu_{self.site}"


@dataclass
class DriverSettings:
    """One serial port, one node."""

    name: str                       # node name
    port: str
    protocol: str                   # xbus | bno08x_rvc | text
    baud: int = 115200
    # Sensor id on this port -> site. Single-sensor protocols have one entry, id 0.
    sensors: dict[str, SensorSettings] = field(default_factory=dict)
    orientation_stddev_deg: float | None = None     # null: unknown (covariance zeros)
    acceleration_stddev_mps2: float | None = None
    # Where the sensor clock wraps, in its ticks; null: the protocol's default. xbus: 2^32
    # on the MTi 1/600-series, 864000000 (daily) on the MTi 10/100-series; null follows
    # the device (``xbus.XbusParser``: the family it reports, or its SampleTimeFine).
    clock_wrap_ticks: int | None = None
    use_sensor_clock: bool = True   # false: stamp samples with their arrival time
    gravity_mps2: float = 9.81      # adds gravity back to free acceleration
    reopen_s: float = 1.0           # retry period when the port is missing or fails

    def sensor_ids(self) -> dict[int, SensorSettings]:
        return {int(k): v for k, v in self.sensors.items()}

    @property
    def orientation_variance(self) -> float | None:
        s = self.orientation_stddev_deg
        return None if s is None else math.radians(s) ** 2

    @property
    def acceleration_variance(self) -> float | None:
        s = self.acceleration_stddev_mps2
        return None if s is None else s ** 2

    def check(self, where: str) -> None:
        err = config.ConfigError
        if not _ROS_NAME.match(self.name):
            raise err(f"{where}.name: {self.name!r} is not a valid ROS node name")
        if not self.port:
            raise err(f"{where}.port: empty")
        if self.protocol not in PROTOCOLS:
            raise err(f"{where}.protocol: expected one of {PROTOCOLS}, got {self.protocol!r}")
        if self.baud <= 0:
            raise err(f"{where}.baud: must be > 0")
        if not self.sensors:
            raise err(f"{where}.sensors: at least one sensor")
        for key in self.sensors:
            if not key.isdigit() or int(key) > 255:
                raise err(f"{where}.sensors.{key}: sensor ids are integers 0-255")
        if self.protocol in SINGLE_SENSOR_PROTOCOLS and list(self.sensor_ids()) != [0]:
            raise err(f"{where}.sensors: protocol {self.protocol} has one sensor, id 0 "
                      f"(got ids {sorted(self.sensor_ids())})")
        for key, s in self.sensors.items():
            if s.site not in skeleton.SENSOR_SITES:
                raise err(f"{where}.sensors.{key}.site: {s.site!r} is not one of "
                          f"{', '.join(skeleton.SENSOR_SITES)}")
            if not _ROS_TOPIC.match(s.topic_name):
                raise err(f"{where}.sensors.{key}.topic: {s.topic_name!r} is not a valid "
                          "topic name")
            if not s.frame:
                raise err(f"{where}.sensors.{key}.frame_id: empty")
        for key in ("orientation_stddev_deg", "acceleration_stddev_mps2"):
            v = getattr(self, key)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise err(f"{where}.{key}: must be >= 0 or null")
        if self.clock_wrap_ticks is not None and self.clock_wrap_ticks <= 0:
            raise err(f"{where}.clock_wrap_ticks: must be > 0 or null")
        if not self.gravity_mps2 > 0:
            raise err(f"{where}.gravity_mps2: must be > 0")
        if not self.reopen_s > 0:
            raise err(f"{where}.reopen_s: must be > 0")


@dataclass
class HeadTrackerSettings:
    source: str = "topic"           # topic: geometry_msgs/PoseStamped | tf: a frame on /tf
    topic: str = "head_tracker/pose"
    tf_parent: str = "tracking"     # for source: tf
    tf_child: str = "hmd"


@dataclass
class LiveSettings:
    body_id: str = "1"
    tracking_frame: str = "tracking"
    estimator_config: str = "estimator_low_latency.yaml"   # relative to this file's folder
    head_tracker: HeadTrackerSettings = field(default_factory=HeadTrackerSettings)
    drivers: list[DriverSettings] = field(default_factory=list)
    source: str | None = config.source_field()   # the file read (estimator_config, messages)

    def estimator_path(self) -> Path:
        p = Path(self.estimator_config)
        if p.is_absolute() or self.source is None:
            return p
        return Path(self.source).parent / p

    def driver(self, name: str) -> DriverSettings:
        for d in self.drivers:
            if d.name == name:
                return d
        names = ", ".join(d.name for d in self.drivers)
        raise config.ConfigError(f"{self.source or 'live'}: no driver named "
                                 f"{name!r} (drivers: {names})")

    def site_topics(self) -> dict[str, str]:
        return {s.site: s.topic_name for d in self.drivers for s in d.sensors.values()}

    def check(self, where: str = "live") -> None:
        err = config.ConfigError
        if not self.drivers:
            raise err(f"{where}.drivers: at least one driver")
        seen: dict[str, str] = {}
        for i, d in enumerate(self.drivers):
            d.check(f"{where}.drivers[{i}]")
            for key, s in d.sensors.items():
                here = f"drivers[{i}].sensors.{key}"
                if s.site in seen:
                    raise err(f"{where}.{here}: site {s.site!r} already served by "
                              f"{seen[s.site]}; every site appears exactly once")
                seen[s.site] = here
        missing = [s for s in skeleton.SENSOR_SITES if s not in seen]
        if missing:
            raise err(f"{where}.drivers: no sensor for site(s) {', '.join(missing)}; every "
                      f"site appears exactly once")
        for key in ("name", "port"):
            values = [getattr(d, key) for d in self.drivers]
            if len(set(values)) != len(values):
                raise err(f"{where}.drivers: two drivers share one {key} ({values})")
        topics = list(self.site_topics().values())
        if len(set(topics)) != len(topics):
            raise err(f"{where}.drivers: two sensors share one topic ({topics})")
        h = self.head_tracker
        if h.source not in HEAD_TRACKER_SOURCES:
            raise err(f"{where}.head_tracker.source: expected one of {HEAD_TRACKER_SOURCES}, "
                      f"got {h.source!r}")
        if not self.body_id or not self.tracking_frame:
            raise err(f"{where}: body_id and tracking_frame must not be empty")


def load_live_settings(path: str | Path | None = None) -> LiveSettings:
    """Read and check ``config/live.yaml`` (or ``path``); errors name the file and key."""
    return config.load_settings_file(LiveSettings, path, DEFAULT_PATH)


def driver_from_dict(data: dict, where: str = "parameters") -> DriverSettings:
    """One driver entry from a plain mapping (the node's direct parameters), checked."""
    settings = config.from_dict(DriverSettings, data, where)
    settings.check(where)
    return settings


def topic_mismatches(live: LiveSettings, estimator) -> list[str]:
    """Sites whose live topic differs from the estimator's (``EstimatorSettings``)."""
    out = []
    topics = live.site_topics()
    for site, imu in estimator.sites.items():
        if site in topics and topics[site] != imu.topic:
            out.append(f"{site}: live publishes {topics[site]}, estimator reads {imu.topic}")
    return out
