"""The streaming estimator: stamped sensor samples in, stamped body poses out (no ROS).

One ``Estimator`` serves offline evaluation (``runtime.replay.run_take``), the ROS node and
the benchmarks, so what is measured is what runs live. It composes the parts that stand
alone: ``model_session`` (the ONNX model and its checks), ``calibration`` (eq. 7-8 and its
saved form), ``root_filter`` (eq. 10-11), ``inputs`` (sample checks, gravity) and
``estimates`` (what it outputs). Over 500 lines because what is left is one state
machine (timeline, model clock, calibration steps, outputs) over shared per-frame state.

Data flow per body:

1. ``push_imu`` / ``push_tracker``: each sample is checked (finite, unit quaternion within
   ``inputs.unit_tolerance``, acceleration in range, stamp in order or still usable) and
   counted per sensor; bad data is rejected and counted, never raised. Specific force
   (REP-145) becomes free acceleration here, the one place: a_free = R f + g.
2. Model clock: frames k at t_k = k / rate_hz on the stamps' own time base. Frame k is
   computed once every sensor has a sample at or after t_k, or ``timeouts.max_wait_s``
   after the newest stamp passed t_k (a late or silent sensor is then held at its newest
   sample, and its age counted). An input behind in stamps but still arriving (a busy
   executor delivering its backlog) is waited for, up to ``timeouts.lost_s``. Values at
   t_k: linear for vectors, slerp for orientations (``resample.SampleStream``).
3. Calibration (eq. 7-8, ``bodyframe``) over the first ``calibration.duration_s`` of frames
   with every input fresh, started by itself once all inputs delivered, again on
   ``request_calibration()``; a failed calibration (user moved, a sensor missing, head IMU
   and tracker disagreeing) is reported and retried.
4. Features per frame (``bodyframe.frame_inputs``, exactly as ``body_frame_features`` makes
   training inputs), the window of ``window_offsets`` around frame t, ONNX Runtime.
   The pose of frame t is output when frame t + max(offset) is in (the lookahead).
5. Output filter (``output_filter``, One Euro) on the body-frame pose, then one rigid
   skeleton (``rigid_body``) through the user's bones (``bones``).
6. Global root: heading from the calibrated pelvis IMU (eq. 8-9), root from the tracker and
   the predicted head (eq. 10), smoothed with the predicted velocity (eq. 11); while the
   tracker is stale the root is dead-reckoned from the velocity (state degraded).

API: ``Estimator(settings, model=None)``; ``push_imu(site, stamp, q_wxyz, acc)`` and
``push_tracker(stamp, position, q_wxyz)`` (True if accepted); ``tick(now)`` when inputs may
be silent; ``pop()`` -> ``PoseEstimate`` list; ``skip_poses`` (a caller that is behind sheds
the poses of the frames that complete while it is set, counted in ``poses_skipped``);
``sensors()`` -> per-input ``SensorHealth``;
``calibration`` (latest ``CalibrationReport``), ``request_calibration()``,
``calibrate_now()``, ``reset_heading()`` (eq. 7 only), ``calibration_state()`` /
``load_calibration_state()`` (saved per user), ``resync()`` (new timeline, calibration
kept), ``reset()``.

States (``State``, the BodyPose message's constants): WAITING (an input never delivered),
CALIBRATING, TRACKING, DEGRADED (pose given, some input stale: the reason names it), LOST
(an IMU silent for ``timeouts.lost_s``: no pose). Stamps jumping by more than
``timeouts.clock_jump_s`` on every active input (a restarted bag, a reset clock) restart the
timeline, keeping the calibration; a single sensor whose clock jumped is rejected and
counted until it is back on the shared clock.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import body_model, body_proportions, bone_lengths, skeleton
from .. import bodyframe as bf
from .. import rotations as rot
from . import calibration as cal
from .calibration import CalibrationReport
from .estimates import PoseEstimate, SensorHealth, State
from .inputs import free_acceleration, parse_sample
from .model_session import (  # noqa: F401 - re-exported: the estimator's model API
    MODEL_INPUT,
    MODEL_OUTPUTS,
    MODEL_STANDING,
    ModelMismatchError,
    ModelSession,
    check_model,
    nearest_rotation,
    open_session,
    read_model_metadata,
)
from .output_filter import PoseFilter
from .resample import SampleStream, interpolate
from .rigid_body import fit_joints, rigid_pose
from .root_filter import RootFilter
from .settings import EstimatorSettings, load_estimator_settings

HEAD_JOINT = skeleton.JOINT_INDEX["Head"]
TRACKER = len(skeleton.SENSOR_SITES)          # index of the tracker stream


@dataclass
class _Frame:
    imu_q: np.ndarray          # (6, 4) IMU world
    acc: np.ndarray            # (6, 3) free acceleration, IMU world
    tracker: np.ndarray        # (7,) position + orientation, tracker world
    ages: np.ndarray           # (7,) s
    features: np.ndarray | None = None   # (43,) once calibrated
    yaw: float = 0.0           # heading of T(t) from the calibrated pelvis IMU


class Estimator:
    """Streaming full-body estimator for one person: six IMUs and a head tracker.

    settings: ``EstimatorSettings``, a path to an estimator YAML file, or None for
    ``config/estimator.yaml``. model: overrides the settings' model path. Raises
    ``ModelMismatchError`` (a ValueError) for a model that does not fit the settings and
    ``FileNotFoundError`` for a missing model; after construction nothing raises on data.
    bones: the user's (21, 3) bones, overriding ``skeleton.bones_file``; with neither, as
    ``skeleton.bones`` says: measured at calibration, or the default skeleton scaled to the
    calibrated standing height (the ``bones`` property); ``skeleton.bone_lengths`` set
    onto either.
    """

    def __init__(self, settings: EstimatorSettings | str | Path | None = None,
                 model: str | Path | None = None, bones: np.ndarray | None = None):
        if settings is None or isinstance(settings, (str, Path)):
            settings = load_estimator_settings(settings)
        self.settings = settings
        self._model = ModelSession(model if model is not None else settings.model_path(),
                                   settings)
        self.model_path = self._model.path
        self.model_info = self._model.info
        self.heading = self._model.heading      # eq. 9's definition of its body frames
        bones_file = settings.bones_path()
        if bones is None and bones_file is not None:
            bones = body_model.load_bone_offsets(bones_file)
        self._given_bones = None if bones is None else body_model.checked_offsets(bones)
        # skeleton.bone_lengths, set onto whichever bones the user has
        self._lengths = bone_lengths.checked(settings.skeleton.bone_lengths)
        self._lengthened: tuple[np.ndarray, np.ndarray] | None = None   # (base, result)
        if self._lengths and self._given_bones is not None:
            try:
                self._given_bones = bone_lengths.with_lengths(self._given_bones, self._lengths)
            except ValueError as e:
                raise ValueError(f"bones ({bones_file or 'given'}): {e}") from None
        # A model with a body input reads the given bones' proportions; without them the
        # default skeleton's, as it was trained to (body_proportions).
        if self._given_bones is not None:
            try:
                self._model.set_body(body_proportions.descriptor(self._given_bones))
            except ValueError as e:
                raise ValueError(f"bones ({bones_file or 'given'}): {e}") from None
        self._scaled: tuple[float, np.ndarray] | None = None   # (standing, bones) cache
        self._network_bones: np.ndarray | None = None          # measured at calibration

        s = settings
        self.rate_hz = s.rate_hz
        self.dt = 1.0 / s.rate_hz
        self.offsets = np.asarray(s.window_offsets, dtype=np.int64)
        self.lookahead = max(0, int(self.offsets.max()))
        self.lookahead_s = self.lookahead * self.dt
        self._past = min(0, int(self.offsets.min()))
        self._head_imu_in_tracker = s.head_imu_in_tracker
        self._tracker_point = s.tracker.point
        self._tracker_mounting = s.tracker.mounting
        self._gravity = s.inputs.gravity_mps2
        self._site_index = {name: k for k, name in enumerate(skeleton.SENSOR_SITES)}
        self._streams = [SampleStream(name, s.sites[name].topic)
                         for name in skeleton.SENSOR_SITES]
        self._streams.append(SampleStream("head_tracker", s.tracker.topic))
        self._calib_needed = max(1, int(round(s.calibration.duration_s * s.rate_hz)))
        self.unknown_sites: Counter = Counter()
        self.timeline_resets = 0
        self.frames_skipped = 0
        self.outputs_dropped = 0
        # Set by a caller that is behind (a node whose queue holds samples older than it
        # wants poses to be): frames still resolve (inputs, calibration, states) but no
        # pose is computed or output, so it catches up instead of queueing stale work.
        self.skip_poses = False
        self.poses_skipped = 0
        self._outputs: deque[PoseEstimate] = deque()
        self._max_outputs = 4096
        self.keep_inputs = False        # attach each model input window to its output
        # (window, standing height) -> the window the network gets: a diagnosis
        # (runtime/input_blanking.py, `eval --blank`); None for the inputs as they are.
        self.input_transform: Callable[[np.ndarray, float], np.ndarray] | None = None
        self._calib: bf.Calibration | None = None
        self._standing = math.nan
        self.calibration: CalibrationReport | None = None   # the latest attempt
        # The timeline (cleared by a clock jump or reset()):
        self._now: float | None = None            # newest accepted stamp
        self._next_frame: int | None = None       # next model frame to compute
        self._clock_start = 0                     # first model frame of this timeline
        self._resolved_t: float | None = None     # time of the newest computed frame
        self._frames: dict[int, _Frame] = {}
        self._status: dict[int, tuple[State, str]] = {}
        self._first_frame: int | None = None      # first frame with every input seen
        self._calib_frames: list[_Frame] = []
        self._calib_note = ""
        self._root = RootFilter(self.dt, s.smoothing_alpha)
        self._smooth = PoseFilter(s.output_filter, self.dt)
        # skeleton.measured: the bones that take their IMU's orientation, and where it is
        # in a frame's features.
        self._measured_bones = [skeleton.JOINT_INDEX[skeleton.SITE_BONES[m]]
                                for m in s.skeleton.measured]
        self._measured_columns = np.array(
            [[bf.INPUT_NAMES.index(f"{m}.q{c}") for c in "wxyz"] for m in s.skeleton.measured],
            dtype=np.int64).reshape(-1, 4)
        self._kept = frozenset(self._measured_bones)
        self._fit_joints = fit_joints(s.skeleton.fit)
        self._jump_size = 0.0
        self._timeline_note = ""
        self._state = State.WAITING
        self._reason = ""
        self._reset_timeline("")

    # -- public API ----------------------------------------------------------------------

    @property
    def bones(self) -> np.ndarray:
        """The user's bones (21, 3) every pose is FK through (the published URDF's): the
        given ones; else (``skeleton.bones``) the network's reading of this body at
        calibration, or the default skeleton scaled to the calibrated standing height
        (that too until calibrated, or for an implausible height); with
        ``skeleton.bone_lengths`` set onto them."""
        if self._given_bones is not None:
            return self._given_bones            # skeleton.bone_lengths already on them
        base = self._network_bones if self._network_bones is not None else self._scaled_bones()
        if not self._lengths:
            return base
        if self._lengthened is None or self._lengthened[0] is not base:
            try:
                self._lengthened = (base, bone_lengths.with_lengths(base, self._lengths))
            except ValueError:
                self._lengthened = (base, base)     # a degenerate reading: as it is
        return self._lengthened[1]

    def _scaled_bones(self) -> np.ndarray:
        h = self._standing
        if self._scaled is None or self._scaled[0] != h:
            try:
                b = body_model.scaled_offsets(h)
            except ValueError:
                b = body_model.DEFAULT_BONE_OFFSETS
            self._scaled = (h, b)
        return self._scaled[1]

    @property
    def calibrated(self) -> bool:
        return self._calib is not None

    @property
    def calibration_frames(self) -> int:
        """Model frames a calibration uses (``calibration.duration_s`` at the model rate)."""
        return self._calib_needed

    @property
    def state(self) -> State:
        """State of the newest output (WAITING before any)."""
        return self._state

    @property
    def reason(self) -> str:
        return self._reason

    def push_imu(self, site: str, stamp: float, orientation_wxyz, acceleration,
                 kind: str | None = None) -> bool:
        """One IMU sample; True if accepted. Never raises on bad data (it is counted).

        orientation_wxyz: the sensor's orientation in its world (w, x, y, z), unit.
        acceleration: m/s^2, ``kind`` (default ``inputs.acceleration``): ``specific_force``
        (REP-145: sensor frame, gravity included) or ``free`` (IMU world, gravity removed).
        """
        t0 = time.perf_counter()
        k = self._site_index.get(site)
        if k is None:
            self.unknown_sites[str(site)] += 1
            return False
        s = self._streams[k]
        s.counters.received += 1
        kind = kind or self.settings.inputs.acceleration
        sample = self._parse(s, stamp, orientation_wxyz, acceleration)
        if sample is None:
            return False
        stamp, q, a = sample
        a_max = self.settings.inputs.max_acceleration_mps2
        if math.hypot(*a) > a_max:
            return s.reject("out_of_range")
        if kind not in ("specific_force", "free"):
            return s.reject("bad_kind")
        value = np.array(a + q + [1.0 if kind == "specific_force" else 0.0])
        return self._accept(k, stamp, value, t0)

    def _parse(self, s, stamp, orientation_wxyz, vector):
        """(stamp, unit quaternion, 3-vector) of one sample, or None after counting why
        it was rejected (``inputs.parse_sample``)."""
        sample = parse_sample(stamp, orientation_wxyz, vector,
                              self.settings.inputs.unit_tolerance)
        if isinstance(sample, str):
            s.reject(sample)
            return None
        return sample

    def push_tracker(self, stamp: float, position, orientation_wxyz) -> bool:
        """One head tracker pose (tracker world, z up); True if accepted. Never raises."""
        t0 = time.perf_counter()
        s = self._streams[TRACKER]
        s.counters.received += 1
        sample = self._parse(s, stamp, orientation_wxyz, position)
        if sample is None:
            return False
        stamp, q, p = sample
        return self._accept(TRACKER, stamp, np.array(p + q + [0.0]), t0)

    def tick(self, now: float) -> None:
        """Tell the estimator the time (stamps' clock) when inputs may be silent.

        Frames older than now - max_wait_s are then computed with what is there, so silent
        sensors turn degraded and lost even when nothing arrives at all.
        """
        t0 = time.perf_counter()
        try:
            now = float(now)
        except (TypeError, ValueError):
            return
        if not math.isfinite(now) or self._now is None or now <= self._now:
            return
        self._now = now
        self._advance(t0)

    def pop(self) -> list[PoseEstimate]:
        """Every output since the last call, oldest first."""
        out = list(self._outputs)
        self._outputs.clear()
        return out

    def request_calibration(self) -> None:
        """Calibrate again from the next frames (poses pause until it succeeds)."""
        self._calib = None
        self._calib_frames.clear()
        self._calib_note = "calibration requested"

    def calibrate_now(self) -> CalibrationReport | None:
        """Finish the running calibration with the frames collected so far (at least one).

        For inputs shorter than ``calibration.duration_s`` (short recordings); None if no
        frame has been collected.
        """
        if self._calib is not None or not self._calib_frames:
            return None
        k = self._next_frame - 1 if self._next_frame is not None else 0
        frames = list(self._calib_frames)
        report, calib = self._calibrate(frames, k)
        self._calib_frames.clear()
        self.calibration = report
        if calib is not None:
            self._calib, self._standing, self._calib_note = calib, report.standing_height_m, ""
            self._measure_bones(frames)
            for f in self._frames.values():
                f.features = None
        return report

    def reset_heading(self, seconds: float = 0.5) -> tuple[bool, str]:
        """Realign yaw only (eq. 7 again) from the newest ``seconds`` of frames, keeping the
        sensor offsets: for heading drift of the IMUs, without a calibration pose.

        (ok, message); fails when not calibrated or no recent frame has a fresh tracker.
        """
        if self._calib is None:
            return False, "not calibrated yet: run a calibration first"
        fresh_s = self.settings.timeouts.degraded_s
        newest = max(self._frames) if self._frames else None
        if newest is None:
            return False, "no recent frames: are the sensors streaming?"
        first = newest - max(1, int(round(seconds * self.rate_hz))) + 1
        frames = [f for k, f in sorted(self._frames.items())
                  if k >= first and float(f.ages.max()) <= fresh_s]
        if not frames:
            return False, "no recent frame with every input fresh"
        trk_q = np.stack([f.tracker[3:7] for f in frames])
        head_q = np.stack([f.imu_q[bf.HEAD] for f in frames])
        self._calib, change = cal.realign_heading(self._calib, trk_q, head_q,
                                                  self._head_imu_in_tracker)
        for f in self._frames.values():
            f.features = None
        self._root.reset()              # the heading moved: eq. 11 starts again
        return True, f"heading realigned by {change:+.2f} deg from {len(frames)} frames"

    def calibration_state(self) -> dict | None:
        """The calibration as plain data (for saving per user), None if not calibrated."""
        if self._calib is None:
            return None
        rep = self.calibration
        return cal.calibration_state(
            self._calib, self._standing,
            rep.pose if rep is not None else self.settings.calibration.pose,
            rep.quality if rep is not None else math.nan, self.model_path.name,
            self._network_bones)

    def load_calibration_state(self, state: dict) -> None:
        """Use a calibration saved by ``calibration_state``; ValueError naming the bad key."""
        calib, standing = cal.calibration_from_state(state)
        bones = cal.bones_from_state(state)
        self._calib, self._standing, self._network_bones = calib, standing, bones
        self._calib_frames.clear()
        self._calib_note = ""
        for f in self._frames.values():
            f.features = None

    def resync(self, note: str = "") -> None:
        """Start a new timeline (a replayed recording, a new clock), keeping the calibration."""
        for s in self._streams:
            s.clear()
        self._reset_timeline(note)

    def reset(self) -> None:
        """Forget everything but the counters: back to waiting, calibration to be redone."""
        self._calib = None
        self._network_bones = None
        self.calibration = None
        for s in self._streams:
            s.clear()
        self._reset_timeline("")

    def sensors(self) -> list[SensorHealth]:
        """Per-input health and counters: six IMUs then the head tracker."""
        out = []
        for s in self._streams:
            c = s.counters
            newest = s.newest
            out.append(SensorHealth(
                name=s.name, topic=s.topic, received=c.received, accepted=c.accepted,
                rejected=c.rejected_total, rejected_by_reason=dict(c.rejected),
                reordered=c.reordered, clock_jumps=c.clock_jumps,
                newest_stamp=math.nan if newest is None else newest,
                age_s=s.age(self._now), rate_hz=s.rate_hz()))
        return out

    # -- input ---------------------------------------------------------------------------

    def _accept(self, k: int, stamp: float, value: np.ndarray, t0: float) -> bool:
        s = self._streams[k]
        jump = self.settings.timeouts.clock_jump_s
        newest, now = s.newest, self._now
        back = newest is not None and stamp < newest - jump
        ahead = now is not None and stamp > now + jump
        if back or ahead:
            if not s.jumped:
                s.jumped = True
                s.counters.clock_jumps += 1
                s.pending.clear()
                ref = newest if back else now
                self._jump_size = stamp - (ref if ref is not None else stamp)
            s.pending.append((stamp, value))
            if len(s.pending) > 256:
                del s.pending[:128]
            s.reject("clock_jump")
            self._maybe_restart_timeline(t0)
            return False
        if s.jumped:               # back on the shared clock: the jump was a glitch
            s.jumped = False
            s.pending.clear()
        if not s.insert(stamp, value, self._resolved_t):
            return False
        if self._now is None or stamp > self._now:
            self._now = stamp
        self._arrived[k] = self._now
        if self._next_frame is None:
            self._next_frame = int(math.floor(stamp * self.rate_hz + 1e-9))
            self._clock_start = self._next_frame
        self._advance(t0)
        return True

    def _maybe_restart_timeline(self, t0: float) -> None:
        """Restart the timeline once every active input has jumped the same way."""
        lost = self.settings.timeouts.lost_s
        active = [s for s in self._streams
                  if s.jumped or (s.newest is not None and self._now is not None
                                  and self._now - s.newest <= lost)]
        if not active or not all(s.jumped for s in active):
            return
        pending = sorted((stamp, i, k, v) for k, s in enumerate(self._streams)
                         for i, (stamp, v) in enumerate(s.pending))
        for s in self._streams:
            s.clear()
        self.timeline_resets += 1
        self._reset_timeline(f"clock jumped {self._jump_size:+.2f} s: resynchronising")
        for stamp, _, k, v in pending:
            self._accept(k, stamp, v, t0)

    def _reset_timeline(self, note: str) -> None:
        self._now = None
        self._next_frame = None
        self._clock_start = 0
        self._resolved_t = None
        self._frames = {}
        self._status = {}
        self._first_frame = None
        self._calib_frames = []
        self._calib_note = note
        self._root.reset()
        self._jump_size = 0.0
        self._timeline_note = note
        self._state = State.WAITING
        self._reason = note or "no input yet"
        # Per input, the clock (self._now) when its newest accepted sample arrived.
        self._arrived: list[float] = [-math.inf] * len(self._streams)

    # -- model clock ---------------------------------------------------------------------

    def _advance(self, t0: float) -> None:
        """Compute every model frame whose inputs are complete (or waited for long enough).

        Frame t waits for an input behind t while it is not yet stale (``degraded_s``) and
        ``max_wait_s`` has not passed since the newest stamp passed t; and also, up to
        ``lost_s``, for one that is behind in stamps but still arriving: it delivered a
        sample less than ``max_wait_s`` (or ``degraded_s``, if less) ago on this clock (a
        backlog handed over round robin by an executor: samples queued, none late at the
        sensor). An input that stops arriving is no longer waited for after that: degraded,
        then lost, as before. With samples pushed in stamp order an input arrives at its
        own stamp, so this never holds a frame that stamps alone would not.
        """
        to = self.settings.timeouts
        span_s = (self.lookahead - self._past + 2) * self.dt
        arriving_s = min(to.max_wait_s, to.degraded_s)
        while self._next_frame is not None and self._now is not None:
            k = self._next_frame
            t = k * self.dt
            now = self._now
            if now < t:
                return
            if now - t > to.lost_s + span_s:            # a long silence: skip ahead
                new = int(math.floor((now - to.lost_s) * self.rate_hz))
                self.frames_skipped += new - k
                self._frames.clear()
                self._status.clear()
                self._first_frame = None
                self._root.reset()
                self._next_frame = k = new
                t = k * self.dt
            waited = now - t >= to.max_wait_s
            hold = now - t < to.lost_s                # how long an arriving input may hold t
            for i, s in enumerate(self._streams):
                newest = s.newest
                if newest is None:
                    if not waited and not s.jumped:
                        return              # never heard of: wait (start-up)
                elif newest < t:
                    if not waited and newest >= t - to.degraded_s:
                        return              # late but not yet stale: wait for it
                    if (hold and newest >= t - to.lost_s
                            and now - self._arrived[i] < arriving_s):
                        return              # behind in stamps but still arriving: wait
            self._resolve(k, t0)
            self._next_frame = k + 1
            self._resolved_t = t
            t_next = (k + 1) * self.dt
            for s in self._streams:
                s.prune(t_next)

    def _resolve(self, k: int, t0: float) -> None:
        t = k * self.dt
        to = self.settings.timeouts
        brackets = [s.bracket(t, to.degraded_s) for s in self._streams]
        missing = [self._streams[i].topic for i, b in enumerate(brackets)
                   if b is None or not b.seen]
        if missing:
            note = f"{self._timeline_note}; " if self._timeline_note else ""
            self._status[k] = (State.WAITING, note + "waiting for " + ", ".join(missing))
        else:
            full = [b for b in brackets if b is not None]
            vals = interpolate(self._free_acceleration(full))         # (7, 8)
            frame = _Frame(imu_q=vals[:TRACKER, 3:7], acc=vals[:TRACKER, :3],
                           tracker=vals[TRACKER, :7],
                           ages=np.array([b.age for b in brackets if b is not None]))
            self._frames[k] = frame
            if self._first_frame is None:
                self._first_frame = k
                self._timeline_note = ""
            if self._calib is None:
                self._status[k] = self._calibration_step(k, frame)
            else:
                self._status[k] = (State.TRACKING, "")
        self._emit(k, t0)
        keep = k - self.lookahead + self._past
        for old in [f for f in self._frames if f < keep]:
            del self._frames[old]
        for old in [f for f in self._status if f < k - self.lookahead]:
            del self._status[old]

    def _free_acceleration(self, brackets: list) -> list:
        """Brackets with specific-force samples turned into free acceleration (one call)."""
        flagged = [(i, side) for i, br in enumerate(brackets) for side in ("a", "b")
                   if getattr(br, side)[7] > 0.5]
        if not flagged:
            return brackets
        rows = np.stack([getattr(brackets[i], side) for i, side in flagged])
        free = free_acceleration(rows[:, 3:7], rows[:, :3], self._gravity)
        out = [dataclasses.replace(br) for br in brackets]
        for (i, side), acc in zip(flagged, free, strict=True):
            v = getattr(out[i], side).copy()
            v[:3] = acc
            v[7] = 0.0
            setattr(out[i], side, v)
        return out

    # -- calibration ---------------------------------------------------------------------

    def _calibration_step(self, k: int, frame: _Frame) -> tuple[State, str]:
        c = self.settings.calibration
        stale = [self._streams[i].topic for i in range(len(self._streams))
                 if frame.ages[i] > self.settings.timeouts.degraded_s]
        if stale:
            n = len(self._calib_frames)
            self._calib_frames.clear()
            reason = "sensor missing: " + ", ".join(stale)
            if n:
                self.calibration = CalibrationReport(ok=False, pose=c.pose, frame=k, frames=n,
                                                     reason=reason)
            self._calib_note = f"calibration restarted ({reason})"
            return State.CALIBRATING, self._calib_note
        self._calib_frames.append(frame)
        n = len(self._calib_frames)
        if n < self._calib_needed:
            note = f"calibrating {n}/{self._calib_needed} frames"
            if self._calib_note:
                note += f" ({self._calib_note})"
            return State.CALIBRATING, note
        frames = list(self._calib_frames)
        report, calib = self._calibrate(frames, k)
        self._calib_frames.clear()
        self.calibration = report
        if calib is None:
            self._calib_note = f"calibration failed: {report.reason}; retrying"
            return State.CALIBRATING, self._calib_note
        self._calib = calib
        self._standing = report.standing_height_m
        self._calib_note = ""
        self._measure_bones(frames)
        for f in self._frames.values():
            f.features = None
        return State.CALIBRATING, f"calibrated (quality {report.quality:.2f})"

    def _calibrate(self, frames: list[_Frame], k: int
                   ) -> tuple[CalibrationReport, bf.Calibration | None]:
        return cal.calibrate(np.stack([f.imu_q for f in frames]),
                             np.stack([f.tracker for f in frames]), self.settings, k)

    def _measure_bones(self, frames: list[_Frame]) -> None:
        """``skeleton.bones: network``: the median bone vectors of the network's poses over
        the calibration frames (up to 10 windows inside them), so the rigid skeleton
        has the proportions the network reads from this body (docs/results.md)."""
        self._network_bones = None
        if self.settings.skeleton.bones != "network" or self._given_bones is not None:
            return
        self._compute_features(frames)
        x = np.stack([f.features for f in frames if f.features is not None])
        n = len(x)
        inside = range(-self._past, n - self.lookahead)    # windows within the frames
        picks = inside if len(inside) else range(n)
        pos, rots = [], []
        for i in picks[::max(1, len(picks) // 10)]:
            try:
                p, _, m = self._run_model(x[np.clip(i + self.offsets, 0, n - 1)])
            except Exception:  # noqa: BLE001 - a failing model is reported by _pose
                return
            if np.isfinite(p).all() and np.isfinite(m).all():
                pos.append(p)
                rots.append(rot.from_matrix(nearest_rotation(m)))
        if pos:
            self._network_bones = body_model.bone_offsets_from_positions(np.stack(pos),
                                                                         np.stack(rots))

    # -- inference and the global root ---------------------------------------------------

    def _compute_features(self, frames: list[_Frame]) -> None:
        """Eq. 1-3 inputs of frames (batched), as ``bodyframe.body_frame_features`` does."""
        calib = self._calib
        assert calib is not None
        bones = calib.bones(np.stack([f.imu_q for f in frames]))           # tracker world
        acc = bf.imu_to_tracker(calib.phi, np.stack([f.acc for f in frames]), kind="vector")
        yaw = bf.root_heading(bones[:, bf.PELVIS], self._model.heading)     # eq. 8-9
        head_height = np.array([f.tracker[2] for f in frames])
        x = bf.frame_inputs(head_height, bones, acc, yaw)
        for f, xi, yi in zip(frames, x, yaw, strict=True):
            f.features, f.yaw = xi, float(yi)

    def _run_model(self, window: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.input_transform is not None:
            window = self.input_transform(window, self._standing)
        return self._model.run(window, self._standing)

    def _emit(self, n: int, t0: float) -> None:
        """Output for centre frame n - lookahead, now that frame n is in."""
        c = n - self.lookahead
        if c < self._clock_start:
            return
        if self.skip_poses:
            self.poses_skipped += 1
            return
        state, reason = self._status[n]
        if self._calib is None or state == State.WAITING:
            self._push_output(PoseEstimate(stamp=c * self.dt, frame=c, state=state,
                                           reason=reason), t0)
            return
        if self._first_frame is None or c < self._first_frame or c not in self._frames:
            return
        self._push_output(self._pose(c, n), t0)

    def _stale(self, c: int, n: int) -> tuple[list[str], list[str]]:
        """(lost IMUs, stale inputs) as reasons, from the ages at frames c and n."""
        to = self.settings.timeouts
        ages = np.maximum(self._frames[c].ages, self._frames[n].ages)
        lost, stale = [], []
        for i, s in enumerate(self._streams):
            a = float(ages[i])
            note = f" (stamps jumped {self._jump_size:+.2f} s)" if s.jumped else ""
            if i != TRACKER and a > to.lost_s:
                lost.append(f"{s.topic} lost: no sample for {a:.2f} s{note}")
            elif a > to.degraded_s:
                what = " (root dead-reckoned)" if i == TRACKER else ""
                stale.append(f"{s.topic} stale {a:.2f} s{what}{note}")
        return lost, stale

    def _pose(self, c: int, n: int) -> PoseEstimate:
        stamp = c * self.dt
        lost, stale = self._stale(c, n)
        if lost:
            self._root.reset()
            return PoseEstimate(stamp=stamp, frame=c, state=State.LOST,
                                reason="; ".join(lost + stale))
        first = self._first_frame
        assert first is not None
        padded = c + self._past < first
        idx = np.clip(c + self.offsets, first, n).tolist()
        todo = [self._frames[i] for i in sorted(set(idx) | {c})
                if self._frames[i].features is None]
        if todo:
            self._compute_features(todo)
        rows = []
        for i in idx:
            f = self._frames[i].features
            assert f is not None
            rows.append(f)
        x = np.stack(rows)
        try:
            pos, vel, mats = self._run_model(x)
        except Exception as e:       # a runtime failure must not escape to the caller
            return PoseEstimate(stamp=stamp, frame=c, state=State.LOST,
                                reason=f"model failed: {e}")
        if not (np.isfinite(pos).all() and np.isfinite(vel).all() and np.isfinite(mats).all()):
            self._root.reset()
            return PoseEstimate(stamp=stamp, frame=c, state=State.LOST,
                                reason="model output not finite")
        q_body, pos = self._smooth.step(c, rot.from_matrix(nearest_rotation(mats)), pos)
        if self._measured_bones:
            # The calibrated IMU orientations of frame c, body frame (its model input).
            f = self._frames[c].features
            assert f is not None                    # computed above for the window
            q_body = q_body.copy()
            q_body[self._measured_bones] = rot.canonical(f[self._measured_columns])
        q_body, pos = rigid_pose(self.settings.skeleton.positions, q_body, pos, self.bones,
                                 self._kept, self._fit_joints)
        # Eq. 10 with the published skeleton's head, so that the body's head is where the
        # head tracker is (a VR user's view, a teleop head target). With P1's head instead
        # the root (hips) was 0.5 cm better on validation but the head 10 cm off the tracker.
        head_body = pos[HEAD_JOINT]

        frame = self._frames[c]
        theta = frame.yaw                                           # eq. 9
        trk = frame.tracker
        head = bf.head_from_tracker(trk[:3], trk[3:], self._tracker_point,
                                    self._tracker_mounting)
        tracker_fresh = frame.ages[TRACKER] <= self.settings.timeouts.degraded_s
        root, root_velocity = self._root.step(c, head, theta, head_body, vel,
                                              tracker_fresh)                # eq. 10-11
        body = bf.BodyFrame(yaw=np.array(theta), origin=root)
        world_p = bf.to_world(body, pos, "point")
        world_q = rot.canonical(bf.to_world(body, q_body, "rotation"))
        state = State.DEGRADED if stale else State.TRACKING
        return PoseEstimate(
            stamp=stamp, frame=c, state=state, reason="; ".join(stale),
            positions=world_p, orientations=world_q, body_positions=pos,
            body_orientations=q_body, root_position=root, root_yaw=theta,
            root_velocity=root_velocity,
            window=x.copy() if self.keep_inputs else None, padded=padded)

    def _push_output(self, out: PoseEstimate, t0: float) -> None:
        ms = (time.perf_counter() - t0) * 1e3
        out = dataclasses.replace(
            out, processing_ms=ms, latency_ms=self.lookahead_s * 1e3 + ms,
            newest_stamp=self._now if self._now is not None else math.nan)
        self._state, self._reason = out.state, out.reason
        self._outputs.append(out)
        if len(self._outputs) > self._max_outputs:
            self._outputs.popleft()
            self.outputs_dropped += 1


