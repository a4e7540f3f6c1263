"""Feed synthesized ``SensorStreams`` through an ``Estimator`` exactly as a live node would.

``run_take(estimator, streams)`` pushes every sample that arrived (IMUs and tracker
interleaved, in stamp order; lost samples are never sent: ``samples.from_streams``, the
table every replay pushes through ``samples.run``), collects the outputs and returns them
with the ground truth at the same frames, for ``evaluation.metrics``.

Calibration: ``"first"`` (default) calibrates on the take's own sensor data (its first
``calibration.duration_s``, or all of it when shorter: the frames training's
``bodyframe.stream_calibration`` uses), then replays the take from its start on a new
timeline with that calibration kept, as a live session calibrates before the motion;
every frame from the first gets a pose (the first windows reach before the start and are
edge-padded: ``Predictions.padded``). Many clips are short (HDM05: 0.6-2.5 s), so
calibrating inside the take would leave little or nothing to evaluate. ``"live"`` feeds the
take once to an uncalibrated estimator, which calibrates on its first second like a
session that starts with the recording: waiting -> calibrating -> tracking.

Stamps: ``"true"`` (default) stamps each sample with the time it really describes
(``streams.imu_times`` / ``tracker_times``, which carry the clock offsets and jitter), so
the estimator's resampling onto the model clock does the work; ``"nominal"`` stamps sample
i with ``streams.times[i]``, which reproduces the training inputs
(``bodyframe.body_frame_features``) sample for sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import bodyframe as bf
from .. import posture
from .. import rotations as rot
from .estimator import Estimator, PoseEstimate
from .samples import from_streams, run, sample_events  # noqa: F401 - sample_events: API


@dataclass
class Predictions:
    """Outputs with a pose, frame by frame (``frames`` index the take's model frames)."""

    take_id: str
    rate_hz: float
    frames: np.ndarray             # (N,) int
    states: np.ndarray             # (N,) State values (TRACKING or DEGRADED)
    positions: np.ndarray          # (N, 21, 3) tracking frame
    orientations: np.ndarray       # (N, 21, 4)
    body_positions: np.ndarray     # (N, 21, 3) T(t) of the estimated root
    body_orientations: np.ndarray  # (N, 21, 4)
    root_position: np.ndarray      # (N, 3)
    root_velocity: np.ndarray      # (N, 3)
    latency_ms: np.ndarray         # (N,)
    padded: np.ndarray             # (N,) bool: the window reached before the first frame
    trace: list[tuple[int, int, str]] = field(default_factory=list)  # every output

    @property
    def num_frames(self) -> int:
        return int(self.frames.shape[0])


@dataclass
class Truth:
    """Ground truth at the predicted frames (aligned with ``Predictions``)."""

    take_id: str
    source: str
    subject: str
    rate_hz: float
    frames: np.ndarray             # (N,)
    positions: np.ndarray          # (N, 21, 3) tracking frame
    orientations: np.ndarray       # (N, 21, 4)
    body_positions: np.ndarray     # (N, 21, 3) T(t) of the recorded root
    body_orientations: np.ndarray  # (N, 21, 4)
    root_position: np.ndarray      # (N, 3)
    posture_height: np.ndarray     # (T,) every frame of the take (for standing height)


def check_streams(estimator: Estimator, streams) -> None:
    """ValueError when the streams come from another rig than the estimator's settings."""
    s = estimator.settings
    problems = []
    if abs(streams.rate_hz - s.rate_hz) > 1e-9:
        problems.append(f"streams at {streams.rate_hz:g} Hz, estimator at {s.rate_hz:g} Hz")
    ang = np.degrees(rot.angle_between(streams.mounting, s.mountings))
    for name, a in zip(streams.sites, ang, strict=True):
        if a > 1e-3:
            problems.append(f"{name} mounting differs by {a:.2f} deg")
    if not np.allclose(streams.tracker_point, s.tracker.point, atol=1e-6):
        problems.append(f"tracker point {streams.tracker_point.tolist()} vs "
                        f"{s.tracker.offset_m}")
    if np.degrees(rot.angle_between(streams.tracker_mounting, s.tracker.mounting)) > 1e-3:
        problems.append("tracker mounting differs")
    if abs(streams.gravity - s.inputs.gravity_mps2) > 1e-9:
        problems.append(f"gravity {streams.gravity} vs {s.inputs.gravity_mps2}")
    if problems:
        raise ValueError(f"{streams.take_id}: the estimator's rig does not match the "
                         "synthesized one: " + "; ".join(problems))


def run_take(estimator: Estimator, streams, stamps: str = "true", calibrate: str = "first"
             ) -> tuple[Predictions, Truth]:
    """Every sample of ``streams`` through ``estimator``; (predictions, truth) at its poses.

    calibrate: ``"first"`` or ``"live"`` (module doc, ``samples.run``). An estimator that
    is already calibrated is used as it is.
    """
    if calibrate not in ("first", "live"):
        raise ValueError(f"calibrate must be 'first' or 'live', got {calibrate!r}")
    check_streams(estimator, streams)
    table = from_streams(streams, stamps, estimator.settings.inputs.acceleration)
    return collect(estimator, streams, run(estimator, table, calibrate,
                                           "calibrated before the take"))


def collect(estimator: Estimator, streams, outputs: list[PoseEstimate]
            ) -> tuple[Predictions, Truth]:
    """Stack outputs with poses and the matching ground truth."""
    t0 = float(streams.times[0])
    rate = streams.rate_hz
    trace = [(int(round((o.stamp - t0) * rate)), int(o.state), o.reason) for o in outputs]
    poses = [o for o in outputs if o.has_pose]
    idx = np.array([int(round((o.stamp - t0) * rate)) for o in poses], dtype=np.int64)
    ok = (idx >= 0) & (idx < streams.num_frames)
    poses = [p for p, keep in zip(poses, ok, strict=True) if keep]
    idx = idx[ok]
    nj = len(poses[0].joint_names) if poses else 21

    def stack(name, shape):
        if not poses:
            return np.zeros((0,) + shape)
        return np.stack([getattr(p, name) for p in poses])

    pred = Predictions(
        take_id=streams.take_id, rate_hz=rate, frames=idx,
        states=np.array([int(p.state) for p in poses], dtype=np.int64),
        positions=stack("positions", (nj, 3)), orientations=stack("orientations", (nj, 4)),
        body_positions=stack("body_positions", (nj, 3)),
        body_orientations=stack("body_orientations", (nj, 4)),
        root_position=stack("root_position", (3,)), root_velocity=stack("root_velocity", (3,)),
        latency_ms=np.array([p.latency_ms for p in poses]),
        padded=np.array([p.padded for p in poses], dtype=bool), trace=trace)
    truth_take = streams.truth
    targets = bf.frame_targets(truth_take.positions, truth_take.rotations, 1.0 / rate,
                               estimator.heading)      # the body frame the model predicts in
    truth = Truth(
        take_id=truth_take.take_id, source=truth_take.source, subject=truth_take.subject,
        rate_hz=rate, frames=idx, positions=truth_take.positions[idx],
        orientations=truth_take.rotations[idx], body_positions=targets.positions[idx],
        body_orientations=targets.rotations[idx], root_position=targets.root_position[idx],
        posture_height=posture.posture_height(truth_take.positions))
    return pred, truth

