"""Training data from synthesized shards (``fusion-poser synth``), held in memory.

``load_windows`` reads the shards of some parts of a shard folder (``manifest.json``),
checks every take against the committed split (``split.read_split``), keeps the window
frames a model uses, and returns one ``WindowSet`` of tensors. Split hygiene, checked here
so that no path around it exists: a take used for training or validation must be in the
committed split with the part the manifest gives it, and never in the test part; the
normalisation statistics come from the training part only (``normalization``).

Standing height (the model's optional second input) is what a live system measures: the
head tracker's height above the floor with the user standing upright (the calibration
pose). For a recorded body it is estimated as the 90th percentile (the data README's
percentile) of the head-height feature over that body's frames with the feet near the
floor (tracker height minus posture height < ``ON_FLOOR_M``: CMU subject 01 climbs
playground equipment, where the tracker is far above a standing height). It carries the
tracker's floor offset exactly as a calibration would. A body is a person (CMU subject,
HDM05 actor), except for Bandai: all its files share one skeleton, so one body per dataset
(a per-take estimate would call a crouching style a short person).

Mirroring (augmentation) swaps left and right: sensors and joints change sides and every
vector is reflected in the x-z plane (``fusion_poser_ros.mirror``, which says why).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .. import body_proportions, bodyframe
from .. import mirror as mirroring
from .. import rotations as rot
from ..posture import LOW_POSE_FRACTION, STANDING_PERCENTILE
from ..split import SPLIT_FILE, read_split
from ..synth.shards import load_shard, person_key

ON_FLOOR_M = 0.35          # tracker above head joint (~0.1) + ankle above floor (~0.1) + slack
SHARED_SKELETON_SOURCES = ("bandai1", "bandai2")


def body_key(source: str, subject: str) -> str:
    """Whose body a take shows (for the standing height)."""
    return source if source in SHARED_SKELETON_SOURCES else person_key(source, subject)


class SplitViolation(ValueError):
    """A take that must not be used where it was about to be used (test data, unknown)."""


@dataclass
class WindowSet:
    inputs: torch.Tensor            # (N, W, 43) raw features, the model's window offsets
    standing_height: torch.Tensor   # (N, 1) m, head tracker height standing upright
    positions: torch.Tensor         # (N, 21, 3) body frame, m
    rotations: torch.Tensor         # (N, 21, 3, 3) body frame
    root_velocity: torch.Tensor     # (N, 2) m/s body frame
    low_pose: torch.Tensor          # (N,) bool, data README definition
    source: torch.Tensor            # (N,) int64 index into ``sources``
    # (N, 32) the body's proportions (``body_proportions``; the default skeleton's for a
    # shard without bones, one rebuilt from a recorded bag)
    body: torch.Tensor | None = None
    sources: list[str] = field(default_factory=list)
    takes: list[dict] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.inputs.shape[0])

    def batch(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"inputs": self.inputs[idx], "standing_height": self.standing_height[idx],
                "positions": self.positions[idx], "rotations": self.rotations[idx],
                "root_velocity": self.root_velocity[idx], "low_pose": self.low_pose[idx],
                "source": self.source[idx],
                **({"body": self.body[idx]} if self.body is not None else {})}

    def summary(self) -> dict:
        by_source: dict[str, dict] = {}
        for t in self.takes:
            s = by_source.setdefault(t["source"], {"takes": 0, "windows": 0})
            s["takes"] += 1
            s["windows"] += int(t["windows"])
        return {"takes": len(self.takes), "windows": len(self), "by_source": by_source}


def read_manifest(data_dir: Path) -> dict:
    path = Path(data_dir) / "manifest.json"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no shard manifest (make shards with "
                                f"`fusion-poser synth ... --out {data_dir}`)")
    return json.loads(path.read_text())


def check_takes(takes: list[dict], purpose: str, split: dict[str, str],
                split_file: Path | str = SPLIT_FILE) -> None:
    """Refuse any take that the committed split puts in the test part, or that it lacks."""
    for t in takes:
        tid = t["take_id"]
        part = split.get(tid)
        if part is None:
            if t.get("source") == "user" and t.get("part") == "user":
                continue  # a user's own recording: not part of the shared data's split
            raise SplitViolation(f"take {tid} ({t.get('file')}) listed for {purpose} is not "
                                 f"in the committed split {split_file}")
        if part == "test":
            raise SplitViolation(f"refusing to use test take {tid} ({t.get('file')}) for "
                                 f"{purpose}: the test split ({split_file}) is never used for "
                                 f"training, normalisation or model selection")
        if part != t.get("part"):
            raise SplitViolation(f"take {tid} ({t.get('file')}): the manifest puts it in "
                                 f"{t.get('part')!r} but the committed split {split_file} "
                                 f"says {part!r}")


def select_takes(manifest: dict, parts: list[str], sources: list[str] | None) -> list[dict]:
    return [t for t in manifest["takes"]
            if t["part"] in parts and (sources is None or t["source"] in sources)]


def offset_indices(stored: list[int], used: list[int]) -> list[int]:
    missing = [f for f in used if f not in stored]
    if missing:
        raise ValueError(f"the shards' window {stored} lacks offsets {missing}")
    return [list(stored).index(f) for f in used]


def load_windows(data_dir: Path | str, parts: list[str], used_offsets: list[int],
                 purpose: str, sources: list[str] | None = None,
                 split_file: Path | str = SPLIT_FILE) -> WindowSet:
    """All windows of ``parts`` (after the split check), restricted to ``used_offsets``."""
    data_dir = Path(data_dir)
    manifest = read_manifest(data_dir)
    takes = select_takes(manifest, parts, sources)
    if not takes:
        raise ValueError(f"{data_dir}: no takes in parts {parts}"
                         + (f" of sources {sources}" if sources else ""))
    check_takes(takes, purpose, read_split(Path(split_file)), split_file)
    stored = [int(f) for f in manifest["window_offsets"]]
    sel = offset_indices(stored, used_offsets)
    centre = stored.index(0)
    names = list(manifest.get("feature_names", bodyframe.INPUT_NAMES))
    if names != list(bodyframe.INPUT_NAMES):
        raise ValueError(f"{data_dir}: shard features {names[:3]}... differ from this code's")

    sources_list = sorted({t["source"] for t in takes})
    chunks: dict[str, list[np.ndarray]] = {k: [] for k in
                                           ("inputs", "positions", "rotations", "root_velocity",
                                            "low", "source", "person", "head",
                                            "on_floor", "ratio", "body")}
    persons: list[str] = []
    for t in takes:
        path = data_dir / t["file"]
        arrays, meta = load_shard(path)
        if meta.get("take_id") != t["take_id"]:
            raise ValueError(f"{path}: holds take {meta.get('take_id')!r}, the manifest says "
                             f"{t['take_id']!r}")
        n = arrays["inputs"].shape[0]
        if n == 0:
            continue  # a take shorter than the window
        key = body_key(t["source"], t["subject"])
        if key not in persons:
            persons.append(key)
        chunks["inputs"].append(arrays["inputs"][:, sel])
        head = arrays["inputs"][:, centre, 0]
        # An extra body (synth body_shapes) is the person scaled by its rest-height ratio:
        # its heights count for the person divided by it, its standing height times it.
        ratio = float(t.get("height_ratio", 1.0))
        chunks["head"].append(head / ratio)
        chunks["ratio"].append(np.full(n, ratio, np.float32))
        chunks["on_floor"].append(head - arrays["posture_height"] < ON_FLOOR_M)
        chunks["positions"].append(arrays["positions"])
        chunks["rotations"].append(rot.to_matrix(arrays["rotations"]).astype(np.float32))
        chunks["root_velocity"].append(arrays["root_velocity"])
        chunks["low"].append(arrays["posture_height"]
                             < LOW_POSE_FRACTION * float(t["standing_height_m"]))
        chunks["source"].append(np.full(n, sources_list.index(t["source"]), np.int64))
        chunks["person"].append(np.full(n, persons.index(key), np.int64))
        bones = arrays.get("bone_offsets")
        try:
            body = (body_proportions.DEFAULT if bones is None
                    else body_proportions.descriptor(bones))
        except ValueError as e:
            raise ValueError(f"{path}: bone_offsets: {e}") from None
        chunks["body"].append(np.broadcast_to(body, (n, body.size)))
    if not chunks["inputs"]:
        raise ValueError(f"{data_dir}: the takes of parts {parts} hold no windows")
    cat = {k: np.concatenate(v) for k, v in chunks.items()}
    standing = np.zeros(len(persons), np.float32)
    for i in range(len(persons)):
        mine = cat["person"] == i
        floor = mine & cat["on_floor"]
        sel_frames = floor if floor.sum() >= 30 else mine
        standing[i] = np.percentile(cat["head"][sel_frames], STANDING_PERCENTILE)
    return WindowSet(
        inputs=torch.from_numpy(np.ascontiguousarray(cat["inputs"], dtype=np.float32)),
        standing_height=torch.from_numpy((standing[cat["person"]] * cat["ratio"])[:, None]),
        positions=torch.from_numpy(cat["positions"].astype(np.float32)),
        rotations=torch.from_numpy(cat["rotations"]),
        root_velocity=torch.from_numpy(cat["root_velocity"].astype(np.float32)),
        low_pose=torch.from_numpy(cat["low"]),
        source=torch.from_numpy(cat["source"]),
        body=torch.from_numpy(np.ascontiguousarray(cat["body"], dtype=np.float32)),
        sources=sources_list, takes=takes)


def lab_of(source: str) -> str:
    """Bandai 1 and 2 are one lab and one skeleton; every other source is its own lab."""
    return "bandai" if source in SHARED_SKELETON_SOURCES else source


def sampling_weights(data: WindowSet, source_power: float, low_pose_weight: float
                     ) -> torch.Tensor:
    """(N,) probability of drawing each window: a lab's total is proportional to its
    windows^source_power, and low-pose windows weigh ``low_pose_weight`` times more."""
    labs = [lab_of(s) for s in data.sources]
    lab_index = torch.tensor([sorted(set(labs)).index(lab) for lab in labs])[data.source]
    counts = torch.bincount(lab_index).double()
    w = (counts ** source_power / counts)[lab_index]
    w = torch.where(data.low_pose, w * low_pose_weight, w)
    return w / w.sum()


def normalization(model_features, data: WindowSet, chunk: int = 8192
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-feature mean and std (43,) of ``model_features(inputs, standing_height)`` over
    every frame of every window of ``data`` (pass the TRAINING set only)."""
    total = torch.zeros(bodyframe.NUM_INPUTS, dtype=torch.float64)
    total_sq = torch.zeros_like(total)
    count = 0
    with torch.no_grad():
        for s in range(0, len(data), chunk):
            f = model_features(data.inputs[s:s + chunk], data.standing_height[s:s + chunk])
            f = f.reshape(-1, f.shape[-1]).double()
            total += f.sum(0)
            total_sq += (f * f).sum(0)
            count += f.shape[0]
    mean = total / count
    std = (total_sq / count - mean * mean).clamp_min(0).sqrt().clamp_min(1e-3)
    return mean.float(), std.float()


DEFAULT_BODY = torch.from_numpy(body_proportions.DEFAULT.copy())
BODY_STD_FLOOR = 0.01       # of the rest height: a bone file's few mm never weigh more


def body_normalization(data: WindowSet) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and std (32,) of the body input over the windows of ``data`` (pass the
    TRAINING set). The std floor keeps a component that barely varies in training (the
    forward offset of a bone that is vertical in every skeleton) from turning a bone
    file's few millimetres into a large input."""
    assert data.body is not None
    b = data.body.double()
    return b.mean(0).float(), b.std(0).clamp_min(BODY_STD_FLOOR).float()


# --------------------------------------------------------------------------------------
# mirroring

JOINT_MIRROR = mirroring.JOINT_SWAP
IMU_MIRROR = mirroring.SITE_SWAP
_IMU_SIGN = torch.as_tensor(mirroring.IMU_SIGN, dtype=torch.float32)
_V_SIGN = torch.as_tensor(mirroring.V_SIGN, dtype=torch.float32)
_R_SIGN = torch.as_tensor(mirroring.R_SIGN, dtype=torch.float32)


def mirror(batch: dict[str, torch.Tensor], mask: torch.Tensor) -> dict[str, torch.Tensor]:
    """Mirror the windows where ``mask`` (B,) is true; other windows are left as they are."""
    if not bool(mask.any()):
        return batch
    out = dict(batch)
    x = batch["inputs"]
    per = x[..., 1:].reshape(x.shape[:-1] + (bodyframe.NUM_IMUS, bodyframe.FEATURES_PER_IMU))
    per_m = per[..., IMU_MIRROR, :] * _IMU_SIGN
    x_m = torch.cat([x[..., :1], per_m.flatten(-2)], dim=-1)
    pos_m = batch["positions"][:, JOINT_MIRROR] * _V_SIGN
    rot_m = batch["rotations"][:, JOINT_MIRROR] * _R_SIGN
    vel_m = batch["root_velocity"] * _V_SIGN[:2]
    m = mask.reshape(-1, 1, 1)
    out["inputs"] = torch.where(m, x_m, x)
    out["positions"] = torch.where(m, pos_m, batch["positions"])
    out["rotations"] = torch.where(m[..., None], rot_m, batch["rotations"])
    out["root_velocity"] = torch.where(mask[:, None], vel_m, batch["root_velocity"])
    return out
