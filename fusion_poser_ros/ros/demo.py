"""`make demo`: the held-out demo take as live sensors, estimated over DDS, recorded, reported.

The mocap player runs in a process of its own (``player_process``: it publishes 430
messages a second, and sharing the GIL with it made the estimator's poses wait); the
estimator and a monitor that keeps the estimator's poses with their receive times share
this one, on one executor (rclpy manual composition; launch is not installable in the
venv). The MCAP bag of every topic is written by a ``BagRecorder`` on a node of its own
that no executor spins: a thread takes the queued messages every 50 ms
(``poll_period_s``). Composed into this executor, its 14 subscriptions, their event
handlers and a Python callback per message took the executor's time, the estimator's
inputs queued up, and queued inputs are judged stale (the 72 Hz tracker falls behind the
60 Hz IMUs in stamp time while every subscription gives one message per wait): DEGRADED
poses, a dead-reckoned root. The take starts once the recorder has matched every
recorded publisher (the player's by discovery; then each of the player's publishers
waits for every subscriber of this process), and the report compares the bag's messages
per topic with what the nodes of both processes published. When the
take has played, ``report.md`` beside the bag gives the live MPJPE, root error and latency
against the ground truth, next to the same samples pushed through an ``Estimator`` offline
(no DDS): any difference is what the live path adds.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher

from .. import bodyframe as bf
from .. import posture, skeleton
from ..atomic import atomic_path, write_atomic
from ..evaluation import metrics
from ..runtime.estimator import Estimator, State
from ..runtime.replay import Predictions, Truth
from ..runtime.samples import feed, from_events
from ..synth.playback import SensorEvents
from ..synth.sensors import linear_at, slerp_at
from . import conversions as cv
from . import topics

END_S = 0.5     # s of input at the end of the take left out of the pose age (run's comment)


@dataclass
class Received:
    """BodyPose messages as the monitor received them."""

    receive: list[float] = field(default_factory=list)     # node clock, s
    stamp: list[float] = field(default_factory=list)
    state: list[int] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    orientations: list[np.ndarray] = field(default_factory=list)
    velocity: list[np.ndarray] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)


class Monitor(Node):
    """Keeps the estimator's poses."""

    def __init__(self, **kwargs):
        super().__init__("demo_monitor", **kwargs)
        from fusion_poser_ros.msg import BodyPose

        self.got = Received()
        self.create_subscription(BodyPose, topics.BODY_POSE, self._on_pose, 100)

    def _on_pose(self, msg) -> None:
        stamp, state, pos, q = cv.from_body_pose(msg)
        g = self.got
        g.receive.append(self.get_clock().now().nanoseconds * 1e-9)
        g.stamp.append(stamp)
        g.state.append(state)
        g.positions.append(pos)
        g.orientations.append(q)
        g.velocity.append(cv.from_xyz(msg.root_velocity))
        g.latency_ms.append(float(msg.latency_ms))


def _truth_at(events: SensorEvents, times: np.ndarray, take_id: str, heading: str) -> Truth:
    """Ground truth interpolated at the estimator's frame times (sample clock), in body
    frames of the model's ``heading`` definition (eq. 9)."""
    t_src = events.truth_times
    pos = linear_at(t_src, events.truth.positions, times)
    rq = slerp_at(t_src, events.truth.rotations, times)
    rate = 1.0 / float(np.median(np.diff(times))) if len(times) > 1 else events.imu_rate_hz
    targets = bf.frame_targets(pos, rq, 1.0 / rate, heading)
    return Truth(take_id=take_id, source=events.truth.source, subject=events.truth.subject,
                 rate_hz=rate, frames=np.arange(len(times)), positions=pos, orientations=rq,
                 body_positions=targets.positions, body_orientations=targets.rotations,
                 root_position=targets.root_position,
                 posture_height=posture.posture_height(events.truth.positions))


def _predictions(take_id: str, rate: float, frames: np.ndarray, states, positions,
                 orientations, velocity, latency, heading: str) -> Predictions:
    """Predictions in the body frame of the estimated root (as ``replay.collect``)."""
    positions = np.asarray(positions)
    orientations = np.asarray(orientations)
    hips = skeleton.JOINT_INDEX["Hips"]
    yaw = bf.root_heading(orientations[:, hips], heading)             # eq. 9
    body = bf.BodyFrame(yaw=yaw, origin=positions[:, hips])
    return Predictions(
        take_id=take_id, rate_hz=rate, frames=frames, states=np.asarray(states),
        positions=positions, orientations=orientations,
        body_positions=bf.to_body(body, positions, "point"),
        body_orientations=bf.to_body(body, orientations, "rotation"),
        root_position=positions[:, hips], root_velocity=np.asarray(velocity),
        latency_ms=np.asarray(latency), padded=np.zeros(len(frames), dtype=bool))


def state_counts(states) -> dict[str, int]:
    """Outputs per state name (calibrating, tracking, ...)."""
    return {State(k).name.lower(): n for k, n in Counter(int(x) for x in states).items()}


def offline(events: SensorEvents, settings, base: float, end: float
            ) -> tuple[dict[float, tuple], dict[str, int]]:
    """The same samples through an Estimator in this process, no DDS: stamp -> pose, and
    the outputs per state up to stamp ``end`` (what live should match: a state only live
    shows is the live path's, not the sensors')."""
    out = {}
    states = []
    for o in feed(Estimator(settings), from_events(events, base)):
        if o.stamp <= end:
            states.append(o.state)
        if o.has_pose:
            out[round(o.stamp, 6)] = (o.state, o.positions, o.orientations, o.root_velocity,
                                      o.latency_ms)
    return out, state_counts(states)


def evaluate(events: SensorEvents, stamps, states, positions, orientations, velocity,
             latency, base: float, standing: float, heading: str = bf.DEFAULT_HEADING) -> dict:
    """Metrics of poses (stamps on the player's clock) against the take's ground truth;
    body frames by the model's ``heading`` (eq. 9)."""
    stamps = np.asarray(stamps, dtype=np.float64)
    if stamps.size == 0:
        return {"frames": 0}
    rate = events.imu_rate_hz / 2.0 if stamps.size < 2 else 1.0 / float(np.median(np.diff(stamps)))
    truth = _truth_at(events, stamps - base, events.take_id, heading)
    pred = _predictions(events.take_id, rate, truth.frames, states, positions, orientations,
                        velocity, latency, heading)
    truth = Truth(**{**truth.__dict__, "rate_hz": rate})
    fm = metrics.take_metrics(pred, truth, standing)
    s = metrics.summarise([fm])["overall"]
    s["frames"] = int(stamps.size)
    return s


def _percentiles(x) -> dict:
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return {"p50": math.nan, "p99": math.nan}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99))}


def _output_nodes(teleop: str | None, vmc: str | None) -> list:
    """The optional outputs (docs/ros.md): teleop targets (config path, "" for the
    defaults; engaged at once, there is no one to call ~/engage) and the VMC sender (config
    path, "" for config/vmc.yaml). One that refuses its config is left out, said why: the
    demo and its estimator go on."""
    nodes: list = []
    if teleop is not None:
        from .teleop_node import TeleopNode
        node = _configured(TeleopNode, teleop, "teleop targets")
        if node is not None:
            node.mapper.set_engaged(True)
            print(f"teleop targets on {', '.join(p.topic_name for p in node.pubs.values())} "
                  f"(engaged)", flush=True)
            nodes.append(node)
    if vmc is not None:
        from .vmc_node import VmcNode
        sender = _configured(VmcNode, vmc, "VMC output")
        if sender is not None:
            print(f"VMC to {sender.sender.destination}", flush=True)
            nodes.append(sender)
    return nodes


def _configured(node_class, config: str, output: str):
    """``node_class`` with parameter ``config``, or None, saying "``output`` off" and why,
    when it refuses that config."""
    try:
        return node_class(parameter_overrides=[Parameter("config", value=config)])
    except (ValueError, FileNotFoundError) as e:
        print(f"{output} off: {e}", flush=True)
        return None


@contextlib.contextmanager
def _counting_publishes() -> Iterator[dict[int, list]]:
    """Every ``Publisher.publish`` of this process while inside, per publisher: id ->
    [topic, count]. Counted at the class, so messages published while a node is built
    (the estimator's latched robot_description) count too. One publisher is used by one
    thread (player or executor), so its count needs no lock."""
    sent: dict[int, list] = {}
    inner = Publisher.publish

    def publish(self, msg) -> None:
        inner(self, msg)
        entry = sent.get(id(self))
        if entry is None:
            entry = sent[id(self)] = [self.topic_name, 0]
        entry[1] += 1

    Publisher.publish = publish            # type: ignore[method-assign]
    try:
        yield sent
    finally:
        Publisher.publish = inner          # type: ignore[method-assign]


def _per_topic(sent: dict[int, list], topics) -> dict[str, int]:
    out: Counter = Counter()
    for topic, n in list(sent.values()):
        if topic in topics:
            out[topic] += n
    return dict(out)


def wait_until(short: Callable[[], list[str]], timeout_s: float,
               alive: Callable[[], bool] = lambda: True) -> list[str]:
    """Poll ``short()`` (the topics still not ready) until it is empty, ``timeout_s`` has
    passed or ``alive()`` is false; what is still short then."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = short()
        if not left or time.monotonic() > deadline or not alive():
            return left
        time.sleep(0.02)


def _wait_for_recorder(recorder, publishing: list, nodes: list, timeout_s: float
                       ) -> list[str]:
    """Wait until every publisher of ``publishing`` on a recorded topic has matched the
    recorder's subscription (one more than the subscribers of ``nodes``, the others), so
    the bag misses no message from the start; the topics still unmatched at the timeout."""
    topics = set(recorder.topics)
    local = Counter(sub.topic_name for n in nodes for sub in n.subscriptions)
    pubs = [p for n in publishing for p in n.publishers if p.topic_name in topics]
    return wait_until(lambda: sorted({p.topic_name for p in pubs
                                      if p.get_subscription_count() < local[p.topic_name] + 1}),
                      timeout_s, recorder.alive)


def _wait_for_discovery(recorder, topics: list[str], timeout_s: float) -> list[str]:
    """Wait until the recorder subscribes to each of ``topics`` it records (another
    process's publishers: it finds them by discovery); those still waiting."""
    wanted = set(topics) & set(recorder.topics)
    return wait_until(lambda: sorted(wanted & set(recorder.waiting_for)), timeout_s,
                      recorder.alive)


def _wait_for_publishers(nodes, topics: list[str], timeout_s: float) -> list[str]:
    """Wait until every subscription of ``nodes`` on one of ``topics`` has matched a
    publisher: discovery is matched at each end on its own, and a sample written before
    the reader's end has matched is not delivered (the bag then missed the first one)."""
    wanted = set(topics)
    subs = [sub for n in nodes for sub in n.subscriptions if sub.topic_name in wanted]
    return wait_until(lambda: sorted({sub.topic_name for sub in subs
                                      if sub.get_publisher_count() < 1}), timeout_s)


def _bag_counts(path: Path) -> dict[str, int]:
    """Messages per topic in the finished bag, as a reader sees them."""
    from .bags.bagfile import open_reader

    with open_reader(path) as reader:
        return {c.topic: int(c.msgcount) for c in reader.connections}


def _bag_check(published: dict[str, int], recorded: dict[str, int]) -> dict:
    """Messages per topic, published by the demo's nodes and in the bag."""
    topics = sorted(set(published) | set(recorded))
    per = {t: {"published": published.get(t, 0), "recorded": recorded.get(t, 0)}
           for t in topics}
    missing = {t: c["published"] - c["recorded"] for t, c in per.items()
               if c["published"] != c["recorded"]}
    return {"topics": per, "messages": sum(recorded.values()), "complete": not missing,
            "difference": missing}


def _write_bvh(g: Received, with_pose: list[int], rate_hz: float, path: Path) -> str:
    """The received poses as BVH (mocap.bvh_write), on the model clock of their stamps."""
    from ..mocap.bvh_write import export_motion

    if not with_pose:
        return "no pose to write"
    stamps = np.array([g.stamp[i] for i in with_pose])
    frames = np.round((stamps - stamps[0]) * rate_hz).astype(np.int64)
    keep = np.concatenate([[True], np.diff(frames) > 0])
    res = export_motion(path, np.stack([g.positions[i] for i in with_pose])[keep],
                        np.stack([g.orientations[i] for i in with_pose])[keep], rate_hz,
                        frames=frames[keep])
    return (f"{res.frames} frames ({res.held_frames} held) -> {path}, the user's bones "
            f"{res.residual_mm_mean:.1f} mm from the estimate on average")


def run(out: Path, take: str = "cmu/amc/13_30", noise: str = "realistic", seed: int = 0,
        bag: bool = True, timeout_s: float = 60.0, teleop: str | None = None,
        vmc: str | None = None, bvh: Path | None = None,
        estimator_config: Path | None = None) -> dict:
    """Play ``take`` through the live nodes; write the bag, report.md and report.json.
    teleop, vmc: turn those outputs on (``_output_nodes``); bvh: write the body there;
    estimator_config: the estimator's settings (None: config/estimator.yaml; e.g.
    config/estimator_low_latency.yaml, what ``fusion-poser live`` runs)."""
    from ..mocap.sources import resolve_take
    from ..synth.playback import live_events
    from ..synth.settings import load_settings
    from .estimator_node import EstimatorNode
    from .player_process import PlayerProcess, events_digest

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mocap = resolve_take(take)
    events = live_events(mocap, load_settings(), noise, seed)
    print(f"{events.take_id}: {events.duration_s:.1f} s of motion, {events.num_events} sensor "
          f"samples (IMUs {events.imu_rate_hz:g} Hz, head tracker {events.tracker_rate_hz:g} Hz, "
          f"noise {noise})", flush=True)
    calib_dir = out / "calibrations"
    # Self-contained: nothing of the demo needs to leave this machine (docs/ros.md).
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    timeout_s = max(timeout_s, events.duration_s + 60.0)
    bag_path = out / "demo.mcap"
    recorder = None
    bag_doc = None
    rclpy.init(args=[])
    stack = contextlib.ExitStack()
    sent = stack.enter_context(_counting_publishes())
    rec_node = None
    try:
        if bag:
            # Polled by its own thread; its node in no executor (module doc).
            from .bags.record import BagRecorder
            rec_node = Node("demo_recorder")
            recorder = BagRecorder(rec_node, bag_path, None, overwrite=True,
                                   poll_period_s=0.05)
        est = EstimatorNode(parameter_overrides=[
            Parameter("config", value=str(estimator_config or "")),
            Parameter("calibration_dir", value=str(calib_dir)),
            Parameter("load_calibration", value=False),
            Parameter("publish_skeleton_tf", value=True)])
        monitor = Monitor()
        extra = _output_nodes(teleop, vmc)
        executor = SingleThreadedExecutor()
        for n in (est, monitor, *extra):
            executor.add_node(n)
        # The player runs in a process of its own (player_process: no shared GIL).
        player = stack.enter_context(contextlib.closing(
            PlayerProcess(take, noise, seed, events_digest(events))))
        if recorder is not None:
            short = _wait_for_discovery(recorder, player.topics, 30.0)
            short += _wait_for_recorder(recorder, [est, *extra], [est, monitor, *extra], 30.0)
            if short:
                print(f"bag: the recorder has not matched {', '.join(short)} within 30 s",
                      flush=True)
        here = (*est.subscribing_nodes, monitor, *extra, *([rec_node] if rec_node else []))
        short = _wait_for_publishers(here, player.topics, 30.0)
        if short:
            print(f"the player's {', '.join(short)} not matched within 30 s", flush=True)
        listeners = Counter(sub.topic_name for n in here for sub in n.subscriptions)
        player.go({t: listeners[t] for t in player.topics if listeners[t]})
        t_wall = time.monotonic()
        deadline = t_wall + timeout_s
        lookahead = est.estimator.lookahead_s + 0.5
        done_at = None
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            player.poll()
            if player.done.is_set() and done_at is None:
                done_at = time.monotonic()
            if done_at is not None and time.monotonic() - done_at > lookahead:
                break
        wall = time.monotonic() - t_wall
        if player.failed:
            print(f"player: {player.failed}", flush=True)
        base = player.start_stamp - float(events.truth_times[0]) if player.started.is_set() \
            else math.nan
        node_lat = np.array(est.latencies)
        health = est.estimator.sensors()
        calib = est.estimator.calibration
        settings = est.estimator.settings
        est.stop_inputs()               # its input thread publishes no more
        if recorder is not None:
            recorder.close()            # takes what is queued, then finishes the bag
            recorded = set(recorder.topics)
            published = dict(Counter(_per_topic(sent, recorded)) + Counter(
                {t: n for t, n in player.published.items() if t in recorded}))
        outputs = {"teleop_targets_published": sum(getattr(n, "published", 0) for n in extra),
                   "vmc_sent": sum(n.sender.sent for n in extra if hasattr(n, "sender"))}
        for n in (est, monitor, *extra):
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown()
    finally:
        stack.close()
        if recorder is not None:
            recorder.close()            # again after an error: the bag is closed regardless
        if rec_node is not None:
            rec_node.destroy_node()
        rclpy.try_shutdown()
    if recorder is not None:
        bag_doc = _bag_check(published, _bag_counts(bag_path))
        print(f"bag: {bag_doc['messages']} messages on {len(bag_doc['topics'])} topics, "
              + ("every published message recorded" if bag_doc["complete"] else
                 f"NOT every published message recorded (short: {bag_doc['difference']})"),
              flush=True)

    g = monitor.got
    # The session's standing height (eval's --standing session): this take's own.
    standing = posture.standing_height(posture.posture_height(events.truth.positions))
    heading = est.estimator.heading
    with_pose = [i for i, p in enumerate(g.positions) if len(p)]
    sel = lambda xs: [xs[i] for i in with_pose]                    # noqa: E731
    live = evaluate(events, sel(g.stamp), sel(g.state), sel(g.positions), sel(g.orientations),
                    sel(g.velocity), sel(g.latency_ms), base, standing, heading)
    # The take's last END_S of input is left out of the pose age and the state counts:
    # those frames wait for the silence timeouts once the take ends (100-160 ms more),
    # which a live rig never does (bench_ros leaves the end out too).
    end = base + float(events.stamps[-1]) - END_S
    ref, offline_states = offline(events, settings, base, end)
    keys = sorted(ref)
    off = evaluate(events, keys, *([ref[k][j] for k in keys] for j in range(5)), base,
                   standing, heading)
    # Like for like: the frames both have. Live also poses the take's last second, which
    # offline never reaches (nothing ticks it past the last sample), and may shed frames.
    at = {round(float(g.stamp[i]), 6): i for i in with_pose}
    both = [k for k in keys if k in at]
    live_both = evaluate(events, both, *([getattr(g, a)[at[k]] for k in both] for a in
                                          ("state", "positions", "orientations", "velocity",
                                           "latency_ms")), base, standing, heading)
    off_both = evaluate(events, both, *([ref[k][j] for k in both] for j in range(5)),
                        base, standing, heading)
    # Age of a pose on arrival: lookahead + processing + DDS, from the pose's own stamp;
    # every pose's age is reported besides.
    stamps = np.array(g.stamp, dtype=np.float64)
    before_end = stamps <= end
    age_all = (np.array(g.receive, dtype=np.float64) - stamps) * 1e3
    age_ms = age_all[before_end]
    states = state_counts(g.state)
    states_before_end = state_counts(np.array(g.state, dtype=np.int64)[before_end])
    doc = {
        "take": events.take_id, "noise": noise, "seed": seed, "wall_s": wall,
        "motion_s": events.duration_s, "poses_received": len(g.stamp), "states": states,
        # Without the take's last END_S, live and offline (the sensors' own gaps):
        "states_before_the_end": states_before_end,
        "states_offline_same_samples": offline_states,
        "live": live, "offline_same_samples": off,
        "same_frames": {"live": live_both, "offline": off_both,
                        "live_only": len(at) - len(both), "offline_only": len(keys) - len(both)},
        "processing_ms": _percentiles(node_lat),
        "pose_age_on_arrival_ms": _percentiles(age_ms),
        "pose_age_with_the_end_ms": _percentiles(age_all),
        "lookahead_ms": float(settings.window_offsets[-1] * 1e3 / settings.rate_hz),
        "calibration": None if calib is None else {
            "ok": calib.ok, "quality": calib.quality, "phi_deg": calib.phi_deg,
            "standing_height_m": calib.standing_height_m},
        "sensors": {h.name: {"received": h.received, "rejected": h.rejected,
                             "rate_hz": h.rate_hz} for h in health},
        "bag": str(bag_path) if bag else None,
        "bag_messages": bag_doc,
        "outputs": outputs,
    }
    if bvh is not None:
        try:
            doc["bvh"] = _write_bvh(g, with_pose, settings.rate_hz, Path(bvh))
        except (ValueError, OSError) as e:
            doc["bvh"] = f"not written: {e}"
        print(f"BVH: {doc['bvh']}", flush=True)
    write_atomic(out / "report.json", json.dumps(doc, indent=1, default=float))
    _picture(events, g, with_pose, base, out / "skeletons.png")
    _write_report(doc, out / "report.md")
    return doc


def _picture(events: SensorEvents, g: Received, with_pose: list[int], base: float,
             path: Path) -> None:
    """Estimated and true skeletons in the tracking frame at four moments of the take."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..render import draw_skeleton, set_equal_box

    if not with_pose:
        return
    picks = [with_pose[int(f * (len(with_pose) - 1))] for f in (0.1, 0.35, 0.6, 0.9)]
    fig = plt.figure(figsize=(16, 4.6))
    for k, i in enumerate(picks):
        t = g.stamp[i] - base
        true = linear_at(events.truth_times, events.truth.positions, np.array([t]))[0]
        pred = g.positions[i]
        ax = fig.add_subplot(1, 4, k + 1, projection="3d")
        draw_skeleton(ax, true, colour="0.25", label="ground truth")
        draw_skeleton(ax, pred, colour="tab:red", label="estimate (live)", alpha=0.85)
        set_equal_box(ax, np.concatenate([true, pred]))
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=12, azim=-60)
        err = 1000 * float(np.linalg.norm(pred - true, axis=1)[skeleton.EVAL_INDEX].mean())
        ax.set_title(f"t = {t:.1f} s: {State(g.state[i]).name.lower()}, {err:.0f} mm "
                     "(tracking frame)", fontsize=9)
        if k == 0:
            ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(f"{events.take_id}: live estimate over DDS (red) and ground truth (grey)",
                 fontsize=11)
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=90)
    finally:
        plt.close(fig)


def _fmt(d: dict, key: str, unit: str) -> str:
    v = d.get(key)
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f} {unit}"


def _write_report(doc: dict, path: Path) -> None:
    live, off = doc["live"], doc["offline_same_samples"]
    rows = [("MPJPE, body frame (15 joints)", "mpjpe_mm", "mm"),
            ("MPJPE, tracking frame", "global_mpjpe_mm", "mm"),
            ("joint angle error", "angle_deg", "deg"),
            ("root location error", "root_cm", "cm")]
    counts = ", ".join(f"{k} {v}" for k, v in sorted(doc["states"].items()))
    live_counts, off_counts = (", ".join(f"{k} {v}" for k, v in sorted(doc[key].items()))
                               for key in ("states_before_the_end",
                                           "states_offline_same_samples"))
    lines = [f"# Live demo: {doc['take']} (noise {doc['noise']}, seed {doc['seed']})", "",
             f"{doc['motion_s']:.1f} s of motion played as live sensors in {doc['wall_s']:.1f} s; "
             f"{doc['poses_received']} poses received ({counts}). Without the last "
             f"{END_S:g} s (the take's end: the silence timeouts), live: {live_counts}; the "
             f"same samples offline: {off_counts}.",
             "", "| metric | live (DDS) | same samples offline |", "|---|---|---|"]
    for title, key, unit in rows:
        lines.append(f"| {title} | {_fmt(live, key, unit)} | {_fmt(off, key, unit)} |")
    lines.append(f"| frames with a pose | {live.get('frames', 0)} | {off.get('frames', 0)} |")
    same = doc["same_frames"]
    lines += ["", f"On the {same['live'].get('frames', 0)} frames both have (live also "
              f"poses {same['live_only']} frames offline has not: the take's end, which only "
              f"the live clock reaches; offline has {same['offline_only']} live has not): "
              f"MPJPE live {_fmt(same['live'], 'mpjpe_mm', 'mm')}, offline "
              f"{_fmt(same['offline'], 'mpjpe_mm', 'mm')}; root live "
              f"{_fmt(same['live'], 'root_cm', 'cm')}, offline "
              f"{_fmt(same['offline'], 'root_cm', 'cm')}."]
    p, a = doc["processing_ms"], doc["pose_age_on_arrival_ms"]
    lines += ["", f"Latency: processing from a sample's arrival to the published pose p50 "
              f"{p['p50']:.2f} ms, p99 {p['p99']:.2f} ms; a pose arrives {a['p50']:.0f} ms "
              f"(p50) / {a['p99']:.0f} ms (p99) after the moment it shows, of which "
              f"{doc['lookahead_ms']:.0f} ms is the window's lookahead (the last "
              f"{END_S:g} s of input left out: at the end of a take the last frames wait "
              f"for the silence timeouts; with them p99 "
              f"{doc['pose_age_with_the_end_ms']['p99']:.0f} ms).", ""]
    c = doc["calibration"]
    if c:
        lines.append(f"Calibration: {'ok' if c['ok'] else 'failed'}, quality {c['quality']:.2f}, "
                     f"heading offset {c['phi_deg']:.1f} deg, standing height "
                     f"{c['standing_height_m']:.3f} m.")
    if doc["bag"]:
        b = doc.get("bag_messages") or {}
        kept = ("every message the nodes published" if b.get("complete") else
                f"NOT every message the nodes published (short: {b.get('difference')})")
        lines += ["", f"Bag: `{Path(doc['bag']).name}` (MCAP; `fusion-poser bag play` replays "
                  f"it): {b.get('messages', 0)} messages on {len(b.get('topics', {}))} "
                  f"topics, {kept}."]
    lines += ["", "![skeletons](skeletons.png)", ""]
    write_atomic(path, "\n".join(lines))
