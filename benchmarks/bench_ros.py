"""Live speed of the estimator node over DDS: latency per pose, CPU per body, bodies per machine.

    .venv/bin/python benchmarks/bench_ros.py [--bodies 1 2 4] [--seconds 12] [--take ID|FILE]
        [--load N] [--config YAML] [--skeleton-tf] [--per-process K ...] [--rigs R]
        [--param NAME:=VALUE ...]

For each count N: N estimator nodes, each in its own namespace (/body_<i>/..., body id
i), in processes of --per-process K bodies each (``estimator_node --bodies``; K 1: a
process per body), and one rig process (or --rigs R) publishing a real take's virtual
sensors to every namespace in real time: six sensor_msgs/Imu at 60 Hz and the head pose
at 72 Hz per body (synth.playback.live_events, realistic noise). A listener in this process receives
every BodyPose. Printed per N:
- processing latency (p50, p99 ms): from the arrival of the sample that completes a model
  frame in the node's callback to the pose and TF being published (the node measures it;
  reported in /diagnostics). JointState and markers are built only for subscribers, and
  nothing here subscribes to them (RViz would add about 1 ms per pose) unless
  ``--joint-states`` (the listener takes every body's JointState, as robot_state_publisher);
- pose age on arrival minus the window's lookahead (p50, p99 ms): listener receive time -
  pose stamp - lookahead, i.e. processing + DDS both ways + the wait for the slowest sensor
  to pass the frame (up to one IMU period);
- output rate per body (poses/s, 30 expected) and CPU per body (the node's process CPU
  seconds per wall second, from /proc), and the rig's CPU; idle CPU per body: the same
  over the 3 s after the rig stopped (sensors silent, the nodes waiting for them);
- how late the rig itself published (p50, p99 ms after each sample's stamp): one Python
  process publishing every body's sensors falls behind first, and its lateness is in
  every pose's age.
- poses skipped per body because the node was behind (``max_queue_delay_s``: a sample
  that waited too long in its queue completes its frame without a pose).
--config: the nodes' estimator settings (default: what ``fusion-poser live`` runs,
config/live.yaml's estimator_config); --skeleton-tf: TF for every joint too; --param: a
node parameter for every estimator (e.g. input_poll_period_s:=0.01), repeatable.
--load N: N bounded CPU-burning processes (fusion_poser_ros.cpu_load) run beside the
nodes for the whole run, as a game or a planner would on a real machine.
DDS on loopback only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), a random ROS_DOMAIN_ID.
Numbers only; nothing is asserted. Other load on the machine shows in the numbers: compare
rows of one run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import secrets
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TAKE = "bandai1/data/dataset-1_walk_normal_001.bvh"
IDLE_SECONDS = 3.0


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (Linux /proc), seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rig(take: str, bodies: list[str], seconds: float) -> int:
    """A rig process: the sensors of ``bodies`` (ids), in real time, for ``seconds``."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu

    from fusion_poser_ros.mocap.sources import resolve_take
    from fusion_poser_ros.ros import topics, wire
    from fusion_poser_ros.synth.playback import TRACKER, live_events
    from fusion_poser_ros.synth.settings import load_settings

    ev = live_events(resolve_take(take), load_settings())
    rclpy.init()
    node = rclpy.create_node("fp_bench_rig")
    pubs = []
    for b in bodies:
        ns = "/" + topics.body_prefix(b)
        row = [node.create_publisher(Imu, ns + topics.imu_topic(s), qos_profile_sensor_data)
               for s in ev.sites]
        row.append(node.create_publisher(PoseStamped, ns + topics.HEAD_TRACKER_POSE,
                                         qos_profile_sensor_data))
        pubs.append(row)
    deadline = time.monotonic() + 60
    while any(p.get_subscription_count() < 1 for row in pubs for p in row):
        if time.monotonic() > deadline:
            print("rig: estimators did not subscribe", file=sys.stderr)
            return 1
        time.sleep(0.01)
    print("READY", flush=True)
    cpu0 = time.process_time()
    period = ev.duration_s + 1.0 / ev.imu_rate_hz
    t0 = float(ev.stamps[0])
    base = node.get_clock().now().nanoseconds * 1e-9
    wall0 = time.monotonic()
    late: list[float] = []         # s each sample went out after its stamp's time
    k = 0
    while True:
        for i in range(ev.num_events):
            t = float(ev.stamps[i]) - t0 + k * period
            if t > seconds:
                node.destroy_node()
                rclpy.shutdown()
                # The rig's own lateness is in every pose's age, and its CPU seconds
                # since READY (not its start-up): printed for run().
                print("LATE " + json.dumps([float(np.percentile(late, q)) * 1e3
                                            for q in (50, 99)]
                                           + [time.process_time() - cpu0]), flush=True)
                return 0
            delay = t - (time.monotonic() - wall0)
            if delay > 0:
                time.sleep(delay)
            s = int(ev.sensor[i])
            stamp = base + t
            late.append(time.monotonic() - wall0 - t)
            for row in pubs:
                # As the serial drivers and the mocap player publish: serialized bytes.
                if s < TRACKER:
                    row[s].publish(wire.imu_message(stamp, topics.imu_frame(ev.sites[s]),
                                                    ev.orientation[i], ev.vector[i]))
                else:
                    row[s].publish(wire.pose_stamped_message(
                        stamp, topics.TRACKING_FRAME, ev.vector[i], ev.orientation[i]))
        k += 1


def groups(n: int, size: int) -> list[list[str]]:
    """Body ids 1..n in consecutive groups of ``size`` (the last may be smaller)."""
    ids = [str(b) for b in range(1, n + 1)]
    return [ids[i:i + size] for i in range(0, n, size)]


def run(n: int, take: str, seconds: float, env: dict, config: Path,
        skeleton_tf: bool = False, per_process: int = 1, rigs: int = 1,
        params: tuple[str, ...] = (), joint_states: bool = False) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from fusion_poser_ros.msg import BodyPose
    from rclpy.executors import SingleThreadedExecutor

    from fusion_poser_ros.ros import topics

    tmp = Path(env["ROS_LOG_DIR"])
    # One process per group of bodies (estimator_node --bodies: one participant for all).
    nodes = [subprocess.Popen(
        [sys.executable, "-m", "fusion_poser_ros.ros.estimator_node",
         "--bodies", ",".join(ids), "--ros-args",
         "-p", "load_calibration:=false", "-p", f"config:={config}",
         "-p", f"publish_skeleton_tf:={'true' if skeleton_tf else 'false'}",
         "-p", f"calibration_dir:={tmp / 'cal'}",
         *(a for p in params for a in ("-p", p))], env=env, cwd=ROOT,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for ids in groups(n, per_process)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("fp_bench_listener", context=ctx)
    got: dict[str, list] = {str(b): [] for b in range(1, n + 1)}
    diags: dict[str, dict] = {}

    def on_pose(msg):
        got[msg.body_id].append((node.get_clock().now().nanoseconds * 1e-9,
                                 msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                                 msg.state))

    def on_diag(msg):
        for s in msg.status:
            if s.name.startswith("fusion_poser: body ") and ":" not in s.name[19:]:
                diags[s.hardware_id] = {kv.key: kv.value for kv in s.values}

    for b in range(1, n + 1):
        node.create_subscription(BodyPose, f"/{topics.body_prefix(str(b))}{topics.BODY_POSE}",
                                 on_pose, 1000)
        if joint_states:
            from sensor_msgs.msg import JointState

            node.create_subscription(
                JointState, f"/{topics.body_prefix(str(b))}{topics.BODY_JOINT_STATES}",
                lambda msg: None, 100)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05)
                                               for _ in iter(stop.is_set, True)], daemon=True)
    spinner.start()
    # The rig: one process, or ``rigs`` processes with a share of the bodies each (a real
    # rig's drivers are processes of their own).
    rig_procs = [subprocess.Popen([sys.executable, __file__, "--rig", take, ",".join(ids),
                                   str(seconds)], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                                  text=True)
                 for ids in groups(n, math.ceil(n / rigs))]
    try:
        for rp in rig_procs:
            assert rp.stdout is not None
            if "READY" not in rp.stdout.readline():
                raise RuntimeError("a rig did not start")
        cpu0 = [cpu_seconds(p.pid) for p in nodes]
        wall0 = time.monotonic()
        lates = []
        for rp in rig_procs:
            rp.wait(timeout=seconds + 60)
            assert rp.stdout is not None
            for rest in rp.stdout:
                if rest.startswith("LATE "):
                    lates.append(json.loads(rest[5:]))
        rig_late = np.nanmax(np.array(lates)[:, :2], axis=0).tolist() if lates \
            else [math.nan] * 2
        rig_cpu = float(sum(x[2] for x in lates)) if len(lates) == len(rig_procs) \
            else math.nan
        wall = time.monotonic() - wall0
        cpu = [cpu_seconds(p.pid) - c for p, c in zip(nodes, cpu0, strict=True)]
        time.sleep(1.5)             # the last poses and one more diagnostics round
        # The nodes with their sensors silent (a rig switched off, a node started first).
        idle0 = [cpu_seconds(p.pid) for p in nodes]
        time.sleep(IDLE_SECONDS)
        idle = [cpu_seconds(p.pid) - c for p, c in zip(nodes, idle0, strict=True)]
    finally:
        for p in nodes:
            p.send_signal(signal.SIGINT)
        for p in nodes:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        stop.set()
        spinner.join(timeout=2)
        node.destroy_node()
        ex.shutdown()
        rclpy.shutdown(context=ctx)
    from fusion_poser_ros.runtime.settings import load_estimator_settings

    cfg = load_estimator_settings(config)
    lookahead = max(cfg.window_offsets) / cfg.rate_hz
    ages, rates = [], []
    for rows in got.values():
        rows = [r for r in rows if r[2] in (2, 3)]        # tracking or degraded: a pose
        if len(rows) > 30:
            # After calibration settles, and not the last second: when the rig stops, the
            # last frames wait for the silence timeout (a live rig never ends).
            end = rows[-1][1] - 1.0
            rows = [r for r in rows[30:] if r[1] < end]
            a = np.array([(r[0] - r[1] - lookahead) * 1e3 for r in rows])
            ages.append(a)
            span = rows[-1][1] - rows[0][1]
            rates.append((len(rows) - 1) / span if span > 0 else 0.0)
    age = np.concatenate(ages) if ages else np.zeros(0)
    p50 = [float(d.get("latency_p50_ms") or "nan") for d in diags.values()]
    p99 = [float(d.get("latency_p99_ms") or "nan") for d in diags.values()]
    skipped = [int(d.get("poses_skipped_behind") or 0) for d in diags.values()]
    return {"bodies": n, "per_process": per_process, "rigs": len(rig_procs), "wall_s": wall,
            "processing_p50_ms": float(np.nanmax(p50)) if p50 else float("nan"),
            "processing_p99_ms": float(np.nanmax(p99)) if p99 else float("nan"),
            "age_minus_lookahead_p50_ms": float(np.percentile(age, 50)) if age.size else None,
            "age_minus_lookahead_p99_ms": float(np.percentile(age, 99)) if age.size else None,
            "poses_per_s_min": float(min(rates)) if rates else 0.0,
            "poses_skipped_per_body": float(np.mean(skipped)) if skipped else 0.0,
            "cpu_per_body": float(np.sum(cpu) / n / wall), "rig_cpu": rig_cpu / wall,
            "idle_cpu_per_body": float(np.sum(idle) / n / IDLE_SECONDS),
            "rig_late_p50_ms": rig_late[0], "rig_late_p99_ms": rig_late[1],
            "bodies_reporting": len(diags)}


def live_estimator_config() -> Path:
    """The estimator settings ``fusion-poser live`` runs (config/live.yaml)."""
    from fusion_poser_ros.drivers.settings import load_live_settings

    return load_live_settings(None).estimator_path().resolve()


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--rig":
        return rig(sys.argv[2], sys.argv[3].split(","), float(sys.argv[4]))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bodies", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--take", default=None, help="mocap file or take id (default: a Bandai walk)")
    ap.add_argument("--load", type=int, default=0, metavar="N",
                    help="N CPU-burning processes beside the nodes")
    ap.add_argument("--config", type=Path, default=None,
                    help="estimator YAML (default: config/live.yaml's estimator_config)")
    ap.add_argument("--skeleton-tf", action="store_true", help="TF for every joint too")
    ap.add_argument("--joint-states", action="store_true",
                    help="subscribe to every body's JointState (as robot_state_publisher)")
    ap.add_argument("--per-process", type=int, nargs="+", default=[1], metavar="K",
                    help="bodies per estimator process (estimator_node --bodies); each K "
                         "is run for every count")
    ap.add_argument("--rigs", type=int, default=1, metavar="R",
                    help="rig processes sharing the bodies' sensors")
    ap.add_argument("--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="an estimator node parameter, for every node (repeatable)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    config = args.config or live_estimator_config()
    from fusion_poser_ros.paths import data_dir

    take = args.take or str(data_dir() / TAKE)
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_DOMAIN_ID=str(1 + secrets.randbelow(200)))
    env.setdefault("ROS_LOG_DIR", str(ROOT / "build" / "ros_log"))
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs; {time.strftime('%Y-%m-%d %H:%M')}; six IMUs at 60 Hz + head "
          f"tracker at 72 Hz per body, {args.seconds:g} s each; {args.load} CPU burner(s); "
          f"{config.name}{', skeleton TF' if args.skeleton_tf else ''}"
          f"{', JointState subscribed' if args.joint_states else ''}"
          f"{''.join(' -p ' + p for p in args.param)}")
    print("bodies | per process | processing p50 / p99 ms | age - lookahead p50 / p99 ms | "
          "poses/s (min) | skipped per body | CPU per body | rig CPU | rig late p50 / p99 ms | "
          "idle CPU per body")
    from fusion_poser_ros.cpu_load import CpuLoad

    rows = []
    for n, k in [(n, k) for n in args.bodies for k in args.per_process if k <= n or k == 1]:
        with CpuLoad(args.load):
            r = run(n, take, args.seconds, env, config, args.skeleton_tf, k, args.rigs,
                    tuple(args.param), args.joint_states)
        r["load_processes"] = args.load
        rows.append(r)
        a50, a99 = r["age_minus_lookahead_p50_ms"], r["age_minus_lookahead_p99_ms"]
        print(f"{n:6d} | {k:11d} | {r['processing_p50_ms']:6.2f} / {r['processing_p99_ms']:6.2f} | "
              f"{a50 if a50 is not None else float('nan'):7.1f} / "
              f"{a99 if a99 is not None else float('nan'):7.1f} | "
              f"{r['poses_per_s_min']:5.1f} | {r['poses_skipped_per_body']:5.0f} | "
              f"{100 * r['cpu_per_body']:5.1f} % | "
              f"{100 * r['rig_cpu']:5.1f} % | {r['rig_late_p50_ms']:6.1f} / "
              f"{r['rig_late_p99_ms']:6.1f} | {100 * r['idle_cpu_per_body']:5.1f} %",
              flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
