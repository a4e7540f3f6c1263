"""The model as the estimator runs it: an ONNX Runtime session and the checks that it fits.

A model carries its own contract in its metadata (``model_metadata``): rate, window,
sensor sites, input features and joints. ``ModelSession`` opens the file, refuses one whose
contract or graph does not match the configured estimator (``ModelMismatchError``, naming
every difference) and runs one window. ``with_model_window`` is the one place of the rule
"run the estimator with the model's own window" (a low-latency variant has another one).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import body_proportions, mirror, skeleton
from .. import bodyframe as bf
from ..model_metadata import (
    MetadataError,
    heading,
    load_metadata,
    needs_body,
    needs_standing_height,
)
from .settings import EstimatorSettings

MODEL_INPUT = "inputs"
MODEL_STANDING = "standing_height"
MODEL_BODY = "body"
MODEL_OUTPUTS = ("positions", "root_velocity", "rotations")


class ModelMismatchError(ValueError):
    """The model does not fit the configured sensors, rate or window."""


def read_model_metadata(path: Path | str) -> dict:
    """The model's ``fusion_poser`` metadata (``model_metadata.load_metadata``)."""
    try:
        return load_metadata(path)
    except MetadataError as e:
        raise ModelMismatchError(str(e)) from None


def with_model_window(settings: EstimatorSettings, model: Path | str) -> EstimatorSettings:
    """``settings`` with the model's own window offsets (rate, sensors and rig are still
    checked against the model as usual)."""
    meta = read_model_metadata(model)
    offsets = [int(o) for o in meta.get("window_offsets", settings.window_offsets)]
    if offsets != list(settings.window_offsets):
        return settings.replaced(window_offsets=offsets)
    return settings


def check_model(meta: dict, inputs: dict, outputs: list[str], settings: EstimatorSettings,
                path: Path | str = "") -> None:
    """Refuse a model whose metadata or I/O does not match the configured estimator.

    inputs: name -> shape of the session's inputs; outputs: the output names.
    """
    where = settings.source or "the estimator settings"
    problems = []

    def differ(key, model_value, ours, what):
        if model_value is None:
            problems.append(f"metadata lacks {key!r} (expected {ours})")
        elif model_value != ours:
            if len(ours) > 10 and len(model_value) == len(ours):
                i = next(i for i, (a, b) in enumerate(zip(model_value, ours, strict=True))
                         if a != b)
                problems.append(f"{what}: model has {model_value[i]!r} where the runtime "
                                f"has {ours[i]!r} (index {i})")
            elif len(ours) > 10:
                problems.append(f"{what}: model has {len(model_value)}, the runtime "
                                f"{len(ours)}")
            else:
                problems.append(f"{what}: model {model_value} vs configured {ours}")

    rate = meta.get("rate_hz")
    if rate is None or not isinstance(rate, (int, float)) \
            or abs(float(rate) - settings.rate_hz) > 1e-9:
        problems.append(f"rate_hz: model {rate} Hz vs configured {settings.rate_hz:g} Hz")
    offs = meta.get("window_offsets")
    differ("window_offsets", None if offs is None else [int(o) for o in offs],
           list(settings.window_offsets), "window_offsets")
    sites = meta.get("sites")
    differ("sites", None if sites is None else list(sites), list(skeleton.SENSOR_SITES),
           "sensor sites")
    names = meta.get("feature_names")
    differ("feature_names", None if names is None else list(names), list(bf.INPUT_NAMES),
           "input features")
    joints = meta.get("joints")
    differ("joints", None if joints is None else list(joints), list(skeleton.JOINTS),
           "joints")
    if MODEL_INPUT not in inputs:
        problems.append(f"no input {MODEL_INPUT!r} (inputs: {sorted(inputs)})")
    else:
        shape = list(inputs[MODEL_INPUT])
        want = [None, len(settings.window_offsets), bf.NUM_INPUTS]
        if len(shape) != 3 or any(isinstance(s, int) and w is not None and s != w
                                  for s, w in zip(shape, want, strict=False)):
            problems.append(f"input {MODEL_INPUT!r} has shape {shape}, expected "
                            f"(batch, {want[1]}, {want[2]})")
    extra = sorted(set(inputs) - {MODEL_INPUT, MODEL_STANDING, MODEL_BODY})
    if extra:
        problems.append(f"unknown inputs {extra}")
    if needs_standing_height(meta) != (MODEL_STANDING in inputs):
        problems.append(f"metadata and graph disagree on the input {MODEL_STANDING!r}")
    if needs_body(meta) != (MODEL_BODY in inputs):
        problems.append(f"metadata and graph disagree on the input {MODEL_BODY!r}")
    elif MODEL_BODY in inputs:
        names = meta.get("body_features")
        differ("body_features", None if names is None else list(names),
               list(body_proportions.FEATURE_NAMES), "body features")
        try:
            default = np.asarray(meta.get("body_default", body_proportions.DEFAULT),
                                 dtype=np.float64)
            ok = (default.shape == (body_proportions.NUM_FEATURES,)
                  and bool(np.isfinite(default).all()))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            problems.append(f"body_default: expected {body_proportions.NUM_FEATURES} finite "
                            f"numbers")
    if heading(meta) not in bf.HEADINGS:
        problems.append(f"heading: {heading(meta)!r} is not one this runtime knows "
                        f"({', '.join(bf.HEADINGS)})")
    missing = [o for o in MODEL_OUTPUTS if o not in outputs]
    if missing:
        problems.append(f"missing outputs {missing} (outputs: {outputs})")
    if problems:
        raise ModelMismatchError(f"model {path} does not match {where}: "
                                 + "; ".join(problems))


def open_session(path: Path | str, threads: int = 1, batch: int | None = None):
    """An ONNX Runtime CPU session with ``threads`` intra-op threads (0: its default).

    ``batch``: the size of the models' dynamic ``batch`` axis, when every run has it (the
    estimator runs one window at a time). ONNX Runtime then folds the shape arithmetic the
    dynamic axis needs at every run (the low-latency ensemble: 835 kernels -> 579)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    if batch is not None:
        opts.add_free_dimension_override_by_name("batch", int(batch))
    if threads:
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 3
    return ort.InferenceSession(str(path), sess_options=opts,
                                providers=["CPUExecutionProvider"])


ORTHONORMAL_TOLERANCE = 1e-5     # float32 Gram-Schmidt (the 6D heads) is within ~1e-7


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    """Project (..., 3, 3) matrices onto the nearest rotations (SVD, det +1).

    Matrices that already are rotations to float32 rounding (what the 6D heads output) are
    returned as they are: the check costs a tenth of the SVD, which is for the rest."""
    gram = np.einsum("...ji,...jk->...ik", m, m)
    if (np.abs(gram - np.eye(3)).max(initial=0.0) < ORTHONORMAL_TOLERANCE
            and (np.linalg.det(m) > 0).all()):
        return m
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= np.where(d == 0, 1.0, d)[..., None]
    return u @ vt


class ModelSession:
    """An opened, checked model. Raises ``FileNotFoundError`` for a missing file and
    ``ModelMismatchError`` (a ValueError) for one that does not fit ``settings``."""

    def __init__(self, path: Path | str, settings: EstimatorSettings):
        path = Path(path)
        if not path.is_file():
            where = settings.source or "the estimator settings"
            raise FileNotFoundError(f"model file {path} not found (model: in {where})")
        self.path = path
        self.info = read_model_metadata(path)
        self.mirror_average = bool(settings.mirror_average)
        self._batch = 2 if self.mirror_average else 1
        self._session = open_session(path, settings.threads, batch=self._batch)
        # (the batch axis as the file declares it, not as fixed for this session)
        ins = {i.name: ["batch", *i.shape[1:]] for i in self._session.get_inputs()}
        outs = [o.name for o in self._session.get_outputs()]
        check_model(self.info, ins, outs, settings, path)
        self.heading = heading(self.info)       # eq. 9's definition the model was trained for
        self.needs_standing = MODEL_STANDING in ins
        self.needs_body = MODEL_BODY in ins
        # Without a bone file: the default skeleton the model was trained with (its
        # metadata's), so that a later change of the default does not move it.
        self._default_body = np.asarray(self.info.get("body_default", body_proportions.DEFAULT),
                                        dtype=np.float32)
        self.set_body(None)
        self._out_names = list(MODEL_OUTPUTS)

    def set_body(self, descriptor: np.ndarray | None) -> None:
        """The user's proportions (``body_proportions.descriptor``; None: the default
        skeleton's) for every run from now on; ignored by a model without a body input."""
        body = self._default_body if descriptor is None else descriptor
        self._body_feed = np.asarray(body, dtype=np.float32)[None].repeat(self._batch, 0)

    def run(self, window: np.ndarray, standing_height: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One (W, 43) window -> body positions (21, 3), root velocity, rotation matrices
        (21, 3, 3), float64. With ``mirror_average`` the window and its mirror image run
        as one batch and the answers are averaged: the matrices are then a mean of two
        rotations, which callers put back on SO(3) (``nearest_rotation``); the body input
        is the same for both (it is a mirror image's too). Raises what ONNX Runtime raises."""
        x = window[None] if not self.mirror_average else np.stack([window, mirror.inputs(window)])
        feeds = {MODEL_INPUT: x.astype(np.float32)}
        if self.needs_standing:
            feeds[MODEL_STANDING] = np.full((self._batch, 1), standing_height, dtype=np.float32)
        if self.needs_body:
            feeds[MODEL_BODY] = self._body_feed
        pos, vel, mats = (np.asarray(o, dtype=np.float64)
                          for o in self._session.run(self._out_names, feeds))
        if not self.mirror_average:
            return pos[0], vel[0], mats[0]
        pm, vm, mm = mirror.pose(pos[1], vel[1], mats[1])
        return (pos[0] + pm) / 2, (vel[0] + vm) / 2, (mats[0] + mm) / 2
