"""The ``PoseNet`` members back from a model this project exported (a single network or an
ensemble), so that an ensemble whose checkpoints are gone can be exported again (grouped,
or with more members): ``fusion-poser export models/fusion_poser.onnx more/best.pt``.

The exporter keeps every Conv and Linear weight under its module name
(``model.members.<k>.p1_head.0.weight`` for ``export.Ensemble``, a tensor equal in every
member once, under the first's; the members side by side in ``grouped_ensemble``'s
``model.x2g.weight``, ``model.p1_head.0``, ``model.in_mean``); only the LSTMs are
repacked into ONNX's layout (one W, R, B per layer, gates in the order i, o, f, c against
PyTorch's i, f, g, o), and they appear in the graph in the order the network runs them.
``members_from_onnx`` undoes that and then checks its work: the rebuilt members' ensemble
must give the file's outputs, or it refuses, naming the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .. import model_metadata
from .int8_lstm import QUANTIZED_OP
from .networks import PoseNet
from .settings import from_plain

# ONNX's LSTM gate blocks (i, o, f, c) in PyTorch's order (i, f, g, o).
_TORCH_FROM_ONNX = (0, 2, 3, 1)
PARITY_TOL = 1e-4          # float32 reruns of the same weights differ by ~1e-6


def _gates(w: np.ndarray) -> torch.Tensor:
    """(4H, ...) in ONNX gate order -> PyTorch's."""
    blocks = np.split(w, 4, axis=0)
    return torch.from_numpy(np.concatenate([blocks[k] for k in _TORCH_FROM_ONNX], axis=0))


def _initializers(proto) -> dict[str, np.ndarray]:
    """Every weight as float32 under the name the graph reads it by (float16 storage,
    ``export.store_half``, keeps a ``__half`` copy cast back by a node of that name)."""
    from onnx import numpy_helper

    out = {}
    for init in proto.graph.initializer:
        name = init.name[:-len("__half")] if init.name.endswith("__half") else init.name
        out[name] = numpy_helper.to_array(init).astype(np.float32)
    return out


def _lstm_state(lstm: torch.nn.LSTM, nodes: list, weights: dict[str, np.ndarray]) -> dict:
    """State dict of ``lstm`` (one ONNX LSTM node per layer, in order)."""
    state = {}
    for layer, node in enumerate(nodes):
        w, r, b = (weights[n] for n in node.input[1:4])
        for d in range(w.shape[0]):
            sfx = f"_l{layer}" + ("_reverse" if d else "")
            hb = b.shape[1] // 2
            state["weight_ih" + sfx] = _gates(w[d])
            state["weight_hh" + sfx] = _gates(r[d])
            state["bias_ih" + sfx] = _gates(b[d, :hb])
            state["bias_hh" + sfx] = _gates(b[d, hb:])
    if set(state) != set(lstm.state_dict()):
        raise ValueError("its LSTM layers do not match the network its metadata describes")
    return state


def _plain_state(m: PoseNet, k: int, n: int, weights: dict) -> dict:
    """Member k's Conv, Linear and normalisation tensors from ``export.Ensemble``'s graph
    (or a single network's, n == 1)."""
    prefix = f"model.members.{k}." if n > 1 else "model."
    state = {}
    for name in m.state_dict():
        # Members trained on one set of shards share the normalisation, and the exporter
        # keeps one copy of equal tensors: the first member's.
        for key in (prefix + name, "model.members.0." + name):
            if key in weights:
                state[name] = torch.from_numpy(weights[key])
                break
    return state


def _grouped_state(k: int, weights: dict) -> dict:
    """Member k's tensors from ``GroupedEnsemble``'s graph: the convolutions' rows of
    member k, the stacked heads' k-th slice (stored transposed), its normalisation row."""
    state = {"in_mean": weights["model.in_mean"][k].reshape(-1),
             "in_std": weights["model.in_std"][k].reshape(-1)}
    for conv in ("x2g", "h2g"):
        for part in ("weight", "bias"):
            w = weights.get(f"model.{conv}.{part}")
            if w is not None:
                rows = w.shape[0] // weights["model.in_mean"].shape[0]
                state[f"encoder.{conv}.{part}"] = w[k * rows:(k + 1) * rows]
    for head in ("p1_head", "p2_head"):
        if f"model.{head}.0" in weights:
            for i, (layer, part) in enumerate(((0, "weight"), (0, "bias"),
                                               (3, "weight"), (3, "bias"))):
                w = weights[f"model.{head}.{i}"][k]
                state[f"{head}.{layer}.{part}"] = w.T if part == "weight" else w[0]
    return {name: torch.from_numpy(np.ascontiguousarray(v)) for name, v in state.items()}


def members_from_onnx(path: str | Path) -> tuple[list[PoseNet], dict]:
    """(members, metadata) of an exported model; ValueError naming the file when they
    cannot be rebuilt exactly."""
    import onnx

    path = Path(path)
    try:
        meta = model_metadata.load_metadata(path)
        proto = onnx.load(str(path))
        # The graph says it, not the metadata's note: quantised LSTMs are not the networks'.
        if any(node.op_type == QUANTIZED_OP for node in proto.graph.node):
            raise ValueError("its LSTM weights are int8 (export --int8), not the networks' "
                             "own: export from the float model it was made from")
        settings = from_plain(meta["training"]["config"], f"{path}: training config")
        n = max(1, len(meta.get("ensemble") or []))
        weights = _initializers(proto)
        grouped = "model.in_mean" in weights and weights["model.in_mean"].ndim == 4
        lstms = [node for node in proto.graph.node if node.op_type == "LSTM"]
        members = [PoseNet(settings, list(meta["window_offsets"])) for _ in range(n)]
        rnn_names = [name for name, mod in members[0].named_modules()
                     if isinstance(mod, torch.nn.LSTM)]
        layers = [members[0].get_submodule(r).num_layers for r in rnn_names]
        if len(lstms) != n * sum(layers):
            raise ValueError(f"{len(lstms)} LSTM layers for {n} members of {sum(layers)}")
        # The graph runs the LSTMs member by member (Ensemble) or, grouped, each LSTM of
        # the network for every member in turn.
        at = 0
        nodes: dict[tuple[int, str], list] = {}
        for key in ([(k, r) for k in range(n) for r in rnn_names] if not grouped
                    else [(k, r) for r in rnn_names for k in range(n)]):
            count = layers[rnn_names.index(key[1])]
            nodes[key], at = lstms[at:at + count], at + count
        for k, m in enumerate(members):
            state = _grouped_state(k, weights) if grouped else _plain_state(m, k, n, weights)
            for r in rnn_names:
                state.update({f"{r}.{name}": v for name, v in
                              _lstm_state(m.get_submodule(r), nodes[(k, r)], weights).items()})
            m.load_state_dict(state)      # strict: every tensor accounted for
            m.eval()
    except (KeyError, ValueError, RuntimeError, OSError, IndexError,
            model_metadata.MetadataError) as e:
        why = str(e).removeprefix(f"{path}: ")      # MetadataError names the file too
        raise ValueError(f"{path}: cannot rebuild its networks: {why}") from None
    _check_parity(path, members)
    return members, meta


def _check_parity(path: Path, members: list[PoseNet]) -> None:
    from .export import INPUT_NAMES, Ensemble, example_inputs, onnx_session

    model = members[0] if len(members) == 1 else Ensemble(members)
    args = example_inputs(members[0], batch=4)
    names = INPUT_NAMES[:len(args)]
    got = onnx_session(path).run(None, {n: a.numpy() for n, a in zip(names, args,
                                                                      strict=True)})
    with torch.no_grad():
        want = model.eval()(*args)
    diff = max(float(np.abs(g - w.numpy()).max()) for g, w in zip(got, want, strict=True))
    if not diff <= PARITY_TOL:
        raise ValueError(f"{path}: the rebuilt networks differ from the file by {diff:.2e} "
                         f"(more than {PARITY_TOL:g}): not exported by this project?")
