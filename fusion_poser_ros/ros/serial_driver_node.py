"""serial_driver: one serial port of IMUs -> ``sensor_msgs/Imu`` per sensor (REP-145).

Parameters, either a rig file entry::

    config   path to live.yaml (drivers.settings)      driver   which entry, by name

or the entry itself (``drivers.settings.DriverSettings``; ``sites`` is a list, with
``sensor_ids`` defaulting to 0, 1, ... and optional ``topics`` / ``frame_ids``)::

    port protocol baud sites|site sensor_ids topics frame_ids orientation_stddev_deg
    acceleration_stddev_mps2 clock_wrap_ticks use_sensor_clock gravity_mps2 reopen_s

Malformed or unknown parameters stop the node at start with a message naming the key
(exit status 2). The node name defaults to the ``driver`` entry's name when it is given on
the command line. A missing or failing port is logged and retried every ``reopen_s``; the
node never exits on port or data errors. ``~/status`` (diagnostic_msgs/DiagnosticArray,
1 Hz) carries the port state, the parser's counters and the fitted clock.

Stamps are ROS time mapped from each sample's sensor clock (``drivers.clock``); messages
are written by ``ros.wire.imu_message`` only (serialized: the message
``ros.conversions.imu_message`` builds, at a fifth of its cost). Free acceleration (Xsens)
is published as specific force (``drivers.samples.as_specific_force``).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import serial
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu

from .. import config
from ..drivers import make_parser, settings
from ..drivers.clock import SensorClock
from ..drivers.samples import ImuSample, as_specific_force
from ..drivers.settings import DriverSettings, driver_from_dict, load_live_settings
from . import wire
from .parameters import ParameterSpec, declare_checked
from .spinning import run_node

DEFAULT_NODE_NAME = "serial_driver"
# Expected type of every parameter (float also takes an integer: `-p x:=1` is an integer).
TYPES: dict[str, str] = {
    "config": "str", "driver": "str",
    "port": "str", "protocol": "str", "baud": "int", "site": "str", "sites": "str[]",
    "sensor_ids": "int[]", "topics": "str[]", "frame_ids": "str[]",
    "orientation_stddev_deg": "float", "acceleration_stddev_mps2": "float",
    "clock_wrap_ticks": "int", "use_sensor_clock": "bool", "gravity_mps2": "float",
    "reopen_s": "float",
}
# Declared without a default (unset: not given) and of any type, so that only the
# parameters set reach ``settings_from_parameters``, which checks their types.
PARAMETERS = [ParameterSpec(k, None, f"{t} (see the node's module doc)", any_type=True)
              for k, t in TYPES.items()]
_SCALARS = ("orientation_stddev_deg", "acceleration_stddev_mps2", "clock_wrap_ticks",
            "use_sensor_clock", "gravity_mps2", "reopen_s", "port", "protocol", "baud")
STATUS_PERIOD_S = 1.0
STALE_S = 1.0            # no sample for this long on an open port: WARN


def _typed(key: str, value: Any) -> Any:
    """``value`` if it has the type TYPES[key] names; ConfigError naming key otherwise."""
    want = TYPES[key]
    ok = {
        "str": lambda v: isinstance(v, str),
        "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "float": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
        "bool": lambda v: isinstance(v, bool),
        "str[]": lambda v: isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v),
        "int[]": lambda v: isinstance(v, (list, tuple)) and all(
            isinstance(x, int) and not isinstance(x, bool) for x in v),
    }[want]
    if not ok(value):
        raise config.ConfigError(f"parameter {key!r}: expected {want}, got {value!r}")
    if want == "float":
        return float(value)
    if want.endswith("[]"):
        return list(value)
    return value


def settings_from_parameters(values: dict[str, Any], node_name: str) -> DriverSettings:
    """The driver entry the parameters describe (``values``: only the parameters set)."""
    values = {k: _typed(k, v) for k, v in values.items()}
    direct = sorted(k for k in values if k not in ("config", "driver"))
    if "config" in values:
        if direct:
            raise config.ConfigError(f"parameter {direct[0]!r}: give either config (and "
                                     "driver) or the driver's own parameters, not both")
        live = load_live_settings(values["config"])
        if "driver" in values:
            return live.driver(values["driver"])
        if len(live.drivers) == 1:
            return live.drivers[0]
        raise config.ConfigError(f"parameter 'driver': {values['config']} has "
                                 f"{len(live.drivers)} drivers; name one")
    if "driver" in values:
        raise config.ConfigError("parameter 'driver': needs the config parameter")
    for key in ("port", "protocol"):
        if key not in values:
            raise config.ConfigError(f"parameter {key!r}: missing (set config and driver, "
                                     "or port, protocol and sites)")
    if "site" in values and "sites" in values:
        raise config.ConfigError("parameter 'site': give site or sites, not both")
    sites = [values["site"]] if "site" in values else values.get("sites", [])
    if not sites:
        raise config.ConfigError("parameter 'sites': missing (the body site of each sensor)")
    ids = values.get("sensor_ids", list(range(len(sites))))
    lists = {"sensor_ids": ids, "topics": values.get("topics"),
             "frame_ids": values.get("frame_ids")}
    for key, lst in lists.items():
        if lst is not None and len(lst) != len(sites):
            raise config.ConfigError(f"parameter {key!r}: {len(lst)} values for "
                                     f"{len(sites)} sites")
    sensors: dict[str, dict[str, Any]] = {}
    for i, (sid, site) in enumerate(zip(ids, sites, strict=True)):
        entry: dict[str, Any] = {"site": site}
        if values.get("topics"):
            entry["topic"] = values["topics"][i]
        if values.get("frame_ids"):
            entry["frame_id"] = values["frame_ids"][i]
        sensors[str(sid)] = entry
    data: dict[str, Any] = {"name": node_name, "sensors": sensors}
    data.update({k: values[k] for k in _SCALARS if k in values})
    return driver_from_dict(data, "parameters")


class SerialDriverNode(Node):
    def __init__(self, node_name: str = DEFAULT_NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        # Before the parameters are read: a node that refuses them is still destroyed.
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name="serial_reader",
                                        daemon=True)
        self.settings = self._read_parameters()
        s = self.settings
        self.parser = make_parser(s.protocol, s.clock_wrap_ticks)
        self.clock_map = SensorClock(wrap_s=self.parser.clock.wrap_s)
        self._orientation_var = s.orientation_variance
        self._acceleration_var = s.acceleration_variance
        qos = QoSProfile(depth=50)
        self._outputs: dict[int, tuple[Any, str]] = {
            sid: (self.create_publisher(Imu, sensor.topic_name, qos), sensor.frame)
            for sid, sensor in s.sensor_ids().items()}
        self._status_pub = self.create_publisher(DiagnosticArray, "~/status", 10)
        self._lock = threading.Lock()
        self._port_state = "not opened yet"
        self._port_open = False
        self._port_errors = 0
        self._unconfigured: dict[int, int] = {}
        self._published = 0
        self._last_sample_wall = 0.0
        self._last_diagnosis: str | None = None
        self.create_timer(STATUS_PERIOD_S, self._publish_status)
        self.get_logger().info(
            f"{s.protocol} on {s.port} at {s.baud} baud: "
            + ", ".join(f"id {sid} -> {self._outputs[sid][0].topic_name}"
                        for sid in sorted(self._outputs)))
        self._reader.start()

    # ------------------------------------------------------------------ parameters

    def _read_parameters(self) -> DriverSettings:
        values = declare_checked(self, PARAMETERS)
        return settings_from_parameters({k: v for k, v in values.items() if v is not None},
                                        self.get_name())

    # ------------------------------------------------------------------ serial

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _set_state(self, state: str, is_open: bool) -> None:
        with self._lock:
            self._port_state, self._port_open = state, is_open

    def _read_loop(self) -> None:
        s = self.settings
        port: serial.Serial | None = None
        last_complaint: float | None = None
        while not self._stop.is_set():
            if port is None:
                try:
                    port = serial.Serial(s.port, s.baud, timeout=0.05)
                except (serial.SerialException, OSError, ValueError) as e:
                    self._set_state(f"cannot open: {e}", False)
                    if last_complaint is None or time.monotonic() - last_complaint > 10.0:
                        self.get_logger().warning(f"{s.port}: cannot open ({e}); retrying "
                                                  f"every {s.reopen_s:g} s")
                        last_complaint = time.monotonic()
                    self._stop.wait(s.reopen_s)
                    continue
                self._set_state("open", True)
                self.get_logger().info(f"{s.port}: open")
                last_complaint = None
            try:
                data = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError) as e:
                with self._lock:
                    self._port_errors += 1
                self._set_state(f"read failed: {e}", False)
                self.get_logger().warning(f"{s.port}: read failed ({e}); reopening")
                port = self._close(port)
                self._stop.wait(s.reopen_s)
                continue
            if data:
                self._handle(data, self._now())
        self._close(port)

    @staticmethod
    def _close(port: serial.Serial | None) -> None:
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass
        return None

    def _handle(self, data: bytes, arrival: float) -> None:
        with self._lock:
            samples = self.parser.feed(data)
            clock = self.parser.clock
            wrap_changed = clock.wrap_s != self.clock_map.wrap_s
            if wrap_changed:           # the parser learnt the device family: follow it
                self.clock_map.set_wrap(clock.wrap_s)
        if wrap_changed:
            self.get_logger().info(f"{self.settings.port}: sensor clock wraps at "
                                   f"{clock.wrap_s:g} s ({clock.source})")
        for sample in samples:
            self._publish(sample, arrival)

    def _publish(self, sample: ImuSample, arrival: float) -> None:
        out = self._outputs.get(sample.sensor_id)
        if out is None:
            with self._lock:
                n = self._unconfigured.get(sample.sensor_id, 0)
                self._unconfigured[sample.sensor_id] = n + 1
            if n == 0:
                self.get_logger().warning(f"{self.settings.port}: samples from sensor id "
                                          f"{sample.sensor_id}, which is not configured")
            return
        stamp = arrival
        if self.settings.use_sensor_clock and sample.sensor_time_s is not None:
            with self._lock:
                stamp = self.clock_map.stamp(sample.sensor_time_s, arrival)
        pub, frame = out
        msg = wire.imu_message(
            stamp, frame, sample.orientation_wxyz,
            as_specific_force(sample, self.settings.gravity_mps2),
            orientation_variance=self._orientation_var,
            acceleration_variance=self._acceleration_var)
        try:
            pub.publish(msg)
        except Exception as e:          # rclpy raises RCLError once the context shuts down
            if not self.context.ok():   # SIGTERM/Ctrl-C while reading: stop quietly
                self._stop.set()
                return
            self.get_logger().error(f"publish failed: {e}", throttle_duration_sec=10.0)
            return
        with self._lock:
            self._published += 1
            self._last_sample_wall = time.monotonic()

    # ------------------------------------------------------------------ status

    def status(self) -> DiagnosticStatus:
        s = self.settings
        with self._lock:
            counts = self.parser.counters.as_dict()
            errors = self.parser.counters.errors()
            diagnosis = self.parser.diagnosis()
            clock = self.parser.clock
            state, is_open = self._port_state, self._port_open
            values = {
                "port": s.port, "protocol": s.protocol, "port_open": str(is_open),
                "port_errors": str(self._port_errors), "published": str(self._published),
                "clock_resets": str(self.clock_map.resets),
                "clock_drift_ppm": f"{self.clock_map.drift_ppm:.1f}",
                "clock_wrap_s": "none" if clock.wrap_s is None else f"{clock.wrap_s:g}",
                "clock_wrap_source": clock.source,
                "diagnosis": diagnosis or "",
            }
            values.update({f"parser.{k}": str(v) for k, v in counts.items()})
            values.update({f"unconfigured_sensor.{k}": str(v)
                           for k, v in self._unconfigured.items()})
            age = time.monotonic() - self._last_sample_wall
        if diagnosis != self._last_diagnosis:
            if diagnosis:
                self.get_logger().warning(f"{s.port}: {diagnosis}")
            self._last_diagnosis = diagnosis
        level, message = status_summary(is_open, state, age, errors, diagnosis)
        return DiagnosticStatus(level=level, name=self.get_fully_qualified_name(),
                                message=message, hardware_id=s.port,
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_status(self) -> None:
        msg = DiagnosticArray(status=[self.status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(msg)

    def stop(self) -> None:
        self._stop.set()
        if self._reader.is_alive():
            self._reader.join(timeout=2.0)

    def destroy_node(self) -> None:
        self.stop()
        super().destroy_node()


def status_summary(is_open: bool, state: str, age_s: float, errors: dict[str, int],
                   diagnosis: str | None) -> tuple[int, str]:
    """Level and message of ``~/status``: ERROR while the port is closed, WARN while it is
    silent or the parser has advice (``diagnosis``), else OK. Only the parser's errors are
    counted as errors: its notes (configuration replies, messages with nothing to publish)
    are in the values, never in the message."""
    also = f": {diagnosis}" if diagnosis else ""
    if not is_open:
        return DiagnosticStatus.ERROR, state
    if age_s > STALE_S:
        return DiagnosticStatus.WARN, f"open, no samples{also}"
    message = "streaming"
    if errors:
        detail = ", ".join(f"{k} {v}" for k, v in errors.items())
        message += f" ({sum(errors.values())} errors so far: {detail})"
    return (DiagnosticStatus.WARN if diagnosis else DiagnosticStatus.OK), message + also


def _driver_name_from_args(args: list[str]) -> str | None:
    """``NAME`` of a ``-p driver:=NAME`` on the command line, unless the node is remapped."""
    name = None
    for i, a in enumerate(args):
        if a.startswith("__node:=") or a.startswith("__name:="):
            return None
        if a.startswith("driver:=") and i and args[i - 1] in ("-p", "--param"):
            name = a.split(":=", 1)[1]
    return name


def main(argv: list[str] | None = None) -> int:
    # run_node: a SIGTERM that shuts the context down while the executor builds its wait
    # set is a stop (exit 0), not a traceback; a bad configuration exits 2 with its reason.
    args = list(sys.argv if argv is None else argv)
    name = _driver_name_from_args(args)
    if name is None or not settings.valid_node_name(name):
        name = DEFAULT_NODE_NAME
    return run_node(lambda: SerialDriverNode(name), "serial_driver", args)


if __name__ == "__main__":
    sys.exit(main())
