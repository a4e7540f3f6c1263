"""What one outgoing message costs: rclpy message objects against ``ros.wire`` bytes.

    .venv/bin/python benchmarks/bench_messages.py [--rounds 3] [--seconds 0.5]

For each message the nodes publish (sensor_msgs/Imu and geometry_msgs/PoseStamped from the
drivers and the player; BodyPose, TFMessage with the root's and 21 joints' transforms, and
JointState with the URDF's 60 revolute joints from the estimator), the time to build it
as a message object and serialize it (what ``publish`` of an object does) against the time
to write its bytes (``wire``, what the nodes publish). Rounds alternate the two, so a
noisy machine moves both alike. Prints per message p50 over the rounds of the mean time
per message (us) and the ratio. Numbers only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np


def _cases():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage

    from fusion_poser_ros import body_model, skeleton
    from fusion_poser_ros.ros import conversions as cv
    from fusion_poser_ros.ros import wire
    from fusion_poser_ros.runtime.estimates import PoseEstimate, State

    rng = np.random.default_rng(0)
    q, a = rng.normal(size=4), rng.normal(size=3)
    q /= np.linalg.norm(q)
    stamp = 1765987654.25
    orient = rng.normal(size=(skeleton.NUM_JOINTS, 4))
    orient /= np.linalg.norm(orient, axis=-1, keepdims=True)
    est = PoseEstimate(stamp=stamp, frame=0, state=State.TRACKING, reason="",
                       positions=rng.normal(size=(skeleton.NUM_JOINTS, 3)),
                       orientations=orient, root_velocity=np.zeros(3))
    names, angles = body_model.joint_state(orient)
    tfs = [("tracking", "body_1/body_root", rng.normal(size=3), q)] + [
        ("body_1/" + skeleton.JOINTS[int(p)], "body_1/" + skeleton.JOINTS[j],
         rng.normal(size=3), q) for j, p in enumerate(skeleton.PARENTS) if p >= 0]

    def joint_state_object():
        js = JointState(header=cv.header(stamp, "body_1/body_root"))
        js.name = list(names)
        js.position = [float(v) for v in angles]
        return serialize_message(js)

    return {
        "Imu": (lambda: serialize_message(cv.imu_message(stamp, "imu_head", q, a)),
                lambda: wire.imu_message(stamp, "imu_head", q, a)),
        "PoseStamped": (lambda: serialize_message(cv.pose_stamped(stamp, "tracking", a, q)),
                        lambda: wire.pose_stamped_message(stamp, "tracking", a, q)),
        "BodyPose": (lambda: serialize_message(cv.body_pose_message(est, "1", "tracking")),
                     lambda: wire.body_pose(est, "1", "tracking")),
        "TFMessage (22)": (lambda: serialize_message(TFMessage(
                               transforms=[cv.transform(stamp, *t) for t in tfs])),
                           lambda: wire.tf_message(stamp, tfs)),
        "JointState (60)": (joint_state_object,
                            lambda: wire.joint_state_message(stamp, "body_1/body_root",
                                                             tuple(names), angles)),
    }


def _mean_us(fn, seconds: float) -> float:
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(50):
            fn()
        n += 50
    return (time.perf_counter() - t0) / n * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=0.5, help="per message, way and round")
    args = ap.parse_args(argv)
    cases = _cases()
    print(f"# {platform.node()} {platform.machine()}; {time.strftime('%Y-%m-%d %H:%M')}; "
          f"{args.rounds} rounds of {args.seconds:g} s per message and way")
    print("message | object + serialize us (p50) | bytes us (p50) | ratio")
    for name, (obj, raw) in cases.items():
        a, b = [], []
        for _ in range(args.rounds):
            a.append(_mean_us(obj, args.seconds))
            b.append(_mean_us(raw, args.seconds))
        pa, pb = float(np.median(a)), float(np.median(b))
        print(f"{name} | {pa:.1f} | {pb:.1f} | {pa / pb:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
