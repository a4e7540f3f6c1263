"""The metadata an exported model carries, read without torch or the onnx package.

``fusion-poser export`` writes one ONNX ``metadata_props`` entry, key ``fusion_poser``,
whose value is JSON (``METADATA_KEY``, format ``FORMAT_VERSION``):

    format_version   int, this layout's version
    variant          e.g. "fusion_poser", "non_head", "dip", "low_latency"
    rate_hz          model clock (Hz)
    window_offsets   model frames t+f the input window holds, in input order (used offsets)
    lookahead_s      max(0, max(window_offsets)) / rate_hz
    history_s        max(0, -min(window_offsets)) / rate_hz
    feature_names    the 43 per-frame features, in input order (``bodyframe.INPUT_NAMES``)
    joints, parents, eval_joints, sites     the skeleton and sensor sites
    inputs           {name: {shape, dtype, units}}: "inputs" always, "standing_height" when
                     the model uses it (then ``standing_height`` below says what it is)
    outputs          {name: {shape, dtype, units}}: positions, root_velocity, rotations
    standing_height  null, or the definition of the second input
    heading          eq. 9's heading of the body frame T(t) the model reads and predicts in
                     (``bodyframe.HEADINGS``); absent in older models: "forward"
    training         the full training config, epochs, best validation numbers
    data             sources with takes and windows, number of takes, noise profile, licences

``load_metadata(path)`` reads it from the file's protobuf directly (the top-level fields of
ModelProto), so the runtime, the evaluation and the ROS nodes can inspect a model before
(or without) creating an inference session.
"""

from __future__ import annotations

import json
from pathlib import Path

METADATA_KEY = "fusion_poser"
FORMAT_VERSION = 1
_METADATA_PROPS_FIELD = 14      # onnx.proto: ModelProto.metadata_props (StringStringEntryProto)


class MetadataError(ValueError):
    pass


def _varint(buf: bytes | memoryview, pos: int) -> tuple[int, int]:
    result, shift = 0, 0
    while True:
        if pos >= len(buf):
            raise MetadataError("truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise MetadataError("bad varint")


def _fields(buf: bytes | memoryview):
    """(field number, wire type, value) for each top-level field of a protobuf message;
    the value is bytes for length-delimited fields, an int otherwise."""
    pos, n = 0, len(buf)
    while pos < n:
        key, pos = _varint(buf, pos)
        field, wire = key >> 3, key & 7
        value: int | bytes | memoryview
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 1:
            value, pos = int.from_bytes(buf[pos:pos + 8], "little"), pos + 8
        elif wire == 2:
            length, pos = _varint(buf, pos)
            if pos + length > n:
                raise MetadataError("truncated field")
            value, pos = buf[pos:pos + length], pos + length
        elif wire == 5:
            value, pos = int.from_bytes(buf[pos:pos + 4], "little"), pos + 4
        else:
            raise MetadataError(f"unsupported protobuf wire type {wire}")
        yield field, wire, value


def metadata_props(model_bytes: bytes) -> dict[str, str]:
    """All ``metadata_props`` of a serialised ONNX ModelProto."""
    view = memoryview(model_bytes)
    out: dict[str, str] = {}
    for field, wire, value in _fields(view):
        if field != _METADATA_PROPS_FIELD or wire != 2:
            continue
        key = val = ""
        for f2, w2, v2 in _fields(value):
            if w2 == 2 and f2 == 1:
                key = bytes(v2).decode("utf-8")
            elif w2 == 2 and f2 == 2:
                val = bytes(v2).decode("utf-8")
        out[key] = val
    return out


def load_metadata(onnx_path: str | Path) -> dict:
    """The ``fusion_poser`` metadata of an exported model, as a dict (see module doc)."""
    path = Path(onnx_path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise MetadataError(f"{path}: {e.strerror}") from None
    try:
        props = metadata_props(raw)
    except MetadataError as e:
        raise MetadataError(f"{path}: not an ONNX model ({e})") from None
    if METADATA_KEY not in props:
        raise MetadataError(f"{path}: no '{METADATA_KEY}' metadata (not exported by "
                            f"`fusion-poser export`?)")
    try:
        meta = json.loads(props[METADATA_KEY])
    except json.JSONDecodeError as e:
        raise MetadataError(f"{path}: metadata '{METADATA_KEY}' is not JSON: {e}") from None
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise MetadataError(f"{path}: metadata format {version}, this code reads "
                            f"{FORMAT_VERSION}")
    for key in ("rate_hz", "window_offsets", "feature_names", "inputs", "outputs", "joints"):
        if key not in meta:
            raise MetadataError(f"{path}: metadata lacks '{key}'")
    return meta


def needs_standing_height(meta: dict) -> bool:
    """Whether the model takes the second input ``standing_height`` (B, 1)."""
    return "standing_height" in meta.get("inputs", {})


def heading(meta: dict) -> str:
    """Eq. 9's heading definition of the model's body frame (older models: "forward")."""
    return str(meta.get("heading", "forward"))


def needs_body(meta: dict) -> bool:
    """Whether the model takes the input ``body`` (B, 32): the user's proportions."""
    return "body" in meta.get("inputs", {})
