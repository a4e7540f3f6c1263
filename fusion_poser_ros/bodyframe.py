"""The body frame T(t) and the paper's input, target and calibration equations.

Pure numpy functions, vectorised over leading axes, one implementation per equation of
Kim & Lee 2022 (Sensors 22:4846), named after them:

- eq. 5  ``root_frame``: T(t) = [R(theta_y); p_root], yaw-only rotation about +z at the root.
         ``to_body`` / ``to_world`` move points, vectors and orientations between frames.
- eq. 1-3 ``frame_inputs``: per model frame, head height then, for each IMU in
         ``skeleton.SENSOR_SITES`` order, orientation (w, x, y, z, sign-fixed w >= 0) and
         acceleration (m/s^2), both in T(t): 1 + 6 * (4 + 3) = 43 features.
         ``windows``: the frames t+f for the configured offsets f, for every valid t.
- targets ``frame_targets``: 21 joint positions and orientations in T(t), and the root's
         horizontal velocity in T(t) (m/s, forward and left). Velocity is in the body frame
         because the inputs are heading-invariant: a world velocity is not predictable
         from them. ``velocity_to_world`` turns it back for eq. 11.
- eq. 7  ``heading_offset``: phi* mapping the IMU world onto the tracker world, from the
         head IMU's heading against the head tracker's at calibration.
- eq. 8  ``root_orientation`` (with ``sensor_to_bone`` / ``bone_orientation``, the
         standard sensor-to-bone calibration R_offset = R_sensor^-1 R_bone at a known pose).
- eq. 9  ``root_heading``: theta_y* = yaw of R_root(t). Two definitions of "yaw"
         (``HEADINGS``): ``forward``, the paper's, the pelvis forward axis projected on the
         ground, degenerate lying on the back or front; ``twist``, the twist of R_root about
         the vertical, defined for a lying body too. A model is trained for one and says
         which in its metadata; every body frame of its data and its estimator uses it.
- eq. 10 ``root_position``: p_root = p_tracker - R(theta_y*) p_head(body frame).
- eq. 11 ``smooth_root_step`` / ``smooth_root``:
         p'_xz(t) = p'_xz(t-1) + alpha (p_xz(t) - p'_xz(t-1)) + (1 - alpha) v_xz dt.

Axes: z up (REP-103), so the paper's horizontal "xz" plane is our x-y plane and its
vertical "y" (head height) is our z. Quaternions (w, x, y, z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rotations as rot
from . import skeleton

Array = np.ndarray

FEATURES_PER_IMU = 7          # quaternion (4) + acceleration (3)
NUM_IMUS = len(skeleton.SENSOR_SITES)
NUM_INPUTS = 1 + NUM_IMUS * FEATURES_PER_IMU      # 43
INPUT_NAMES: tuple[str, ...] = ("head_height",) + tuple(
    f"{site}.{c}" for site in skeleton.SENSOR_SITES
    for c in ("qw", "qx", "qy", "qz", "ax", "ay", "az"))
PELVIS = skeleton.SENSOR_SITES.index("pelvis")
HEADINGS = ("forward", "twist")
# The paper's: what a manifest, checkpoint or model that names no heading was made with
# (all before session 11); synth's default is config/synth.yaml's (twist).
DEFAULT_HEADING = "forward"
HEAD = skeleton.SENSOR_SITES.index("head")


# --------------------------------------------------------------------------------------
# eq. 5: the body frame


@dataclass(frozen=True)
class BodyFrame:
    """T(t): yaw (T,) about +z and origin (T, 3) at the root, in the world frame."""

    yaw: Array
    origin: Array

    @property
    def q(self) -> Array:
        return rot.from_yaw(self.yaw)


def root_frame(root_q: Array, root_p: Array, heading: str = DEFAULT_HEADING) -> BodyFrame:
    """Eq. 5: T(t) = [R(theta_y); p_root], theta_y the root's heading (pitch, roll dropped)."""
    return BodyFrame(yaw=root_heading(root_q, heading),
                     origin=np.asarray(root_p, dtype=np.float64))


def _lift(a: Array, frame_ndim: int, x_ndim: int) -> Array:
    """Insert axes after the frame's leading axes so ``a`` broadcasts against x."""
    extra = x_ndim - frame_ndim - 1
    return a.reshape(a.shape[:frame_ndim] + (1,) * extra + a.shape[frame_ndim:])


def to_body(frame: BodyFrame, x: Array, kind: str) -> Array:
    """World -> body frame. kind: "point" (..., 3), "vector" (..., 3), "rotation" (..., 4).

    x has the frame's leading axes (e.g. T) and any number of axes after them (e.g. joints).
    """
    x = np.asarray(x, dtype=np.float64)
    nd = np.ndim(frame.yaw)
    q_inv = _lift(rot.conjugate(frame.q), nd, x.ndim)
    if kind == "point":
        return rot.rotate(q_inv, x - _lift(frame.origin, nd, x.ndim))
    if kind == "vector":
        return rot.rotate(q_inv, x)
    if kind == "rotation":
        return rot.multiply(q_inv, x)
    raise ValueError(f"kind must be point, vector or rotation, got {kind!r}")


def to_world(frame: BodyFrame, x: Array, kind: str) -> Array:
    """Body frame -> world, the inverse of ``to_body``."""
    x = np.asarray(x, dtype=np.float64)
    nd = np.ndim(frame.yaw)
    q = _lift(frame.q, nd, x.ndim)
    if kind == "point":
        return rot.rotate(q, x) + _lift(frame.origin, nd, x.ndim)
    if kind == "vector":
        return rot.rotate(q, x)
    if kind == "rotation":
        return rot.multiply(q, x)
    raise ValueError(f"kind must be point, vector or rotation, got {kind!r}")


# --------------------------------------------------------------------------------------
# eq. 1-3: inputs, windows; targets


def frame_inputs(head_height: Array, imu_q: Array, imu_acc: Array, yaw: Array) -> Array:
    """Eq. 1-3: (T, 43) model inputs.

    head_height (T,): tracker height above the floor (world z). imu_q (T, 6, 4): bone
    orientations from the calibrated IMUs in the tracker world. imu_acc (T, 6, 3): free
    accelerations in the tracker world. yaw (T,): heading of T(t). Layout per frame:
    [head_height, then per IMU (SENSOR_SITES order) qw qx qy qz ax ay az] (``INPUT_NAMES``).
    """
    q_inv = rot.from_yaw(-np.asarray(yaw, dtype=np.float64))[:, None]
    q = rot.canonical(rot.multiply(q_inv, imu_q))
    a = rot.rotate(q_inv, imu_acc)
    per_imu = np.concatenate([q, a], axis=-1).reshape(q.shape[0], -1)
    return np.concatenate([np.asarray(head_height, dtype=np.float64)[:, None], per_imu], axis=1)


def split_inputs(x: Array) -> tuple[Array, Array, Array]:
    """Inverse of the layout: head height (...,), orientations (..., 6, 4), acc (..., 6, 3)."""
    per = x[..., 1:].reshape(x.shape[:-1] + (NUM_IMUS, FEATURES_PER_IMU))
    return x[..., 0], per[..., :4], per[..., 4:]


def window_centres(num_frames: int, offsets: list[int] | Array, pad_before: int = 0) -> Array:
    """Centre frames t whose window t + f (every configured f) lies inside the take, or
    reaches at most ``pad_before`` frames before its start."""
    offsets = np.asarray(offsets, dtype=np.int64)
    return np.arange(max(0, -int(offsets.min()) - int(pad_before)),
                     num_frames - max(0, int(offsets.max())))


def windows(x: Array, offsets: list[int] | Array, pad_before: int = 0) -> tuple[Array, Array]:
    """Eq. 1: stacked frames (N, len(offsets), F) for every valid centre t, and the centres.

    Row n holds x[t_n + f] for f in offsets (offsets come from configuration). Frames
    before the take's first (``pad_before`` at most) are its first frame, as the streaming
    estimator pads a window that reaches before its timeline's start.
    """
    offsets = np.asarray(offsets, dtype=np.int64)
    centres = window_centres(x.shape[0], offsets, pad_before)
    return x[np.maximum(centres[:, None] + offsets[None, :], 0)], centres


def root_velocity(root_p: Array, dt: float) -> Array:
    """(T, 3) world velocity of the root, m/s (second-order central differences)."""
    return np.gradient(np.asarray(root_p, dtype=np.float64), dt, axis=0)


def velocity_to_world(v_body: Array, yaw: Array) -> Array:
    """Horizontal body-frame velocity (..., 2) -> world (..., 2) (for eq. 11)."""
    c, s = np.cos(yaw), np.sin(yaw)
    vx, vy = v_body[..., 0], v_body[..., 1]
    return np.stack([c * vx - s * vy, s * vx + c * vy], axis=-1)


@dataclass
class Targets:
    """Model targets of one take, frames on the model clock."""

    positions: Array       # (T, 21, 3) joint positions in T(t), m
    rotations: Array       # (T, 21, 4) joint orientations in T(t), w >= 0
    root_velocity: Array   # (T, 2) root's horizontal velocity in T(t), m/s (forward, left)
    root_yaw: Array        # (T,) heading of T(t) in the world, rad
    root_position: Array   # (T, 3) origin of T(t) in the world, m


def frame_targets(positions: Array, rotations: Array, dt: float,
                  heading: str = DEFAULT_HEADING) -> Targets:
    """Targets from global joint positions (T, 21, 3) and orientations (T, 21, 4)."""
    frame = root_frame(rotations[:, 0], positions[:, 0], heading)
    v_world = root_velocity(positions[:, 0], dt)
    return Targets(
        positions=to_body(frame, positions, "point"),
        rotations=rot.canonical(to_body(frame, rotations, "rotation")),
        root_velocity=to_body(frame, v_world, "vector")[:, :2],
        root_yaw=frame.yaw, root_position=frame.origin)


# --------------------------------------------------------------------------------------
# calibration: eq. 7, 8, sensor-to-bone offsets


def mean_rotation(q: Array, axis: int = 0) -> Array:
    """Average of nearby rotations: sign-aligned quaternion mean, renormalised.

    Accurate (to second order in the spread) for the few-degree spreads of a held pose.
    """
    q = np.moveaxis(np.asarray(q, dtype=np.float64), axis, 0)
    ref = q[0]
    signs = np.where(np.sum(q * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return rot.normalize(np.sum(q * signs, axis=0))


def circular_mean(angles: Array) -> float:
    angles = np.asarray(angles, dtype=np.float64)
    return float(np.arctan2(np.mean(np.sin(angles)), np.mean(np.cos(angles))))


def heading_offset(tracker_q: Array, head_imu_q: Array, head_imu_in_tracker: Array) -> float:
    """Eq. 7: phi_y*, the yaw that maps the IMU world onto the tracker world.

    phi = theta(tracker heading of the head IMU) - theta(head IMU's own heading), averaged
    (circular mean) over the calibration frames. tracker_q (N, 4) in the tracker world,
    head_imu_q (N, 4) in the IMU world; head_imu_in_tracker (4,): the head IMU's frame in
    the tracker's frame (rig geometry: both sit on the headset), so the tracker tells where
    the head IMU points in the tracker world. Then v_tracker = R_z(phi) v_imu.
    """
    predicted = rot.multiply(tracker_q, head_imu_in_tracker)
    return circular_mean(rot.yaw(predicted) - rot.yaw(head_imu_q))


def imu_to_tracker(phi: float, x: Array, kind: str = "rotation") -> Array:
    """IMU world -> tracker world: orientations (..., 4) or vectors (..., 3)."""
    q = rot.from_yaw(np.asarray(phi, dtype=np.float64))
    return rot.multiply(q, x) if kind == "rotation" else rot.rotate(q, x)


def sensor_to_bone(sensor_q: Array, bone_q: Array) -> Array:
    """R_offset = R_sensor^-1 R_bone at a pose whose bone orientations are known.

    Both in the same (tracker) world. Then R_bone(t) = R_sensor(t) R_offset.
    """
    return rot.multiply(rot.conjugate(sensor_q), bone_q)


def bone_orientation(imu_q: Array, phi: float, offset: Array) -> Array:
    """Calibrated bone orientation in the tracker world: R(phi) R^_imu(t) R_offset."""
    return rot.multiply(imu_to_tracker(phi, imu_q), offset)


def root_orientation(pelvis_q: Array, pelvis_q_c: Array, phi: float, root_q_c: Array) -> Array:
    """Eq. 8: root orientation from the pelvis IMU, calibrated at frame c.

    R_root(t) = R(phi) R^(t) R^(c)^-1 R(phi)^-1 R_root(c), i.e. ``bone_orientation`` with
    R_offset = ``sensor_to_bone``(R(phi) R^(c), R_root(c)). R_root(c) is the root's known
    orientation at the calibration pose (T-pose: R_z(heading)).

    The paper prints R^(t) R^(c)^-1 R(phi) R^(c) (with R_root(c) = R(phi) R^(c)). That equals
    this form when the pelvis has only yawed since calibration, or phi = 0; otherwise it
    applies the IMU-world rotation R^(t) R^(c)^-1 in the tracker world without turning it by
    phi (a 30 deg bow with phi = 90 deg comes out as a 30 deg sideways lean). This form is
    exact for any motion.
    """
    offset = sensor_to_bone(imu_to_tracker(phi, pelvis_q_c), root_q_c)
    return bone_orientation(pelvis_q, phi, offset)


def root_heading(root_q: Array, heading: str = DEFAULT_HEADING) -> Array:
    """Eq. 9: theta_y* = the yaw of R_root(t), by the ``heading`` definition (``HEADINGS``)."""
    if heading == "twist":
        return rot.twist_yaw(root_q)
    if heading == "forward":
        return rot.yaw(root_q)
    raise ValueError(f"heading: {heading!r} is not a heading definition "
                     f"(known: {', '.join(HEADINGS)})")


@dataclass
class Calibration:
    """Result of a calibration: bone(t) = R(phi) imu(t) offsets[k] for IMU k."""

    phi: float             # rad, eq. 7
    offsets: Array         # (6, 4) R_offset per IMU (SENSOR_SITES order)

    def bones(self, imu_q: Array) -> Array:
        """(..., 6, 4) calibrated bone orientations in the tracker world."""
        return bone_orientation(imu_q, self.phi, self.offsets)


def tpose_bones(heading: float | Array, num: int = NUM_IMUS) -> Array:
    """Bone orientations of the canonical T-pose facing ``heading``: R_z(heading) each."""
    q = rot.from_yaw(np.asarray(heading, dtype=np.float64))
    return np.broadcast_to(q[..., None, :], np.shape(q)[:-1] + (num, 4)).copy()


# N-pose: standing, arms hanging at the sides, palms in. The hand bones' T-pose axes (left
# +y, right -y) turn down to -z about x; every other sensor bone is as in the T-pose.
_NPOSE_ARM = {"left_wrist": rot.from_rotvec(np.array([-np.pi / 2, 0.0, 0.0])),
              "right_wrist": rot.from_rotvec(np.array([np.pi / 2, 0.0, 0.0]))}


def npose_bones(heading: float | Array) -> Array:
    """Bone orientations of the six sensor sites in an N-pose facing ``heading``."""
    bones = tpose_bones(heading)
    for site, q in _NPOSE_ARM.items():
        k = skeleton.SENSOR_SITES.index(site)
        bones[..., k, :] = rot.multiply(bones[..., k, :], q)
    return bones


def calibrate(imu_q: Array, tracker_q: Array, bone_q: Array,
              head_imu_in_tracker: Array, valid: Array | None = None) -> Calibration:
    """Calibrate from frames of a pose whose bone orientations are known.

    imu_q (N, 6, 4) raw IMU orientations (IMU world); tracker_q (N, 4); bone_q (N, 6, 4) or
    (6, 4) the bones' orientations in the tracker world at those frames (``tpose_bones``
    with the heading from the tracker for a T-pose); valid (N,) optional frame mask.
    phi by eq. 7 from the head IMU; R_offset per IMU by ``sensor_to_bone``, averaged.
    """
    imu_q = np.asarray(imu_q, dtype=np.float64)
    tracker_q = np.asarray(tracker_q, dtype=np.float64)
    bone_q = np.broadcast_to(bone_q, imu_q.shape)
    if valid is not None:
        imu_q, tracker_q, bone_q = imu_q[valid], tracker_q[valid], bone_q[valid]
    if imu_q.shape[0] == 0:
        raise ValueError("calibration needs at least one valid frame")
    phi = heading_offset(tracker_q, imu_q[:, HEAD], head_imu_in_tracker)
    offsets = mean_rotation(sensor_to_bone(imu_to_tracker(phi, imu_q), bone_q), axis=0)
    return Calibration(phi=phi, offsets=offsets)


# --------------------------------------------------------------------------------------
# eq. 10, 11: root position


def head_from_tracker(p_tracker: Array, q_tracker: Array, tracker_point: Array,
                      tracker_mounting: Array) -> Array:
    """World position of the Head joint from the tracker's pose and its rigid offset.

    The tracker frame is head * tracker_mounting and the tracked point sits at
    tracker_point in the head's frame, so head = p_tracker - R_head tracker_point.
    """
    head_q = rot.multiply(q_tracker, rot.conjugate(tracker_mounting))
    return np.asarray(p_tracker, dtype=np.float64) - rot.rotate(head_q, tracker_point)


def root_position(p_tracked: Array, theta: Array, p_body: Array) -> Array:
    """Eq. 10: p_root = p_tracker - R(theta_y*) p_head.

    p_tracked (..., 3) a point measured in the world (the tracker, or the Head joint from
    ``head_from_tracker``), p_body (..., 3) the same point in T(t) (the network's
    prediction), theta (...,) heading of T(t) (eq. 9).
    """
    return np.asarray(p_tracked, dtype=np.float64) - rot.rotate(rot.from_yaw(theta), p_body)


def smooth_root_step(p_prev: Array, p_now: Array, v_world: Array, dt: float,
                     alpha: float) -> Array:
    """Eq. 11, one frame: horizontal position blended with dead reckoning.

    p'(t) = p'(t-1) + alpha (p(t) - p'(t-1)) + (1 - alpha) v dt for x and y (the paper's
    x-z plane); z is eq. 10's value. p_prev is the previous smoothed output, p_now eq. 10's
    value, v_world (..., 2 or 3) the horizontal root velocity in the world in m/s (the paper
    writes v without dt; with m/s it is multiplied by the frame period).
    """
    out = np.array(p_now, dtype=np.float64, copy=True)
    v = np.asarray(v_world, dtype=np.float64)[..., :2]
    out[..., :2] = (p_prev[..., :2] + alpha * (p_now[..., :2] - p_prev[..., :2])
                    + (1.0 - alpha) * v * dt)
    return out


def smooth_root(p: Array, v_world: Array, dt: float, alpha: float) -> Array:
    """Eq. 11 over a whole take (T, 3), starting from the first eq. 10 value."""
    p = np.asarray(p, dtype=np.float64)
    out = np.empty_like(p)
    out[0] = p[0]
    for t in range(1, p.shape[0]):
        out[t] = smooth_root_step(out[t - 1], p[t], v_world[t], dt, alpha)
    return out


# --------------------------------------------------------------------------------------
# from sensor streams to (inputs, targets)


def stream_calibration(streams, calibration_s: float = 1.0) -> Calibration:
    """The calibration the pipeline uses for synthesized streams.

    phi by eq. 7 over the first ``calibration_s`` seconds (valid tracker and head IMU frames;
    eq. 7 needs no special pose), R_offset = nominal mounting^-1 (the sensors sit as the
    configuration says; the drawn mounting error is the residual a real T-pose calibration
    leaves, so it stays in the data).
    """
    n = max(1, int(round(calibration_s * streams.rate_hz)))
    sel = slice(0, min(n, streams.num_frames))
    valid = streams.tracker_valid[sel] & streams.imu_valid[sel, HEAD]
    if not np.any(valid):
        valid = np.ones_like(valid)
    phi = heading_offset(streams.tracker_orientation[sel][valid],
                         streams.orientation[sel, HEAD][valid], streams.head_imu_in_tracker)
    return Calibration(phi=phi, offsets=rot.conjugate(streams.mounting))


def body_frame_features(streams, calibration: Calibration | None = None,
                        calibration_s: float = 1.0,
                        heading: str = DEFAULT_HEADING) -> tuple[Array, Targets]:
    """(inputs (T, 43), targets) for synthesized ``SensorStreams``.

    calibration: None runs ``stream_calibration`` over the first ``calibration_s`` seconds
    (pass ``settings.calibration_s``).

    Inputs live in T(t) built from what a live system has: the heading of the calibrated
    pelvis IMU (eq. 8-9). Targets live in T(t) of the recorded root. The
    difference between the two is the rig's heading error, which the model must live with.
    """
    calib = calibration or stream_calibration(streams, calibration_s)
    bones = calib.bones(streams.orientation)                         # (T, 6, 4) tracker world
    acc = imu_to_tracker(calib.phi, streams.free_acc, kind="vector")  # (T, 6, 3)
    yaw_in = root_heading(bones[:, PELVIS], heading)
    inputs = frame_inputs(streams.tracker_position[:, 2], bones, acc, yaw_in)
    truth = streams.truth
    targets = frame_targets(truth.positions, truth.rotations, 1.0 / streams.rate_hz, heading)
    return inputs, targets
