"""The estimator judges a late input by arrival, not only by stamps (runtime/estimator.py).

A ROS node under CPU load gets its backlog from rclpy's executor one message per ready
subscription per wait (round robin), so the 72 Hz head tracker falls behind the 60 Hz IMUs
in stamp time while it still arrives all the time. Such an input must be waited for (up to
``timeouts.lost_s``), not reported stale; an input that stops arriving must still turn
degraded and lost as in stamp order. Real take (CMU 13_30, the demo's), synthesized at the
rig's rates (``synth.playback.live_events``), the shipped estimator.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from fusion_poser_ros import skeleton
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.runtime import samples
from fusion_poser_ros.runtime.estimator import Estimator, State
from fusion_poser_ros.runtime.settings import load_estimator_settings
from fusion_poser_ros.synth.playback import live_events
from fusion_poser_ros.synth.settings import load_settings

WRIST = skeleton.SENSOR_SITES.index("left_wrist")
SENSORS = len(skeleton.SENSOR_SITES) + 1
SETTINGS = load_estimator_settings()          # the shipped estimator, config/estimator.yaml
TIMEOUTS = SETTINGS.timeouts


def round_robin(table: samples.SampleTable, busy: float, per_s: float | None = None
                ) -> np.ndarray:
    """Row order in which a single-threaded rclpy executor hands ``table`` to a node.

    Each message is queued on its sensor's subscription at its stamp (a simulated wall
    clock); on each wait every subscription with a queued message delivers its oldest, one
    after another; handling a message costs the same fixed time, so that the node is
    ``busy`` (1.0: 100 %) of the time at ``per_s`` messages a second (default: the table's
    average rate).
    """
    stamp, sensor = table.stamp, table.sensor
    n = len(stamp)
    cost = busy / (per_s or n / float(stamp[-1] - stamp[0]))
    queues = [deque() for _ in range(SENSORS)]
    order: list[int] = []
    j, wall = 0, float(stamp[0])
    while len(order) < n:
        while j < n and stamp[j] <= wall:
            queues[sensor[j]].append(j)
            j += 1
        ready = [q for q in queues if q]
        if not ready:
            wall = float(stamp[j])          # idle until the next message
            continue
        for q in ready:                     # one wait: one message per ready subscription
            order.append(q.popleft())
            wall += cost
    return np.asarray(order)


@pytest.fixture(scope="module")
def table(data):
    take = sources.resolve_take("cmu/amc/13_30", data=data)
    return samples.from_events(live_events(take, load_settings(), "realistic", seed=0))


def run(table: samples.SampleTable) -> list:
    est = Estimator(SETTINGS)
    out = samples.feed(est, table) + est.pop()
    assert est.frames_skipped == 0
    return out


def count(outputs, state) -> int:
    return sum(o.state == state for o in outputs)


def poses(outputs) -> dict:
    return {o.frame: o for o in outputs if o.has_pose}


@pytest.fixture(scope="module")
def stamp_order(table):
    return run(table)


def test_round_robin_delivery_is_not_degraded(table, stamp_order):
    ref = poses(stamp_order)
    assert len(ref) > 500
    for busy in (0.95, 1.0):
        order = round_robin(table, busy)
        assert sorted(order.tolist()) == list(range(len(table)))
        # The simulation is what the estimator was wrong on: the tracker behind in stamps.
        assert (np.diff(order) < 0).sum() > 100
        out = run(table.rows(order))
        got = poses(out)
        assert abs(len(got) - len(ref)) <= 2
        assert count(out, State.DEGRADED) <= count(stamp_order, State.DEGRADED) + 3
        assert count(out, State.LOST) == 0
        common = sorted(set(got) & set(ref))
        assert len(common) >= len(ref) - 2
        diff = max(float(np.abs(got[f].body_positions - ref[f].body_positions).max())
                   for f in common)
        assert diff < 5e-3, busy
        root = max(float(np.linalg.norm(got[f].root_position - ref[f].root_position))
                   for f in common)
        assert root < 5e-3, busy


def test_overloaded_node_calibrates_and_keeps_every_frame(table, stamp_order):
    """105 % busy: the backlog grows without bound. The tracker is waited for until it is
    ``lost_s`` behind, then the poses are degraded (root dead-reckoned), never skipped."""
    out = run(table.rows(round_robin(table, 1.05)))
    got, ref = poses(out), poses(stamp_order)
    assert abs(len(got) - len(ref)) <= 2
    first_degraded = next(o.frame for o in out if o.state == State.DEGRADED)
    assert first_degraded - min(ref) > 60              # over 2 s tracked first
    assert all("head_tracker/pose stale" in o.reason
               for o in out if o.state == State.DEGRADED)
    # Held for at most lost_s behind the newest stamp (bounded delay and memory).
    look = max(SETTINGS.window_offsets) / SETTINGS.rate_hz
    assert max(o.newest_stamp - o.stamp - look for o in out) <= TIMEOUTS.lost_s + 0.05


def silenced(table, t_stop: float):
    keep = ~((table.sensor == WRIST) & (table.stamp >= t_stop))
    return table.rows(np.flatnonzero(keep))


def test_silent_imu_degraded_then_lost_as_in_stamp_order(table):
    t_stop = float(table.stamp[0] + table.stamp[-1]) / 2
    quiet = silenced(table, t_stop)
    to, look = TIMEOUTS, max(SETTINGS.window_offsets) / SETTINGS.rate_hz

    def onsets(out):
        after = [o for o in out if o.stamp + look >= t_stop]
        d = next(o for o in after if "imu/left_wrist/data stale" in o.reason)
        lost = next(o for o in after if o.state == State.LOST)
        assert d.state == State.DEGRADED and d.has_pose
        assert "imu/left_wrist/data lost" in lost.reason and not lost.has_pose
        return d, lost, after

    ref_d, ref_lost, _ = onsets(run(quiet))
    rig_rate = len(table) / float(table.stamp[-1] - table.stamp[0])   # all sensors on
    for busy in (1.0, 1.05):
        d, lost, after = onsets(run(quiet.rows(round_robin(quiet, busy, rig_rate))))
        # Degraded from degraded_s of silence, lost from lost_s: as in stamp order.
        assert abs(d.frame - ref_d.frame) <= 1 and abs(lost.frame - ref_lost.frame) <= 1
        assert d.stamp + look >= t_stop + to.degraded_s - to.max_wait_s
        assert d.stamp + look <= t_stop + to.degraded_s + to.max_wait_s
        assert lost.stamp + look - t_stop == pytest.approx(to.lost_s, abs=0.1)
        if busy <= 1.0:
            # The silent IMU holds frames no longer than max_wait_s once it stops arriving.
            silent = [o for o in after if o.stamp + look >= t_stop + to.max_wait_s]
            assert max(o.newest_stamp - o.stamp - look for o in silent[:30]) \
                <= to.max_wait_s + 0.05


def overloaded(table: samples.SampleTable, msg_s: float, pose_s: float,
               max_delay_s: float) -> tuple[Estimator, list, np.ndarray]:
    """A node on a machine too busy for it, as ``round_robin`` delivers, with each message
    costing ``msg_s`` and each pose computed and published ``pose_s`` more. With
    ``max_delay_s`` the node sets ``skip_poses`` for a message that waited longer than
    that in its queue (estimator_node's ``max_queue_delay_s``). The estimator, its outputs
    and each pose's age when published (simulated wall clock - stamp, s)."""
    est = Estimator(SETTINGS)
    stamp, sensor = table.stamp, table.sensor
    sites, kind = skeleton.SENSOR_SITES, table.acceleration
    queues: list[deque] = [deque() for _ in range(SENSORS)]
    out, ages = [], []
    j, wall, n = 0, float(stamp[0]), len(stamp)
    while j < n or any(queues):
        while j < n and stamp[j] <= wall:
            queues[sensor[j]].append(j)
            j += 1
        ready = [q for q in queues if q]
        if not ready:
            wall = float(stamp[j])
            continue
        for q in ready:
            i = q.popleft()
            est.skip_poses = max_delay_s > 0 and wall - stamp[i] > max_delay_s
            if sensor[i] < len(sites):
                est.push_imu(sites[sensor[i]], stamp[i], table.quaternion[i],
                             table.vector[i], kind)
            else:
                est.push_tracker(stamp[i], table.vector[i], table.quaternion[i])
            wall += msg_s
            for o in est.pop():
                out.append(o)
                if o.has_pose:
                    wall += pose_s
                    ages.append(wall - o.stamp)
    return est, out, np.array(ages)


def test_a_node_behind_skips_stale_poses_and_keeps_up(table, stamp_order):
    """Per second of input: 432 messages at 0.5 ms and 30 poses at 30 ms, 1.1 s of work.
    Queueing all of it, poses end seconds old; shedding the poses of frames completed by a
    sample that waited over 0.1 s, every published pose is fresh, most are still
    published, and those are the poses of stamp order (states honest, no extra LOST)."""
    look = max(SETTINGS.window_offsets) / SETTINGS.rate_hz
    _, _, queued = overloaded(table, 0.5e-3, 30e-3, 0.0)
    assert queued.max() - look > 2.0                  # the backlog only grows
    est, out, ages = overloaded(table, 0.5e-3, 30e-3, 0.1)
    got, ref = poses(out), poses(stamp_order)
    assert est.poses_skipped > 30
    assert len(got) + est.poses_skipped >= len(ref) - 2
    assert len(got) > 0.6 * len(ref)
    assert np.percentile(ages - look, 99) < 0.1 + 0.1   # delay bound + one pose's work
    assert count(out, State.LOST) == 0
    assert count(out, State.DEGRADED) <= count(stamp_order, State.DEGRADED) + 3
    common = sorted(set(got) & set(ref))
    assert len(common) == len(got)
    # A skipped stretch restarts the output filter and eq. 11 from eq. 10: close to the
    # stamp-order pose (which was smoothed through), not equal.
    body = np.median([np.abs(got[f].body_positions - ref[f].body_positions).max()
                      for f in common])
    assert body < 5e-3
