"""The demo's mocap player in a process of its own.

In one process, the player's 430 messages a second and the estimator shared Python's
GIL: beside two CPU burners a pose waited for the player's publishing as well as for the
machine (the demo's pose age p99 76-163 ms over three runs; with the player here, 73-107
ms: docs/ros.md, "Measured"). A live rig's drivers are other processes too. The sensors
go out reliably, after a settle time, and the child waits for their acknowledgements
before it ends, so the demo's bag still holds every sample (across processes a best-effort
sample, or one written right after the match, can be lost).

The child synthesizes the same sensor events as the parent (``live_events`` of the same
take, profile and seed, checked by a digest) and talks to the parent over a pipe with
small tuples only (no object of the take crosses it):

    child -> parent  ("ready", topics, digest)       its publishers exist
    parent -> child  ("go", {topic: subscribers})     start once each has that many
    child -> parent  ("started", start_stamp)         node clock at the first sample
    child -> parent  ("done", {topic: published}, failed)
    parent -> child  ("stop",)                        at any time
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import threading
import time
from multiprocessing.connection import Connection

import numpy as np

START_TIMEOUT_S = 60.0      # reading a take from xz and synthesizing it: seconds
SETTLE_S = 0.5              # after every subscriber matched, before the first sample


def events_digest(events) -> str:
    """Identity of a take's sensor events: both processes must play the same samples."""
    h = hashlib.sha256()
    for a in (events.stamps, events.sensor, events.vector, events.orientation):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _child(conn: Connection, take: str, noise: str, seed: int) -> None:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from ..mocap.sources import resolve_take
    from ..synth.playback import live_events
    from ..synth.settings import load_settings
    from .demo import _counting_publishes, _per_topic, wait_until
    from .mocap_player_node import MocapPlayerNode

    events = live_events(resolve_take(take), load_settings(), noise, seed)
    rclpy.init(args=[])
    gate = threading.Event()
    stop = threading.Event()
    try:
        with _counting_publishes() as sent:
            player = MocapPlayerNode(events=events, gate=gate, parameter_overrides=[
                Parameter("reliable", value=True)])     # the bag loses none (the node's doc)
            pubs = list(player.publishers)
            conn.send(("ready", sorted({p.topic_name for p in pubs}), events_digest(events)))

            def listen() -> None:
                try:
                    while not stop.is_set():
                        msg = conn.recv()
                        if msg[0] == "go":
                            short = wait_until(lambda need=msg[1]: sorted(
                                {p.topic_name for p in pubs
                                 if p.get_subscription_count() < need.get(p.topic_name, 0)}),
                                30.0)
                            if short:
                                player.get_logger().warning(
                                    f"not every subscriber matched {', '.join(short)} "
                                    "within 30 s: playing anyway")
                            # Both ends report the match before the reliable handshake
                            # is done: a sample written at once was still lost to the
                            # recorder now and then (the first one or two of a topic).
                            time.sleep(SETTLE_S)
                            gate.set()
                        elif msg[0] == "stop":
                            break
                except (EOFError, OSError):     # the parent went away
                    pass
                stop.set()

            threading.Thread(target=listen, daemon=True, name="player_pipe").start()
            executor = SingleThreadedExecutor()
            executor.add_node(player)
            told_start = False
            while not stop.is_set() and not player.done.is_set():
                executor.spin_once(timeout_sec=0.05)
                if player.started.is_set() and not told_start:
                    conn.send(("started", player.start_stamp))
                    told_start = True
            if player.started.is_set() and not told_start:
                conn.send(("started", player.start_stamp))
            player.stop()
            # The last samples may still be in flight: a reliable reader (the recorder) has
            # them only once acknowledged, and a writer that is gone resends nothing.
            for pub in player.pub_imu.values():
                pub.wait_for_all_acked(Duration(seconds=2.0))
            player.pub_head.wait_for_all_acked(Duration(seconds=2.0))
            conn.send(("done", _per_topic(sent, {p.topic_name for p in pubs}), player.failed))
            executor.remove_node(player)
            player.destroy_node()
            executor.shutdown()
    finally:
        rclpy.try_shutdown()
        conn.close()


class PlayerProcess:
    """Parent side: start the child, let it go, follow it. Attributes mirror the player
    node's (``started``, ``start_stamp``, ``done``) plus ``published`` per topic."""

    def __init__(self, take: str, noise: str, seed: int, digest: str):
        ctx = mp.get_context("spawn")   # a fresh interpreter: no rclpy state is inherited
        self._conn, child_conn = ctx.Pipe()
        self._proc = ctx.Process(target=_child, args=(child_conn, take, noise, seed),
                                 name="mocap_player", daemon=True)
        self._proc.start()
        child_conn.close()
        self.started = threading.Event()
        self.done = threading.Event()
        self.start_stamp = float("nan")
        self.published: dict[str, int] = {}
        self.failed: str | None = None
        msg = self._recv(START_TIMEOUT_S)
        if msg is None or msg[0] != "ready":
            raise RuntimeError(f"the mocap player process did not start ({self._why()})")
        self.topics: list[str] = list(msg[1])
        if msg[2] != digest:
            self.close()
            raise RuntimeError("the mocap player process synthesized other samples than "
                               "the demo (digest differs)")

    def _why(self) -> str:
        code = self._proc.exitcode
        return "still running" if code is None else f"exit code {code}"

    def _recv(self, timeout_s: float):
        try:
            if self._conn.poll(timeout_s):
                return self._conn.recv()
        except (EOFError, OSError):
            pass
        return None

    def go(self, required: dict[str, int]) -> None:
        self._conn.send(("go", dict(required)))

    def poll(self) -> None:
        """Take what the child said since the last call (non-blocking)."""
        while not self.done.is_set():
            msg = self._recv(0.0)
            if msg is None:
                if not self._proc.is_alive():
                    self.failed = self.failed or f"the player process ended ({self._why()})"
                    self.done.set()
                return
            if msg[0] == "started":
                self.start_stamp = float(msg[1])
                self.started.set()
            elif msg[0] == "done":
                self.published = dict(msg[1])
                self.failed = msg[2]
                self.done.set()

    def wait_done(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not self.done.is_set() and time.monotonic() < deadline:
            self.poll()
            time.sleep(0.01)

    def close(self) -> None:
        try:
            self._conn.send(("stop",))
        except (OSError, ValueError):
            pass
        self.wait_done(5.0)
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=2.0)
        self._conn.close()
