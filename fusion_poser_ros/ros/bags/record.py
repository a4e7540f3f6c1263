"""Record topics into a bag: rclpy ``raw=True`` subscriptions feeding a rosbags writer.

``BagRecorder(node, path, topics)`` works inside any node; ``fusion-poser bag record`` wraps
it in its own node.

A topic is subscribed once a publisher of it appears in the graph (checked every
``discovery_period_s``): the type comes from the graph, so any topic whose type the
typestore knows can be recorded, and the QoS adapts to the publishers as rosbag2's does
(reliable only if every publisher is; transient-local durability only if every publisher
is), so best-effort sensor streams are recorded too. The publishers' offered QoS profiles
go into the bag, one per publisher, as rosbag2 records them, so a player offers them
again (a latched topic stays latched). The bag timestamp of a message is
its receive time on the node's clock (rosbag2's convention); the header stamps inside are
untouched. Messages arrive serialized and are written as they came (no decoding).

Two ways to run: the node spun by an executor (timer and subscription callbacks: the
``bag record`` command), or ``poll_period_s`` set: a thread of the recorder's own takes
every queued message of each subscription every ``poll_period_s`` (the receive time is
the middleware's, ``received_timestamp``) and discovers topics, and the node must not be
added to an executor. The second costs an executor nothing: no wait-set entries, no
callback per message. The demo composes it so, beside the estimator it records: in the
executor, the recorder's 14 subscriptions (with their default event handlers) and a
Python callback per message made the estimator's inputs queue up under load.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Iterable
from pathlib import Path

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from .. import topics as rig_topics
from .bagfile import BagWriter
from .typestore import known


def message_class(typename: str):
    """The rclpy message class of a type name such as ``sensor_msgs/msg/Imu``."""
    package, kind, name = typename.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def adapted_qos(publishers, depth: int) -> QoSProfile:
    """A subscription QoS that matches every publisher in ``publishers`` (endpoint infos)."""
    profiles = [p.qos_profile for p in publishers]
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in profiles)
    latched = bool(profiles) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                     for q in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _qos_time(duration) -> QosTime:
    ns = int(duration.nanoseconds)
    return QosTime(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def offered_profiles(publishers) -> list[Qos]:
    """The QoS each publisher (endpoint info) offers, as rosbag2 writes it into a bag (the
    graph reports no depth for a remote publisher: 0, as in rosbag2's bags)."""
    return [Qos(history=QosHistory[q.history.name], depth=int(q.depth),
                reliability=QosReliability[q.reliability.name],
                durability=QosDurability[q.durability.name],
                deadline=_qos_time(q.deadline), lifespan=_qos_time(q.lifespan),
                liveliness=QosLiveliness[q.liveliness.name],
                liveliness_lease_duration=_qos_time(q.liveliness_lease_duration),
                avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))
            for q in (p.qos_profile for p in publishers)]


def short_name(topic: str) -> str:
    """A topic as the progress line shows it: /imu/left_wrist/data -> imu/left_wrist."""
    return topic.lstrip("/").removesuffix("/data")


class BagRecorder:
    """Record ``topics`` (default: the rig's inputs, ground truth and estimator outputs)."""

    def __init__(self, node: Node, path: Path | str, topics: Iterable[str] | None = None,
                 storage: str | None = None, overwrite: bool = False, depth: int = 1000,
                 discovery_period_s: float = 0.2, poll_period_s: float | None = None):
        self.node = node
        self.depth = depth
        wanted = list(topics) if topics else list(rig_topics.RECORD_TOPICS)
        self.topics = [node.resolve_topic_name(t) for t in wanted]
        self.writer = BagWriter(path, storage, overwrite).open()
        self.counts: dict[str, int] = {}           # subscribed topic -> messages written
        self.skipped: dict[str, str] = {}          # topic -> why it is not recorded
        self._pending = set(self.topics)
        self._subs: list = []
        self._polled: list = []                     # (subscription, topic, connection)
        self._lock = threading.Lock()               # the writer is not thread-safe
        self._timer = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._discover()
        if poll_period_s is None:
            self._timer = node.create_timer(discovery_period_s, self._discover)
        else:
            self._thread = threading.Thread(
                target=self._poll, args=(float(poll_period_s), float(discovery_period_s)),
                name="bag_recorder", daemon=True)
            self._thread.start()

    @property
    def path(self) -> Path:
        return self.writer.path

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def waiting_for(self) -> list[str]:
        """Requested topics without a publisher so far."""
        return sorted(self._pending)

    def _discover(self) -> None:
        if not self._pending or not self.writer.is_open:
            return
        types = dict(self.node.get_topic_names_and_types())
        for topic in sorted(self._pending):
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers or topic not in types:
                continue
            typename = types[topic][0]
            self._pending.discard(topic)
            if len(types[topic]) > 1:
                self.node.get_logger().warning(f"{topic} has several types {types[topic]}: "
                                               f"recording {typename}")
            if not known(typename):
                self._skip(topic, f"type {typename} unknown to the typestore")
                continue
            try:
                cls = message_class(typename)
            except (ImportError, AttributeError, ValueError):
                self._skip(topic, f"type {typename} has no Python module here")
                continue
            with self._lock:
                conn = self.writer.connection(topic, typename, offered_profiles(publishers))
                self.counts[topic] = 0
            sub = self.node.create_subscription(
                cls, topic, lambda data, t=topic, c=conn: self._on_message(t, c, data),
                adapted_qos(publishers, self.depth), raw=True,
                event_callbacks=self._events(topic))
            self._subs.append(sub)
            self._polled.append((sub, topic, conn))

    def _events(self, topic: str) -> SubscriptionEventCallbacks:
        """One warning, for a publisher whose QoS cannot match; not rclpy's default
        handlers (two per subscription, each rebuilt into an executor's wait set)."""
        def incompatible(info) -> None:
            self.node.get_logger().warning(f"not recording {topic} from a publisher whose "
                                           f"QoS cannot match: {info.last_policy_kind}")
        return SubscriptionEventCallbacks(incompatible_qos=incompatible,
                                          use_default_callbacks=False)

    def _skip(self, topic: str, why: str) -> None:
        self.skipped[topic] = why
        self.node.get_logger().error(f"not recording {topic}: {why}")

    def alive(self) -> bool:
        """Recording: the bag open and, polled, the thread running."""
        return self.writer.is_open and (self._thread is None or self._thread.is_alive())

    def _poll(self, period_s: float, discovery_period_s: float) -> None:
        next_discovery = time.monotonic() + discovery_period_s
        while not self._stop.wait(period_s):
            if self._pending and time.monotonic() >= next_discovery:
                self._discover()
                next_discovery = time.monotonic() + discovery_period_s
            self.drain()

    def drain(self) -> int:
        """Write every message queued in the subscriptions now (polled mode); how many."""
        n = 0
        for sub, topic, conn in list(self._polled):
            while True:
                try:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, True)
                except Exception:  # noqa: BLE001 - destroyed or shut down: nothing to take
                    break
                if taken is None:
                    break
                data, info = taken
                stamp_ns = int(info.get("received_timestamp") or 0) or \
                    self.node.get_clock().now().nanoseconds
                with self._lock:
                    if not self.writer.is_open:
                        return n
                    self.writer.write(topic, conn.msgtype, stamp_ns, data)
                    self.counts[topic] += 1
                n += 1
        return n

    def _on_message(self, topic: str, conn, data: bytes) -> None:
        stamp_ns = self.node.get_clock().now().nanoseconds
        with self._lock:
            if self.writer.is_open:
                self.writer.write(topic, conn.msgtype, stamp_ns, data)
                self.counts[topic] += 1

    def status_line(self) -> str:
        parts = [f"{short_name(t)} {n}" for t, n in self.counts.items() if n]
        waiting = len(self._pending)
        return " | ".join(parts) + (f" | waiting for {waiting} topic(s)" if waiting else "")

    def close(self) -> Path:
        """Stop recording and finish the bag (the node stays). Safe after the context
        was shut down (rclpy's own signal handlers): the bag is closed regardless."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self.drain()                # what arrived since the thread's last round
        try:
            if self._timer is not None:
                self._timer.cancel()
                self.node.destroy_timer(self._timer)
            for sub in self._subs:
                self.node.destroy_subscription(sub)
        except Exception:  # noqa: BLE001 - a shut-down context; the bag matters more
            pass
        finally:
            self._subs.clear()
            self._polled.clear()
            with self._lock:
                path = self.writer.close()
        return path
