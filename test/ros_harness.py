"""A rig with faults, as a real process: publishes a real take's virtual sensors over DDS.

``python test/ros_harness.py PLAN.json`` where the plan names the take (a mocap file), how
long to play (the take is tiled), and faults at given times (s from the start):
  silence:   [{"sensor": "left_wrist", "from": 4, "to": 6}]   (sensor or "head_tracker")
  bad_quaternions: [{"sensor": "head", "at": 3.0, "kind": "nan" | "zero" | "non_unit"}]
  duplicates / out_of_order: [{"sensor": "pelvis", "at": 2.5}]
  malformed: [{"sensor": "right_wrist", "at": 3.6}]   (a sample's CDR bytes cut short)
  clock_jump: {"at": 9.0, "by": -8.0}     (every stamp after it; a bag that loops)
"namespaces": ["/p1", "/p2"] publishes the same rig to each (default: the root namespace).
"tracker_tf": true sends the head pose on /tf instead, as a chain tracking -> room -> hmd
(room a fixed offset and turn, as an optical system's base frame); "static_room" sends the
fixed tracking -> room edge once on /tf_static (latched, as a static broadcaster) instead.
Waits for the estimator's subscriptions (never a fixed sleep), plays in real time, prints
a JSON summary of what it sent.
"""

import json
import math
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from tf2_msgs.msg import TFMessage

from fusion_poser_ros import rotations as rot
from fusion_poser_ros.mocap.sources import resolve_take
from fusion_poser_ros.ros import conversions as cv
from fusion_poser_ros.ros import topics
from fusion_poser_ros.synth.playback import TRACKER, live_events
from fusion_poser_ros.synth.settings import load_settings


def tiled(ev, duration):
    """Events of passes of the take back to back until ``duration`` s."""
    period = ev.duration_s + 1.0 / ev.imu_rate_hz
    n = max(1, int(math.ceil(duration / period)))
    t = np.concatenate([ev.stamps + k * period for k in range(n)])
    keep = t - ev.stamps[0] <= duration
    rep = lambda a: np.concatenate([a] * n)[keep]          # noqa: E731
    return t[keep], rep(ev.sensor), rep(ev.orientation), rep(ev.vector)


def main():
    plan = json.loads(open(sys.argv[1]).read())
    ev = live_events(resolve_take(plan["take"]), load_settings(), plan.get("noise", "realistic"),
                     plan.get("seed", 0))
    stamps, sensor, q, v = tiled(ev, plan.get("duration_s", 10.0))
    stamps = stamps - stamps[0]
    names = list(ev.sites) + ["head_tracker"]
    faults = plan.get("faults", {})
    drop = np.zeros(len(stamps), dtype=bool)
    for f in faults.get("silence", []):
        k = names.index(f["sensor"])
        drop |= (sensor == k) & (stamps >= f["from"]) & (stamps < f["to"])
    extra = []                                  # (index, kind) inserted after index
    for f in faults.get("bad_quaternions", []):
        i = int(np.flatnonzero((sensor == names.index(f["sensor"])) & (stamps >= f["at"]))[0])
        extra.append((i, f["kind"]))
    for f in faults.get("duplicates", []):
        i = int(np.flatnonzero((sensor == names.index(f["sensor"])) & (stamps >= f["at"]))[0])
        extra.append((i, "duplicate"))
    for f in faults.get("malformed", []):
        i = int(np.flatnonzero((sensor == names.index(f["sensor"])) & (stamps >= f["at"]))[0])
        extra.append((i, "truncated"))
    swaps = set()
    for f in faults.get("out_of_order", []):
        idx = np.flatnonzero((sensor == names.index(f["sensor"])) & (stamps >= f["at"]))
        swaps.add((int(idx[0]), int(idx[1])))
    jump = faults.get("clock_jump")

    rclpy.init()
    node = rclpy.create_node("fp_test_rig")
    rigs = []
    for ns in plan.get("namespaces", [""]):
        pre = ns.rstrip("/") + "/" if ns else ""
        row = [node.create_publisher(Imu, pre + topics.imu_topic(s), qos_profile_sensor_data)
               for s in ev.sites]
        row.append(node.create_publisher(PoseStamped, pre + topics.HEAD_TRACKER_POSE,
                                         qos_profile_sensor_data))
        rigs.append(row)
    tf_pub = node.create_publisher(TFMessage, "/tf", 100) if plan.get("tracker_tf") else None
    if tf_pub is not None:
        for row in rigs:
            row[TRACKER] = tf_pub
    room_q = rot.from_yaw(np.array(0.4))
    room_p = np.array([1.0, -2.0, 0.0])
    static_room = plan.get("tracker_tf") == "static_room"
    if static_room:
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        static_pub = node.create_publisher(TFMessage, "/tf_static", latched)
        static_pub.publish(TFMessage(transforms=[cv.transform(
            node.get_clock().now().nanoseconds * 1e-9, topics.TRACKING_FRAME, "room",
            room_p, room_q)]))
    deadline = time.monotonic() + plan.get("match_timeout_s", 30.0)
    while any(p.get_subscription_count() < 1 for row in rigs for p in row):
        if time.monotonic() > deadline:
            sys.exit("rig: the estimator did not subscribe")
        time.sleep(0.01)
    base = node.get_clock().now().nanoseconds * 1e-9 + 0.05
    wall0 = time.monotonic() + 0.05
    speed = plan.get("speed", 1.0)
    sent = {"messages": 0, "bad": 0, "duplicates": 0, "swapped": 0, "malformed": 0,
            "base": base}

    def make(i, stamp, kind=None):
        k = int(sensor[i])
        qi = q[i].copy()
        if kind == "nan":
            qi[:] = np.nan
        elif kind == "zero":
            qi[:] = 0.0
        elif kind == "non_unit":
            qi *= 2.0
        if k < TRACKER:
            return k, cv.imu_message(stamp, topics.imu_frame(ev.sites[k]), qi, v[i])
        if tf_pub is not None:           # hmd in room, room in tracking: the same pose
            inv = rot.conjugate(room_q)
            hmd = cv.transform(stamp, "room", "hmd", rot.rotate(inv, v[i] - room_p),
                               rot.multiply(inv, qi))
            if static_room:
                return k, TFMessage(transforms=[hmd])
            base = cv.transform(stamp, topics.TRACKING_FRAME, "room", room_p, room_q)
            return k, TFMessage(transforms=[base, hmd])
        return k, cv.pose_stamped(stamp, topics.TRACKING_FRAME, v[i], qi)

    order = list(range(len(stamps)))
    for a, b in swaps:
        order[order.index(a)], order[order.index(b)] = b, a
        sent["swapped"] += 1
    inserts = {}
    for i, kind in extra:
        inserts.setdefault(i, []).append(kind)
    for i in order:
        if drop[i]:
            continue
        t = float(stamps[i])
        delay = t / speed - (time.monotonic() - wall0)
        if delay > 0:
            time.sleep(delay)
        stamp = base + t + (jump["by"] if jump and t >= jump["at"] else 0.0)
        k, msg = make(i, stamp)
        for pubs in rigs:
            pubs[k].publish(msg)
        sent["messages"] += 1
        for kind in inserts.get(i, []):
            if kind == "duplicate":
                for pubs in rigs:
                    pubs[k].publish(msg)
                sent["duplicates"] += 1
            elif kind == "truncated":       # raw bytes: no message object can be this
                for pubs in rigs:
                    pubs[k].publish(serialize_message(msg)[:40])
                sent["malformed"] += 1
            else:
                k2, bad = make(i, stamp + 1e-4, kind)
                for pubs in rigs:
                    pubs[k2].publish(bad)
                sent["bad"] += 1
    print(json.dumps(sent), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
