"""`fusion-poser export CKPT --out model.onnx`: checkpoint -> ONNX with its metadata.

I/O contract (what the streaming estimator relies on; the batch axis is dynamic):

    inputs           float32 (B, W, 43)  RAW features (``bodyframe.INPUT_NAMES`` order) of
                                         the frames t+f, f in metadata ``window_offsets``
    standing_height  float32 (B, 1)      only if metadata ``inputs`` lists it: the head
                                         tracker's height above the floor (m), user upright
    body             float32 (B, 32)     only if metadata ``inputs`` lists it: the user's
                                         proportions (``body_proportions``, metadata
                                         ``body_features``)
    -> positions     float32 (B, 21, 3)     body-frame joint positions, m (``joints`` order)
       root_velocity float32 (B, 2)         root's horizontal velocity in T(t), m/s (fwd, left)
       rotations     float32 (B, 21, 3, 3)  body-frame joint orientations (rotation matrices)

Normalisation is inside the graph. The metadata (``model_metadata``, key ``fusion_poser``)
says which window, rate, features, skeleton, variant, training config and data it has.
"""

from __future__ import annotations

import io
import json
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from .. import body_proportions, bodyframe, model_metadata, skeleton
from ..atomic import write_atomic
from .grouped_ensemble import GroupedEnsemble, groupable
from .int8_lstm import INT8_NOTE, quantize_lstms
from .networks import NUM_FEATURES, NUM_JOINTS, PoseNet
from .train import load_checkpoint, model_from_checkpoint

OPSET = 17
INPUT_NAMES = ("inputs", "standing_height", "body")
OUTPUT_NAMES = ("positions", "root_velocity", "rotations")

# What the training data's licences mean for the weights (data README).
LICENCES = {
    "cmu": "CMU Graphics Lab Motion Capture Database: free for research; may be included in "
           "commercial products, not resold (mocap.cs.cmu.edu; NSF EIA-0196217)",
    "bandai1": "Bandai Namco Research Motion Dataset: CC BY-NC 4.0 (no commercial use)",
    "bandai2": "Bandai Namco Research Motion Dataset: CC BY-NC 4.0 (no commercial use)",
    "hdm05": "HDM05 (Mueller et al. 2007, Univ. Bonn CG-2007-2): CC BY-SA 3.0 "
             "(attribution, share-alike)",
}

STANDING_HEIGHT_DEFINITION = (
    "head tracker height above the floor (m) with the user standing upright, as measured "
    "at the calibration pose: the same quantity as feature head_height. In training: the "
    "90th percentile of head_height over the person's frames with the feet on the floor.")


def _io_spec(model: PoseNet) -> tuple[dict, dict]:
    w = model.window
    inputs = {"inputs": {"shape": ["batch", w, NUM_FEATURES], "dtype": "float32",
                         "units": "raw features (feature_names): head_height m; per IMU "
                                  "quaternion w,x,y,z and free acceleration m/s^2, in T(t)"}}
    if model.uses_standing_height:
        inputs["standing_height"] = {"shape": ["batch", 1], "dtype": "float32", "units": "m"}
    if model.uses_body:
        inputs["body"] = {"shape": ["batch", body_proportions.NUM_FEATURES], "dtype": "float32",
                          "units": "bone offsets over the rest height (body_features); "
                                   "the default skeleton's without a bone file"}
    outputs = {
        "positions": {"shape": ["batch", NUM_JOINTS, 3], "dtype": "float32",
                      "units": "m, body frame T(t), joints order; root = 0"},
        "root_velocity": {"shape": ["batch", 2], "dtype": "float32",
                          "units": "m/s, body frame T(t): forward (x), left (y)"},
        "rotations": {"shape": ["batch", NUM_JOINTS, 3, 3], "dtype": "float32",
                      "units": "rotation matrices, joint orientation in T(t), joints order"},
    }
    return inputs, outputs


def build_metadata(model: PoseNet, ckpt: dict) -> dict:
    offsets = list(model.window_offsets)
    rate = float(ckpt.get("rate_hz") or ckpt["data"].get("rate_hz") or 30.0)
    inputs, outputs = _io_spec(model)
    train = ckpt["data"]["train"]
    sources = sorted(train["by_source"])
    last = ckpt["history"][-1] if ckpt.get("history") else {}
    return {
        "format_version": model_metadata.FORMAT_VERSION,
        "variant": ckpt["variant"],
        "rate_hz": rate,
        "window_offsets": offsets,
        "lookahead_s": max(0, max(offsets)) / rate,
        "history_s": max(0, -min(offsets)) / rate,
        "feature_names": list(bodyframe.INPUT_NAMES),
        "joints": list(skeleton.JOINTS),
        "parents": [int(p) for p in skeleton.PARENTS],
        "eval_joints": list(skeleton.EVAL_JOINTS),
        "sites": list(skeleton.SENSOR_SITES),
        "inputs": inputs,
        "outputs": outputs,
        "standing_height": STANDING_HEIGHT_DEFINITION if model.uses_standing_height else None,
        "heading": ckpt.get("heading", bodyframe.DEFAULT_HEADING),
        **({"body_features": list(body_proportions.FEATURE_NAMES),
            "body_default": [float(v) for v in body_proportions.DEFAULT]}
           if model.uses_body else {}),
        "training": {"config": ckpt["config"], "epochs_done": ckpt["epoch"],
                     "global_step": ckpt["global_step"], "best_val": ckpt.get("best"),
                     "last_val": last.get("val"), "complete": ckpt.get("complete"),
                     "saved_at": ckpt.get("saved_at"), "torch_version": ckpt.get("torch_version")},
        "data": {"sources": train["by_source"], "takes": train["takes"],
                 "windows": train["windows"], "val": ckpt["data"].get("val"),
                 "noise": ckpt["data"].get("noise"),
                 "manifest_fingerprint": ckpt["data"].get("manifest_fingerprint"),
                 "licences": {s: LICENCES.get(s, "user data: see its own terms")
                              for s in sources}},
        "exported_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "opset": OPSET,
    }


class _Exported(torch.nn.Module):
    def __init__(self, model: PoseNet):
        super().__init__()
        self.model = model

    def forward(self, *args):
        return self.model(*args)


class Ensemble(torch.nn.Module):
    """Several trained networks of one window as one: the mean of their positions and
    root velocities, and of their rotations put back on SO(3) the way the 6D heads make
    theirs (Gram-Schmidt on the mean's first two columns). The members' independent
    frame-to-frame noise partly averages out (docs/results.md, "Ensembles")."""

    def __init__(self, members: list[PoseNet]):
        super().__init__()
        first = members[0]
        for m in members[1:]:
            if (m.window_offsets != first.window_offsets
                    or m.uses_standing_height != first.uses_standing_height
                    or m.uses_body != first.uses_body):
                raise ValueError("ensemble members must share window offsets and the "
                                 "standing-height and body inputs")
        self.members = torch.nn.ModuleList(members)
        self.window_offsets = first.window_offsets
        self.window = first.window
        self.uses_standing_height = first.uses_standing_height
        self.uses_body = first.uses_body

    def forward(self, *args):
        from .networks import rotation_6d_to_matrix

        outs = [m(*args) for m in self.members]
        pos = torch.stack([o[0] for o in outs]).mean(0)
        vel = torch.stack([o[1] for o in outs]).mean(0)
        rot = torch.stack([o[2] for o in outs]).mean(0)
        return pos, vel, rotation_6d_to_matrix(torch.cat([rot[..., :, 0], rot[..., :, 1]], -1))


def example_inputs(model: PoseNet, batch: int = 2) -> tuple[torch.Tensor, ...]:
    """Plausible raw inputs (unit quaternions, 1.6 m head) for tracing and benchmarks."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(batch, model.window, NUM_FEATURES, generator=g)
    per = x[..., 1:].reshape(batch, model.window, 6, 7)
    per[..., :4] = torch.nn.functional.normalize(per[..., :4], dim=-1)
    x[..., 0] = 1.6
    x[..., 1:] = per.flatten(-2)
    if model.uses_body:
        body = torch.from_numpy(body_proportions.DEFAULT.copy()).expand(batch, -1)
        return x, torch.full((batch, 1), 1.65), body * (1.0 + 0.05 * torch.randn(
            batch, 1, generator=g))
    if model.uses_standing_height:
        return x, torch.full((batch, 1), 1.65)
    return (x,)


def to_onnx_bytes(model: PoseNet | Ensemble | GroupedEnsemble) -> bytes:
    """The model as ONNX (no metadata): TorchScript-based exporter, opset ``OPSET``."""
    model = model.eval()
    args = example_inputs(model)
    names = list(INPUT_NAMES[:len(args)])
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(_Exported(model), args, buf, dynamo=False, opset_version=OPSET,
                          input_names=names, output_names=list(OUTPUT_NAMES),
                          dynamic_axes={n: {0: "batch"} for n in names + list(OUTPUT_NAMES)},
                          do_constant_folding=True)
    return buf.getvalue()


HALF_MIN_ELEMENTS = 256     # smaller tensors (biases, normalisation) stay float32
HALF_NOTE = "float16 (computed in float32)"     # metadata weights_storage of such a file


def store_half(proto, keep: frozenset[str] = frozenset()) -> int:
    """Store the graph's large float32 weights as float16, each read through a Cast back to
    float32: the file halves, and ONNX Runtime folds the casts when it opens the model, so
    it computes in float32 as before (only the weights' rounding, ~5e-4 relative, changes).
    Initializers named in ``keep`` stay float32. Returns how many tensors were converted."""
    import onnx
    from onnx import TensorProto, numpy_helper

    graph = proto.graph
    casts, done = [], 0
    for init in graph.initializer:
        if init.data_type != TensorProto.FLOAT:
            continue
        w = numpy_helper.to_array(init)
        if (w.size < HALF_MIN_ELEMENTS or np.abs(w).max(initial=0.0) >= 6.0e4
                or init.name in keep):
            continue
        name = init.name
        init.CopyFrom(numpy_helper.from_array(w.astype(np.float16), name + "__half"))
        casts.append(onnx.helper.make_node("Cast", [name + "__half"], [name],
                                           to=TensorProto.FLOAT, name=name + "__to_float"))
        done += 1
    # The casts come first: every node reads their outputs under the weights' old names.
    nodes = casts + list(graph.node)
    del graph.node[:]
    graph.node.extend(nodes)
    return done


def export_model(model: PoseNet | Ensemble | GroupedEnsemble, metadata: dict,
                 out_path: str | Path, half: bool = False, int8: bool = False) -> Path:
    """Write ``model`` with ``metadata`` to ``out_path`` atomically; returns the path.
    ``half``: large weights stored as float16 (``store_half``); ``int8``: the LSTMs' as
    int8 (``int8_lstm``), before ``half`` applies to the rest. Both recorded in the
    metadata (``weights_storage``)."""
    import onnx

    proto = onnx.load_model_from_string(to_onnx_bytes(model))
    metadata = dict(metadata)
    metadata.pop("weights_storage", None)
    notes = []
    if int8:
        proto = quantize_lstms(proto)
        notes.append(INT8_NOTE)
    if half:
        # A grouped ensemble's stacked biases stay float32 as each member's own would.
        store_half(proto, model.small_per_member(HALF_MIN_ELEMENTS)
                   if isinstance(model, GroupedEnsemble) else frozenset())
        notes.append(HALF_NOTE if not int8 else "the rest " + HALF_NOTE)
    if notes:
        metadata["weights_storage"] = "; ".join(notes)
    proto.producer_name = "fusion_poser_ros"
    proto.doc_string = (f"Fusion Poser ({metadata['variant']}): 6 IMUs + head tracker -> "
                        f"body-frame pose. Metadata key '{model_metadata.METADATA_KEY}'.")
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key = model_metadata.METADATA_KEY
    entry.value = json.dumps(metadata, default=float)
    onnx.checker.check_model(proto)
    return write_atomic(out_path, proto.SerializeToString())


def _member_sources(paths: list) -> tuple[list[PoseNet], list[dict], list[str], dict]:
    """(networks, their ensemble entries, their headings (eq. 9), the first source's
    metadata) of checkpoints and exported models (``onnx_members``: an ensemble's members
    are each an entry)."""
    from .onnx_members import members_from_onnx

    models: list[PoseNet] = []
    entries: list[dict] = []
    headings: list[str] = []
    base: dict | None = None
    for p in paths:
        p = Path(p)
        if p.suffix == ".onnx":
            ms, meta = members_from_onnx(p)
            models += ms
            cfg = meta["training"]["config"]
            entries += meta.get("ensemble") or [{
                "checkpoint": f"{Path(cfg.get('out_dir') or '?').name} (from {p.name})",
                "seed": cfg.get("seed"), "best_val": meta["training"].get("best_val")}]
            headings += [model_metadata.heading(meta)] * len(ms)
            if base is None:
                base = {k: v for k, v in meta.items()
                        if k not in ("ensemble", "weights_storage", "member_of")}
                base["heading"] = model_metadata.heading(meta)
        else:
            c = load_checkpoint(p)
            models.append(model_from_checkpoint(c)[0])
            entries.append({"checkpoint": p.parent.name + "/" + p.name,
                            "seed": c["config"].get("seed"), "best_val": c.get("best")})
            headings.append(c.get("heading", bodyframe.DEFAULT_HEADING))
            if base is None:
                base = build_metadata(models[-1], c)
    assert base is not None
    return models, entries, headings, base


def export(ckpt: str | Path | list, out_path: str | Path, half: bool = False,
           int8: bool = False, members: list[int] | None = None) -> dict:
    """Export checkpoint ``ckpt`` (or several: an ``Ensemble`` of them, grouped where the
    variant allows) to ONNX at ``out_path``; returns the metadata written (the first
    source's, and with several an ``ensemble`` entry naming each member's run and
    validation). A source may also be a model this project exported: its networks are
    rebuilt (``onnx_members``), so an ensemble can be written again or grown.
    ``members``: keep only these networks (indices into the sources' networks in order);
    one kept alone is written with ``member_of`` naming its entry."""
    paths = list(ckpt) if isinstance(ckpt, (list, tuple)) else [ckpt]
    models, entries, headings, meta = _member_sources(paths)
    if members is not None:
        bad = [i for i in members if not 0 <= i < len(models)]
        if bad:
            raise ValueError(f"members {bad}: the sources hold {len(models)} network(s) "
                             f"(0-{len(models) - 1})")
        models, entries = [models[i] for i in members], [entries[i] for i in members]
        headings = [headings[i] for i in members]
    if len(set(headings)) > 1:
        raise ValueError(f"ensemble members trained for different headings (eq. 9): "
                         f"{sorted(set(headings))}; their body frames differ")
    if members is not None and len(models) == 1:
        meta["member_of"] = dict(entries[0], sources=[str(p) for p in paths])
    if len({m.variant for m in models}) > 1:
        raise ValueError(f"ensemble members of different variants: "
                         f"{sorted({m.variant for m in models})}")
    model: PoseNet | Ensemble | GroupedEnsemble = models[0]
    if len(models) > 1:   # the same function; grouped, ONNX Runtime runs it faster
        model = Ensemble(models) if groupable(models) else GroupedEnsemble(models)
        meta["ensemble"] = entries
    meta["exported_at"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    export_model(model, meta, out_path, half=half, int8=int8)
    return model_metadata.load_metadata(out_path)


def onnx_session(model: str | Path | bytes, threads: int = 1):
    """An ONNX Runtime CPU session on ``threads`` intra-op threads (a path or model bytes)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    src = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(src, sess_options=opts, providers=["CPUExecutionProvider"])


def parity(model: PoseNet, onnx_path: str | Path | bytes, inputs: np.ndarray,
           standing_height: np.ndarray | None = None, body: np.ndarray | None = None
           ) -> dict[str, float]:
    """Max absolute difference per output between PyTorch and ONNX Runtime."""
    sess = onnx_session(onnx_path)
    feeds = {"inputs": inputs.astype(np.float32)}
    args = [torch.from_numpy(feeds["inputs"])]
    if model.uses_standing_height:
        assert standing_height is not None
        feeds["standing_height"] = standing_height.astype(np.float32).reshape(-1, 1)
        args.append(torch.from_numpy(feeds["standing_height"]))
    if model.uses_body:
        assert body is not None
        feeds["body"] = np.broadcast_to(body, (len(inputs), body.shape[-1])).astype(np.float32)
        args.append(torch.from_numpy(feeds["body"]))
    got = sess.run(list(OUTPUT_NAMES), feeds)
    with torch.no_grad():
        ref = model.eval()(*args)
    return {n: float(np.abs(g - r.numpy()).max())
            for n, g, r in zip(OUTPUT_NAMES, got, ref, strict=True)}
