"""The mocap player node: a mocap take (BVH, ASF/AMC, a shared-data take id) as live sensors.

Publishes six sensor_msgs/Imu (REP-145) at ``imu_rate_hz`` and the head tracker as
geometry_msgs/PoseStamped at ``tracker_rate_hz``, with a noise profile of config/synth.yaml
(``synth.playback.live_events``: the same virtual sensors as training and eval), and the
ground truth as TF under ``gt_prefix`` (one flat transform per joint from the tracking
frame) plus ``gt/markers``. Samples go out in real time, each stamped with the time it
describes on the node's clock; a loop continues the clock forward.

``wait_for_subscribers``: start once every input topic has that many subscribers (the demo
and tests start nothing before the estimator listens, so no sample is lost). ``gate`` (a
``threading.Event``, composition only): start, besides, only once it is set (the demo sets
it when its bag recorder has matched every recorded publisher).

Start-up: the node is up and spinning at once; the take is read and its sensors
synthesized on the playing thread, with a log line per step. Reading a take from a
compressed archive (the shared data's cmu.tar.xz, 23 MB of xz) and synthesizing it takes
seconds, and so does importing scipy: both happen there, not before the node exists. A
take that cannot be read stops the node with status 2 and the reason.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Imu
from tf2_msgs.msg import TFMessage

from .. import skeleton
from . import markers, topics, wire
from .parameters import ParameterSpec, declare_checked
from .spinning import run_node

if TYPE_CHECKING:
    from ..synth.playback import SensorEvents

DEMO_TAKE = "cmu/amc/13_30"
TRACKER = len(skeleton.SENSOR_SITES)   # event kind of the head tracker (synth.playback's)
GT = TRACKER + 1         # event kind: a ground-truth frame

PARAMETERS = (
    ParameterSpec("take", DEMO_TAKE, "mocap file, folder with one take, or shared-data take id"),
    ParameterSpec("joint_map", "", "joint map YAML for a skeleton without a preset"),
    ParameterSpec("synth_config", "", "synth YAML (empty: the package's config/synth.yaml)"),
    ParameterSpec("noise", "realistic", "noise profile of the synth config: clean | realistic"),
    ParameterSpec("seed", 0, "random seed of the sensor errors"),
    ParameterSpec("imu_rate_hz", 60.0, "IMU sample rate"),
    ParameterSpec("tracker_rate_hz", 72.0, "head tracker rate"),
    ParameterSpec("acceleration", "specific_force", "specific_force (REP-145) | free"),
    ParameterSpec("loop", False, "play again from the start when done"),
    ParameterSpec("publish_gt", True, "ground truth TF and markers"),
    ParameterSpec("gt_prefix", topics.GT_PREFIX, "frame prefix of the ground-truth joints"),
    ParameterSpec("tracking_frame", topics.TRACKING_FRAME, "frame of the head tracker's world"),
    ParameterSpec("wait_for_subscribers", 0, "start once each input topic has this many"),
    ParameterSpec("reliable", False, "sensor topics reliable (depth 100) instead of the "
                  "sensor-data QoS: a reliable recorder in another process then loses none"),
    ParameterSpec("wait_timeout_s", 30.0, "give up waiting for subscribers after this"),
)


class MocapPlayerNode(Node):
    def __init__(self, events: SensorEvents | None = None,
                 gate: threading.Event | None = None, **kwargs):
        super().__init__(kwargs.pop("node_name", "mocap_player"), **kwargs)
        self.gate = gate
        p = declare_checked(self, PARAMETERS)
        self.frame = str(p["tracking_frame"])
        self.gt_prefix = str(p["gt_prefix"])
        self.loop = bool(p["loop"])
        self.publish_gt = bool(p["publish_gt"])
        self.wait_for = int(p["wait_for_subscribers"])
        self.wait_timeout = float(p["wait_timeout_s"])
        # Publishers of every site exist from the start (a listener can match them while
        # the take loads); the take's own sites are checked against them when it is read.
        # Best effort like a sensor driver by default. Reliable for the demo's bag: across
        # processes, best effort drops samples when the machine is busy (a reliable writer
        # still serves the estimator's best-effort reader, and resends to the recorder).
        sensor_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE) \
            if bool(p["reliable"]) else qos_profile_sensor_data
        self.pub_imu = {site: self.create_publisher(Imu, topics.imu_topic(site), sensor_qos)
                        for site in skeleton.SENSOR_SITES}
        self.pub_head = self.create_publisher(PoseStamped, topics.HEAD_TRACKER_POSE,
                                              sensor_qos)
        self.pub_tf = self.create_publisher(TFMessage, topics.TF, 100)
        self.pub_gt_markers = self.create_publisher(markers.MarkerArray, topics.GT_MARKERS, 10)
        self.events: SensorEvents | None = None
        self.failed: str | None = None      # why the take could not be played
        self.ready = threading.Event()      # the take is read and synthesized
        self.done = threading.Event()       # set when a non-looping play ends (or failed)
        self.started = threading.Event()
        self.start_stamp = float("nan")     # node clock at the first sample (stamp base)
        self.published = 0
        self.loops = 0
        self._stop = threading.Event()
        if events is not None:
            self._use(events)
        self._thread = threading.Thread(target=self._load_and_run, args=(dict(p),),
                                        name="mocap_player", daemon=True)
        self._thread.start()

    def _load(self, p: dict) -> SensorEvents:
        """Read the take and synthesize its sensors (seconds: see the module doc)."""
        log = self.get_logger()
        log.info(f"loading {p['take']} ...")
        from ..mocap.retarget import JointMap
        from ..mocap.sources import resolve_take
        from ..synth.playback import live_events
        from ..synth.settings import load_settings

        jmap = JointMap.from_yaml(p["joint_map"]) if p["joint_map"] else None
        settings = load_settings(p["synth_config"] or None)
        settings.profile(str(p["noise"]))         # an unknown profile fails before reading
        take = resolve_take(p["take"], jmap)
        if self._stop.is_set():
            raise InterruptedError
        log.info(f"{take.take_id}: read; synthesizing the sensors ...")
        return live_events(take, settings, str(p["noise"]), int(p["seed"]),
                           float(p["imu_rate_hz"]), float(p["tracker_rate_hz"]),
                           str(p["acceleration"]))

    def _use(self, events: SensorEvents) -> None:
        from ..synth.playback import TRACKER as EVENT_TRACKER

        assert EVENT_TRACKER == TRACKER, "synth.playback numbers its sensors otherwise"
        unknown = [s for s in events.sites if s not in self.pub_imu]
        if unknown:
            raise ValueError(f"sensor sites {unknown} are not the rig's {skeleton.SENSOR_SITES}")
        self.events = events
        self._schedule = self._build_schedule()
        self.ready.set()
        self.get_logger().info(
            f"{events.take_id}: {events.duration_s:.1f} s, {events.num_events} samples "
            f"(IMUs {events.imu_rate_hz:g} Hz, tracker {events.tracker_rate_hz:g} Hz, "
            f"noise {events.profile})")

    def _load_and_run(self, p: dict) -> None:
        if self.events is None:
            try:
                self._use(self._load(p))
            except InterruptedError:
                return
            except (ValueError, OSError) as e:     # a bad take, joint map or synth config
                if not self._stop.is_set():
                    self.failed = str(e)
                    self.get_logger().error(f"cannot play {p['take']}: {e}")
                self.done.set()
                return
        self._run()

    def _build_schedule(self):
        """(time, kind, index) of every message, in time order; kind GT for truth frames."""
        ev = self.events
        assert ev is not None
        t = [ev.stamps]
        kind = [ev.sensor]
        idx = [np.arange(ev.num_events)]
        if self.publish_gt:
            t.append(ev.truth_times)
            kind.append(np.full(len(ev.truth_times), GT))
            idx.append(np.arange(len(ev.truth_times)))
        t_all, k_all, i_all = (np.concatenate(a) for a in (t, kind, idx))
        order = np.lexsort((k_all, t_all))
        return t_all[order], k_all[order], i_all[order]

    def _wait_for_subscribers(self) -> bool:
        if self.wait_for <= 0:
            return True
        deadline = time.monotonic() + self.wait_timeout
        assert self.events is not None
        pubs = [*(self.pub_imu[s] for s in self.events.sites), self.pub_head]
        while time.monotonic() < deadline and not self._stop.is_set():
            if all(p.get_subscription_count() >= self.wait_for for p in pubs):
                return True
            time.sleep(0.02)
        missing = [p.topic_name for p in pubs if p.get_subscription_count() < self.wait_for]
        self.get_logger().error(f"no subscriber on {', '.join(missing)} within "
                                f"{self.wait_timeout:g} s: not playing")
        return False

    def _run(self) -> None:
        assert self.events is not None
        if not self._wait_for_subscribers():
            self.done.set()
            return
        while self.gate is not None and not self.gate.wait(0.05):
            if self._stop.is_set():
                self.done.set()
                return
        times, kinds, index = self._schedule
        if len(times) == 0:
            self.done.set()
            return
        t_first = float(times[0])
        period = float(times[-1] - t_first) + 1.0 / self.events.imu_rate_hz
        base = self.get_clock().now().nanoseconds * 1e-9 - t_first
        self.start_stamp = base + t_first
        wall0 = time.monotonic()
        self.started.set()
        while not self._stop.is_set():
            for t, k, i in zip(times.tolist(), kinds.tolist(), index.tolist(), strict=True):
                delay = (t - t_first) + self.loops * period - (time.monotonic() - wall0)
                if delay > 0 and self._stop.wait(delay):
                    return
                try:
                    self._publish(int(k), int(i), base + t + self.loops * period)
                except Exception as e:           # a shutting-down context: stop quietly
                    if rclpy.ok(context=self.context):
                        self.get_logger().error(f"publishing failed: {e}")
                    return
            if not self.loop:
                break
            self.loops += 1
        self.get_logger().info(f"{self.events.take_id}: played {self.published} messages "
                               f"({self.loops + 1} pass(es))")
        self.done.set()

    def _publish(self, kind: int, i: int, stamp: float) -> None:
        ev = self.events
        assert ev is not None
        if kind < TRACKER:
            site = ev.sites[kind]
            self.pub_imu[site].publish(wire.imu_message(stamp, topics.imu_frame(site),
                                                        ev.orientation[i], ev.vector[i]))
        elif kind == TRACKER:
            self.pub_head.publish(wire.pose_stamped_message(stamp, self.frame, ev.vector[i],
                                                            ev.orientation[i]))
        else:
            truth = ev.truth
            tfs = [(self.frame, self.gt_prefix + name, truth.positions[i, j],
                    truth.rotations[i, j]) for j, name in enumerate(skeleton.JOINTS)]
            self.pub_tf.publish(wire.tf_message(stamp, tfs))
            self.pub_gt_markers.publish(markers.skeleton_markers(
                stamp, self.frame, truth.positions[i], "gt", 2, ns="gt", color="truth",
                label="ground truth"))
        self.published += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def destroy_node(self):
        self.stop()
        return super().destroy_node()


def _finished(node: MocapPlayerNode) -> bool:
    return node.done.is_set() and (not node.loop or node.failed is not None)


def _status(node: MocapPlayerNode) -> int:
    return 2 if node.failed is not None else 0


def main(argv: list[str] | None = None) -> int:
    return run_node(MocapPlayerNode, "mocap_player", argv, until=_finished, exit_code=_status)


if __name__ == "__main__":
    sys.exit(main())
