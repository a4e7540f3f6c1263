"""The estimator node: six sensor_msgs/Imu topics and a head pose in, a tracked body out.

A thin rclpy adapter over ``runtime.Estimator`` (the same object eval and the benchmarks
measure). Subscribes to the IMU topics of ``config`` (estimator YAML) and to the head
tracker (a geometry_msgs/PoseStamped topic, or a frame looked up on /tf); publishes, under
``body/``: ``pose`` (fusion_poser_ros/BodyPose), ``joint_states`` (sensor_msgs/JointState of
the shipped URDF), ``markers`` (visualization_msgs/MarkerArray), ``sensor_status``
(SensorStatusArray), ``robot_description`` (std_msgs/String, latched); TF tracking ->
``body_<id>/body_root`` (and every joint with ``publish_skeleton_tf``); /diagnostics.
Services ``~/calibrate`` and ``~/reset_heading`` (std_srvs/Trigger). A successful
calibration is saved per user (``calibration_dir``/``user``.json) and reloaded on restart.

Inputs (``input_poll_period_s`` > 0, the default) are taken by a thread (one per process,
``InputPoller``, whatever the number of bodies) from a second node per body,
``<name>_inputs``, that no executor waits on: every queued sample at once, in stamp order,
read from its CDR bytes (``wire``). A sample that waited over ``max_queue_delay_s``
completes its frame without a pose (a busy machine: the node catches up instead of
publishing stale poses). BodyPose goes out as bytes too (``wire.body_pose``).

Parameters (all declared; an unknown one is refused at start with its name): see
``PARAMETERS``.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from .. import body_model, skeleton
from ..runtime.calibration import read_calibration, save_calibration
from ..runtime.estimator import Estimator, PoseEstimate, State
from ..runtime.settings import load_estimator_settings
from ..runtime.stamp_clock import StampClock
from . import conversions as cv
from . import markers, topics, wire
from .parameters import ParameterSpec, declare_checked
from .spinning import run_node

PARAMETERS = (
    ParameterSpec("config", "", "estimator YAML (empty: the package's config/estimator.yaml)"),
    ParameterSpec("model", "", "ONNX model (empty: the config's model)"),
    ParameterSpec("body_id", "1", "who this is: frames body_<id>/..., BodyPose.body_id",
                  any_type=True),
    ParameterSpec("tracking_frame", "tracking", "the head tracker's world frame (z up)"),
    ParameterSpec("head_tracker_source", "topic", "topic (PoseStamped) | tf (look up a frame)"),
    ParameterSpec("head_tracker_frame", "hmd", "the tracked frame on /tf (source tf)"),
    ParameterSpec("publish_skeleton_tf", False, "TF for every joint, not only the root"),
    ParameterSpec("publish_markers", True, "visualization_msgs/MarkerArray on body/markers"),
    ParameterSpec("markers_rate_hz", 15.0, "markers at most this often (0: every pose); "
                  "RViz needs no more, and each costs time per pose"),
    ParameterSpec("skeleton_tf_rate_hz", 0.0, "joint TF (publish_skeleton_tf) at most this "
                  "often (0: every pose); the root TF goes out with every pose"),
    ParameterSpec("max_queue_delay_s", 0.1, "behind by more (a sample waited this long "
                  "in this node's queue: a busy machine), the poses of the frames it "
                  "completes are skipped so that the node catches up with fresh data "
                  "instead of publishing stale poses (0: never skip)"),
    ParameterSpec("bone_offsets_file", "", "the user's bones (the skeleton of every pose "
                  "and of robot_description): YAML joint -> [x, y, z] m (empty: the "
                  "config's skeleton.bones_file, else the bones measured at calibration: "
                  "skeleton.bones)"),
    ParameterSpec("user", "", "whose calibration is saved and reloaded (empty: body_<id>, "
                  "so bodies side by side keep their own)"),
    ParameterSpec("calibration_dir", "", "where calibrations are kept (empty: "
                  "$ROS_HOME/fusion_poser_ros/calibrations, ROS_HOME default ~/.ros)"),
    ParameterSpec("load_calibration", True, "start from the user's saved calibration"),
    ParameterSpec("calibration_timeout_s", 10.0, "how long ~/calibrate waits for a result"),
    ParameterSpec("input_poll_period_s", 0.005, "IMU and head pose topics are taken every "
                  "this often, all queued samples at once in stamp order, by a thread of "
                  "the node (0: one executor callback per message, which costs rclpy's "
                  "wait-set rebuild per message, most of the node's CPU)"),
    ParameterSpec("tick_period_s", 0.02, "how often silent inputs are checked (with "
                  "input_poll_period_s 0; else at every poll)"),
    ParameterSpec("diagnostics_period_s", 1.0, "diagnostics and sensor_status period"),
)

LEVEL = {State.WAITING: DiagnosticStatus.WARN, State.CALIBRATING: DiagnosticStatus.OK,
         State.TRACKING: DiagnosticStatus.OK, State.DEGRADED: DiagnosticStatus.WARN,
         State.LOST: DiagnosticStatus.ERROR}


def default_calibration_dir() -> Path:
    home = os.environ.get("ROS_HOME") or os.path.join(os.path.expanduser("~"), ".ros")
    return Path(home) / "fusion_poser_ros" / "calibrations"


# With every input of every body silent this long, the poller wakes this often instead
# (a node waiting for its sensors cost 4 % of a core polling at 5 ms; the first sample
# after a silence waits at most IDLE_POLL_PERIOD_S more, and by then every IMU is lost).
IDLE_AFTER_S = 1.0
IDLE_POLL_PERIOD_S = 0.05


def poll_period(period: float, silent_s: float) -> float:
    """How long the poller sleeps, inputs having been silent for ``silent_s``."""
    return max(period, IDLE_POLL_PERIOD_S) if silent_s >= IDLE_AFTER_S else period


class InputPoller:
    """One thread taking the queued inputs of every estimator node of a process, each
    ``period`` s (``poll_period``: less often while every input is silent). Several bodies
    in one process share it: a thread per body woke as often and fought the others for
    the GIL at every wake-up."""

    def __init__(self):
        self.period = math.inf
        self.nodes: list[EstimatorNode] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, node: EstimatorNode) -> None:
        self.nodes.append(node)
        self.period = min(self.period, node.poll_period)

    def start(self) -> None:
        if self.nodes and self._thread is None:
            self._thread = threading.Thread(target=self._run, daemon=True,
                                            name="estimator_inputs")
            self._thread.start()

    def _run(self) -> None:
        while self.nodes and not self._stop.wait(self._sleep()):
            for node in list(self.nodes):
                if not node.poll_once():
                    self.nodes.remove(node)

    def _sleep(self) -> float:
        newest = max((n.last_receive for n in self.nodes), default=-math.inf)
        return poll_period(self.period, time.perf_counter() - newest)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)


class EstimatorNode(Node):
    def __init__(self, **kwargs):
        """``poller``: an ``InputPoller`` shared with other nodes of the process, started
        by the caller once all are built (default: one of its own, started here)."""
        poller: InputPoller | None = kwargs.pop("poller", None)
        cli_args = list(kwargs.get("cli_args") or [])   # its remaps reach the inputs node
        super().__init__(kwargs.pop("node_name", "estimator"), **kwargs)
        p = declare_checked(self, PARAMETERS)
        self.body_id = str(p["body_id"])
        if not self.body_id or not all(c.isalnum() or c == "_" for c in self.body_id):
            raise ValueError(f"parameter body_id: letters, digits and _ only (a frame name "
                             f"part), got {self.body_id!r}")
        self.frame = str(p["tracking_frame"])
        self.prefix = topics.body_prefix(self.body_id)
        self.skeleton_tf = bool(p["publish_skeleton_tf"])
        self.with_markers = bool(p["publish_markers"])
        self.markers_due = _RateLimit(_period(p, "markers_rate_hz"))
        self.skeleton_tf_due = _RateLimit(_period(p, "skeleton_tf_rate_hz"))
        self.max_queue_delay_ns = _nonnegative(p, "max_queue_delay_s") * 1e9
        self.calibration_timeout = float(p["calibration_timeout_s"])
        source = str(p["head_tracker_source"])
        if source not in ("topic", "tf"):
            raise ValueError(f"parameter head_tracker_source: 'topic' or 'tf', got {source!r}")
        settings = load_estimator_settings(p["config"] or None)
        bones_file = str(p["bone_offsets_file"])
        self.estimator = Estimator(settings, model=p["model"] or None, bones=(
            body_model.load_bone_offsets(bones_file) if bones_file else None))
        # Callbacks run on one executor thread; the lock guards the estimator against a
        # multi-threaded executor chosen by whoever composes this node.
        self.lock = threading.Lock()
        self._calibration_waiters: list = []
        self.clock_map = StampClock()
        self.latencies: deque[float] = deque(maxlen=2000)   # ms, arrival -> published
        self.published = 0
        self.last_pose: PoseEstimate | None = None
        self.frame_ids: dict[str, str] = {}
        cal_dir = Path(p["calibration_dir"]) if p["calibration_dir"] else default_calibration_dir()
        user = str(p["user"]) or topics.body_name(self.body_id)
        if not user.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"parameter user: letters, digits, - and _ only, got {user!r}")
        self.calibration_file = cal_dir / f"{user}.json"
        self._saved_report = None
        self._warned: set[str] = set()
        self.last_receive = -math.inf   # perf_counter of the newest input message
        self.wrong_frame = 0            # head poses in another frame than tracking_frame
        self.malformed = 0              # input messages that could not be read

        data = MutuallyExclusiveCallbackGroup()
        self.service_group = ReentrantCallbackGroup()
        # Best effort like sensor drivers publish, but a deep queue: a burst of work here
        # (a calibration, a slow machine) must not drop samples.
        inputs = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        # Every QoS event handler is rebuilt into the executor's wait set per message; the
        # defaults (two per endpoint) cost more CPU than the estimator. Keep one warning per
        # input, for a publisher whose QoS cannot match; none on our outputs.
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self.poll_period = _nonnegative(p, "input_poll_period_s")
        # Polled inputs live on a node of their own that no executor waits on, so no
        # message costs a wait-set rebuild; the thread takes every queued one per period.
        self._input_node: Node | None = None
        self._polled: list = []                 # (subscription, handler)
        sub_node: Node = self
        if self.poll_period > 0:
            # A name of its own even when the process is started with -r __node:=<name>
            # (as launch does): a node's own arguments take precedence over the process's.
            name = self.get_name() + "_inputs"
            self._input_node = Node(
                name, context=self.context, namespace=self.get_namespace(),
                cli_args=cli_args + ["--ros-args", "-r", f"__node:={name}"],
                start_parameter_services=False)
            sub_node = self._input_node

        def subscribe(msg_type, topic: str, decode, handler) -> None:
            # Raw: the bytes are read by ``wire`` (rclpy's message objects cost more than
            # the estimator). Polled, the QoS warning handler is never run (no executor
            # waits on the inputs node); a best-effort volatile reader matches any sensor
            # publisher.
            def on_message(data: bytes, info) -> None:
                sample = self._decoded(topic, decode, data)
                if sample is not None:
                    handler(sample, info)
            sub = sub_node.create_subscription(msg_type, topic, on_message, inputs,
                                               event_callbacks=self._input_events(topic),
                                               callback_group=data, raw=True)
            self._polled.append((sub, topic, decode, handler))

        for site in skeleton.SENSOR_SITES:
            subscribe(Imu, settings.sites[site].topic, wire.imu, self._imu_callback(site))
        self.tf_source = None
        if source == "topic":
            subscribe(PoseStamped, settings.tracker.topic, wire.pose_stamped,
                      self._on_head_pose)
        else:
            self.tf_source = (self.frame, str(p["head_tracker_frame"]))
            self._tf_edges: dict[str, tuple[str, np.ndarray, np.ndarray, float]] = {}
            self.create_subscription(TFMessage, "/tf", self._on_tf, 100, callback_group=data)
            static = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.create_subscription(TFMessage, "/tf_static", self._on_tf, static,
                                     callback_group=data)
        def output(msg_type, topic: str, depth: int):
            return self.create_publisher(msg_type, topic, depth, event_callbacks=quiet)

        self.pub_pose = output(_body_pose_type(), topics.BODY_POSE, 10)
        self.pub_joints = output(JointState, topics.BODY_JOINT_STATES, 10)
        self.pub_markers = output(markers.MarkerArray, topics.BODY_MARKERS, 10)
        self.pub_status = output(_status_type(), topics.BODY_SENSOR_STATUS, 10)
        self.pub_tf = output(TFMessage, "/tf", 100)
        self.pub_diag = output(DiagnosticArray, "/diagnostics", 10)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_urdf = self.create_publisher(String, topics.BODY_ROBOT_DESCRIPTION, latched)
        self._urdf_bones: np.ndarray | None = None     # the bones robot_description has
        self._publish_urdf()
        self.create_service(Trigger, "~/calibrate", self._on_calibrate,
                            callback_group=self.service_group)
        self.create_service(Trigger, "~/reset_heading", self._on_reset_heading,
                            callback_group=self.service_group)
        if self._input_node is None:
            self.create_timer(float(p["tick_period_s"]), self._on_tick, callback_group=data)
        self.create_timer(float(p["diagnostics_period_s"]), self._on_diagnostics,
                          callback_group=data)
        if p["load_calibration"]:
            self._load_calibration()
        self._poller: InputPoller | None = None
        if self._input_node is not None:
            own = poller is None
            self._poller = InputPoller() if own else poller
            self._poller.add(self)
            if own:
                self._poller.start()
        self.get_logger().info(
            f"body {self.body_id}: model {self.estimator.model_path.name}, "
            f"{len(skeleton.SENSOR_SITES)} IMUs, head tracker from "
            f"{settings.tracker.topic if source == 'topic' else '/tf ' + self.tf_source[1]}; "
            f"calibration file {self.calibration_file}")

    # -- inputs --------------------------------------------------------------------------

    def _decoded(self, topic: str, decode, data: bytes) -> wire.Stamped | None:
        """One raw input message read, or None (warned once per topic) if malformed."""
        try:
            return decode(data)
        except ValueError as e:
            self.malformed += 1
            self._warn_once(f"malformed {topic}", f"{topic}: a malformed message was "
                            f"dropped ({e}; counted in diagnostics)")
            return None

    def _imu_callback(self, site: str):
        def on_imu(sample: wire.Stamped, info) -> None:
            t0 = time.perf_counter()
            self.frame_ids[site] = sample.frame_id
            self._push(t0, info, sample.stamp, lambda: self.estimator.push_imu(
                site, sample.stamp, sample.quaternion, sample.vector))
        return on_imu

    def _push(self, t0: float, info, stamp: float, push) -> None:
        """One input sample into the estimator (``push``) and what it completes out."""
        self.last_receive = t0
        with self.lock:
            self.estimator.skip_poses = self._behind(info)
            self.clock_map.observe(self._now(), stamp)
            push()
            self._publish_outputs(t0)

    def poll_once(self) -> bool:
        """Handle every queued input, then tick; False once input cannot be taken (the
        context shut down): the poller stops asking this node."""
        try:
            batch = self._take_inputs()
        except Exception as e:  # noqa: BLE001 - the context shut down (Ctrl-C): stop
            if self.context.ok():
                self.get_logger().error(f"input thread stopped: {e!r}")
            return False
        for *_, handler, sample, info in batch:
            try:
                handler(sample, info)
            except Exception as e:  # noqa: BLE001 - one bad message must not stop input
                self._warn_once(f"input {type(e).__name__}",
                                f"an input message could not be handled: {e!r}")
        # Here, not on a timer: only right after the queues were emptied is a silence
        # real (between two polls the samples wait in them).
        self._on_tick()
        return True

    def _take_inputs(self) -> list:
        """Every queued input message, in stamp order (a backlog is not handed over
        round robin); raises when the subscriptions are gone."""
        batch = []
        for sub, topic, decode, handler in self._polled:
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                data, info = taken
                sample = self._decoded(topic, decode, data)
                if sample is not None:
                    batch.append((sample.stamp, len(batch), handler, sample, info))
        batch.sort(key=lambda row: row[:2])
        return batch

    @property
    def subscribing_nodes(self) -> list[Node]:
        """The nodes holding this estimator's subscriptions (itself and its inputs node)."""
        return [self] + ([self._input_node] if self._input_node is not None else [])

    def stop_inputs(self) -> None:
        """Stop taking input (polled mode): nothing is published after this returns but
        what the executor's timers do (diagnostics), e.g. before a recording is closed."""
        # Also called on a node whose constructor failed part way (rclpy cleans it up).
        # A shared poller stops for every node of the process: they go down together.
        poller = getattr(self, "_poller", None)
        if poller is not None:
            poller.stop()

    def destroy_node(self) -> None:
        self.stop_inputs()
        if getattr(self, "_input_node", None) is not None:
            self._input_node.destroy_node()
        super().destroy_node()

    def _behind(self, info) -> bool:
        """Whether the message waited longer than ``max_queue_delay_s`` between the
        middleware receiving it and this callback: the node is behind, newer samples are
        queued, and a pose of the frame it completes would be stale when published.
        By the receive time, not the stamps, so a slowed or sped-up bag replay is judged
        by the same rule."""
        received = info.get("received_timestamp", 0) if info else 0
        if not received or not self.max_queue_delay_ns:
            return False
        return time.time_ns() - received > self.max_queue_delay_ns

    def _on_head_pose(self, sample: wire.Stamped, info) -> None:
        t0 = time.perf_counter()
        frame = sample.frame_id
        self.frame_ids["head_tracker"] = frame
        if frame and frame != self.frame:
            self.wrong_frame += 1       # another world than the body's: never mixed in
            self._warn_once("frame", f"head pose in frame {frame!r}, expected "
                            f"{self.frame!r}: rejected (counted in diagnostics)")
            return
        self._push(t0, info, sample.stamp, lambda: self.estimator.push_tracker(
            sample.stamp, sample.vector, sample.quaternion))

    def _on_tf(self, msg: TFMessage, info) -> None:
        """Head tracker from /tf: compose the newest transforms from the tracking frame down
        to the tracked frame (VRPN, Vive and OpenXR bridges publish such chains)."""
        t0 = time.perf_counter()
        root, target = self.tf_source
        touched = False
        for t in msg.transforms:
            stamp, parent, child, tr, q = cv.from_transform(t)
            self._tf_edges[child] = (parent, tr, q, stamp)
            touched = touched or child == target
        if not touched:
            return
        chain = self._tf_chain(root, target)
        if chain is None:
            self._warn_once("tf", f"no TF chain {root} -> {target} yet")
            return
        stamp, p, q = chain
        self.frame_ids["head_tracker"] = root
        self._push(t0, info, stamp, lambda: self.estimator.push_tracker(stamp, p, q))

    def _tf_chain(self, root: str, target: str):
        from .. import rotations as rot
        p, q = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        frame, stamp = target, math.nan
        for _ in range(16):
            if frame == root:
                return stamp, p, q
            edge = self._tf_edges.get(frame)
            if edge is None:
                return None
            parent, tr, eq, st = edge
            if math.isnan(stamp):
                stamp = st
            p = tr + rot.rotate(eq, p)           # child pose expressed in the parent
            q = rot.multiply(eq, q)
            frame = parent
        return None

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _input_events(self, topic: str) -> SubscriptionEventCallbacks:
        def incompatible(info) -> None:
            self.get_logger().warning(f"{topic}: a publisher's QoS cannot match this "
                                      f"subscription (best effort, depth 100): "
                                      f"{info.last_policy_kind}")
        return SubscriptionEventCallbacks(incompatible_qos=incompatible,
                                          use_default_callbacks=False)

    def _on_tick(self) -> None:
        """Let the estimator see time pass when every input has fallen silent.

        Only then: while anything streams, the newest stamp is the estimator's clock, and
        samples still in transit or queued here must not be declared late by a wall clock.
        """
        t0 = time.perf_counter()
        quiet = self.estimator.settings.timeouts.degraded_s
        if t0 - self.last_receive < quiet:
            return
        with self.lock:
            now = self.clock_map.stamp_now(self._now())
            if now is not None:
                self.estimator.skip_poses = False
                self.estimator.tick(now - quiet)
                self._publish_outputs(t0)

    # -- outputs -------------------------------------------------------------------------

    def _publish_outputs(self, t0: float) -> None:
        """Publish what the estimator produced (called with the lock held)."""
        outputs = self.estimator.pop()
        for out in outputs:
            self._publish(out)
            self.latencies.append((time.perf_counter() - t0) * 1e3)
        if outputs:
            self._maybe_save_calibration()
            if self._calibration_waiters:
                self._answer_calibration_waiters()

    def _publish(self, out: PoseEstimate) -> None:
        stamp = out.stamp
        if stamp < 0:
            return                                  # before the stamps' epoch: no ROS time
        self.pub_pose.publish(wire.body_pose(out, self.body_id, self.frame))
        self.published += 1
        if not out.has_pose:
            if self.with_markers and self.last_pose is not None and out.state == State.LOST:
                self.pub_markers.publish(markers.clear_markers(self.body_id))
                self.last_pose = None       # cleared once, until a pose comes back
            return
        self.last_pose = out
        # JointState and markers cost time per pose: only built for someone listening.
        if self.pub_joints.get_subscription_count():
            self._publish_joint_state(out)
        hips = skeleton.JOINT_INDEX["Hips"]
        tfs = [(self.frame, self.prefix + "body_root", out.positions[hips],
                out.orientations[hips])]
        if self.skeleton_tf and self.skeleton_tf_due(stamp):
            tfs.append((self.prefix + "body_root", self.prefix + "Hips", np.zeros(3),
                        np.array([1.0, 0.0, 0.0, 0.0])))
            for parent, child, tr, q in body_model.skeleton_transforms(out.positions,
                                                                       out.orientations):
                tfs.append((self.prefix + parent, self.prefix + child, tr, q))
        self.pub_tf.publish(wire.tf_message(stamp, tfs))
        if (self.with_markers and self.markers_due(stamp)
                and self.pub_markers.get_subscription_count()):
            self.pub_markers.publish(markers.skeleton_markers(
                stamp, self.frame, out.positions, self.body_id, int(out.state)))

    def _publish_joint_state(self, out: PoseEstimate) -> None:
        names, angles = body_model.joint_state(out.orientations)
        # Names as in the URDF (unprefixed): robot_state_publisher matches them and adds
        # its frame_prefix; the frames here are body_<id>/... all the same.
        self.pub_joints.publish(wire.joint_state_message(
            out.stamp, self.prefix + "body_root", tuple(names), angles))

    def _on_diagnostics(self) -> None:
        with self.lock:
            health = self.estimator.sensors()
            state, reason = self.estimator.state, self.estimator.reason
            lat = np.array(self.latencies) if self.latencies else np.zeros(0)
            rep = self.estimator.calibration
            resets = self.estimator.timeline_resets
        now = self._now()
        status = _status_type()(body_id=self.body_id)
        status.header.stamp = cv.to_time(now)
        diag = DiagnosticArray()
        diag.header.stamp = cv.to_time(now)
        name = f"fusion_poser: body {self.body_id}"
        main = DiagnosticStatus(level=LEVEL[state], name=name, hardware_id=self.body_id,
                                message=state.name.lower() + (f": {reason}" if reason else ""))
        values = {"state": state.name, "reason": reason, "poses_published": self.published,
                  "timeline_resets": resets, "head_pose_wrong_frame": self.wrong_frame,
                  "malformed_messages": self.malformed,
                  "calibrated": self.estimator.calibrated,
                  "calibration_quality": "" if rep is None else f"{rep.quality:.2f}",
                  "latency_p50_ms": f"{np.percentile(lat, 50):.2f}" if lat.size else "",
                  "latency_p99_ms": f"{np.percentile(lat, 99):.2f}" if lat.size else "",
                  "lookahead_ms": f"{self.estimator.lookahead_s * 1e3:.1f}",
                  "poses_skipped_behind": self.estimator.poses_skipped}
        main.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        diag.status.append(main)
        timeouts = self.estimator.settings.timeouts
        for h in health:
            stale = not math.isfinite(h.age_s) or h.age_s > timeouts.degraded_s
            entry = DiagnosticStatus(
                level=DiagnosticStatus.WARN if stale else DiagnosticStatus.OK,
                name=f"{name}: {h.name}", hardware_id=self.frame_ids.get(h.name, ""),
                message=(f"{h.rate_hz:.1f} Hz, age {h.age_s:.3f} s" if math.isfinite(h.age_s)
                         else "no sample yet"))
            kv = {"topic": h.topic, "rate_hz": f"{h.rate_hz:.2f}", "age_s": f"{h.age_s:.3f}",
                  "received": h.received, "accepted": h.accepted, "rejected": h.rejected,
                  "reordered": h.reordered, "clock_jumps": h.clock_jumps}
            kv.update({f"rejected_{k}": v for k, v in sorted(h.rejected_by_reason.items())})
            entry.values = [KeyValue(key=k, value=str(v)) for k, v in kv.items()]
            diag.status.append(entry)
            status.sensors.append(cv.sensor_status_message(h, self.frame_ids.get(h.name, ""),
                                                           self.resolve_topic_name(h.topic)))
        self.pub_diag.publish(diag)
        self.pub_status.publish(status)

    # -- calibration ---------------------------------------------------------------------

    async def _on_calibrate(self, request, response):
        """Calibrate from the next ``calibration.duration_s`` of input; answers when done.

        A coroutine: the executor keeps feeding the estimator while this waits, so it works
        on a single-threaded executor too.
        """
        before = self.estimator.calibration
        self.estimator.request_calibration()
        done = Future()
        self._calibration_waiters.append((before, done))
        timer = self.create_timer(self.calibration_timeout,
                                  lambda: done.done() or done.set_result(None))
        try:
            rep = await done
        finally:
            self.destroy_timer(timer)
        if rep is None:
            response.success = False
            response.message = (f"no calibration within {self.calibration_timeout:g} s: "
                                f"{self.estimator.reason or 'no input'}")
        elif rep.ok:
            response.success = True
            response.message = (f"calibrated ({rep.pose}, {rep.frames} frames): quality "
                                f"{rep.quality:.2f}, heading offset {rep.phi_deg:.1f} deg, "
                                f"standing height {rep.standing_height_m:.3f} m; saved to "
                                f"{self.calibration_file}")
        else:
            response.success = False
            response.message = (f"calibration failed: {rep.reason}; retrying by itself (poses "
                                f"resume once it succeeds): hold the pose still")
        self.get_logger().info(response.message)
        return response

    def _answer_calibration_waiters(self) -> None:
        rep = self.estimator.calibration
        still = []
        for before, done in self._calibration_waiters:
            if done.done():
                continue
            if rep is not None and rep is not before:
                done.set_result(rep)
            else:
                still.append((before, done))
        self._calibration_waiters = still

    def _on_reset_heading(self, request, response):
        with self.lock:
            ok, message = self.estimator.reset_heading()
            if ok:
                self._save_calibration()
        response.success, response.message = ok, message
        self.get_logger().info(f"reset_heading: {message}")
        return response

    def _publish_urdf(self) -> None:
        """robot_description (latched): the estimator's bones, which every pose is FK
        through (republished when a calibration changes them)."""
        bones = self.estimator.bones
        if self._urdf_bones is not None and np.array_equal(bones, self._urdf_bones):
            return
        self._urdf_bones = bones
        self.pub_urdf.publish(String(data=body_model.urdf_xml(bones)))

    def _maybe_save_calibration(self) -> None:
        rep = self.estimator.calibration
        fresh = rep is not None and rep.ok and rep is not self._saved_report
        if fresh and self.estimator.calibrated:
            self._saved_report = rep
            self._save_calibration()
            self._publish_urdf()

    def _save_calibration(self) -> None:
        state = self.estimator.calibration_state()
        if state is None:
            return
        try:
            save_calibration(self.calibration_file, state)
        except OSError as e:
            self.get_logger().error(f"could not save the calibration to "
                                    f"{self.calibration_file}: {e}")

    def _load_calibration(self) -> None:
        path = self.calibration_file
        if not path.is_file():
            return
        try:
            state = read_calibration(path)
            self.estimator.load_calibration_state(state)
        except (OSError, ValueError) as e:
            self.get_logger().error(f"{path}: saved calibration not used: {e}")
            return
        self.get_logger().info(f"loaded the calibration of {path.stem} from {path} "
                               f"(saved {state.get('saved_at', '?')})")
        self._publish_urdf()

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warning(text)


class _RateLimit:
    """An output at most once per ``period`` s of stamps (0: every time)."""

    def __init__(self, period: float):
        self.period = period
        self.last = -math.inf

    def __call__(self, stamp: float) -> bool:
        """Whether it is due at ``stamp`` (then counted as sent). A stamp going back (a new
        timeline) is due at once."""
        if self.period > 0 and self.last <= stamp < self.last + self.period - 1e-6:
            return False
        self.last = stamp
        return True


def _nonnegative(p: dict, name: str) -> float:
    value = float(p[name])
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"parameter {name}: a number >= 0, got {p[name]!r}")
    return value


def _period(p: dict, name: str) -> float:
    """Seconds between two outputs limited by the rate parameter ``name`` (0: no limit)."""
    rate = _nonnegative(p, name)
    return 1.0 / rate if rate else 0.0


def _body_pose_type():
    from fusion_poser_ros.msg import BodyPose
    return BodyPose


def _status_type():
    from fusion_poser_ros.msg import SensorStatusArray
    return SensorStatusArray


def bodies_argument(argv: list[str]) -> tuple[list[str] | None, list[str]]:
    """``--bodies 1,2,3`` before ``--ros-args``: the body ids one process serves (None:
    one body, as the parameters say) and the arguments without it."""
    args = list(argv)
    end = args.index("--ros-args") if "--ros-args" in args else len(args)
    for i, a in enumerate(args[1:end], start=1):
        value = None
        if a == "--bodies":
            if i + 1 >= end:
                raise ValueError("--bodies: expected body ids, e.g. --bodies 1,2,3")
            value, drop = args[i + 1], 2
        elif a.startswith("--bodies="):
            value, drop = a.split("=", 1)[1], 1
        if value is not None:
            ids = [b.strip() for b in value.split(",") if b.strip()]
            if not ids or len(set(ids)) != len(ids):
                raise ValueError(f"--bodies: expected distinct body ids, e.g. 1,2,3; got "
                                 f"{value!r}")
            del args[i:i + drop]
            return ids, args
    return None, args


def serve_bodies(ids: list[str]) -> list[EstimatorNode]:
    """One estimator node per body in this process: namespace /body_<id>, body_id <id>,
    every other parameter from the command line (``-p`` applies to every node). One DDS
    participant and one executor serve them all (a process per body costs its own)."""
    poller = InputPoller()
    nodes = [EstimatorNode(namespace="/" + topics.body_name(b), poller=poller,
                           parameter_overrides=[Parameter("body_id", value=b)])
             for b in ids]
    poller.start()
    return nodes


def main(argv: list[str] | None = None) -> int:
    try:
        ids, argv = bodies_argument(list(sys.argv if argv is None else argv))
    except ValueError as e:
        print(f"estimator: {e}", file=sys.stderr)
        return 2
    if ids is None:
        return run_node(EstimatorNode, "estimator", argv)
    return run_node(lambda: serve_bodies(ids), "estimator", argv)


if __name__ == "__main__":
    sys.exit(main())
