"""`fusion-poser train`: train a variant on the shards, validate every epoch, keep the best.

    run(config_path, overrides, resume=False) -> summary dict

- Seeded: the batch order is DistributedSampler's (seed, epoch) permutation (or, with
  ``sampling`` set, a (seed, epoch) weighted draw: balance across labs), and every
  step reseeds its augmentation and dropout from (seed, epoch, step, rank), so a run is a
  pure function of its config, and resuming mid-epoch continues exactly where it stopped.
- Checkpoints in ``out_dir``: ``last.pt`` after every epoch and on Ctrl-C (the first Ctrl-C
  finishes the current step, saves and stops; a second one aborts), ``best.pt`` whenever
  validation MPJPE improves. Written atomically (temporary file, then rename). Each carries
  the full config, the normalisation, the window offsets used, the feature names and a data
  summary. ``resume=True`` continues from ``last.pt``; the config must match the one it
  was trained with except for epochs, max_steps, threads and out_dir.
- ``ema_decay`` > 0: what is validated, kept and exported (``model_state``) is a moving
  average of the weights; the trained ones ride along as ``train_state`` for resuming,
  and each epoch's validation of them is in the history (``val_trained``) beside it.
- Split hygiene: training and validation takes are checked against the committed split
  (``data.check_takes``); normalisation statistics come from the training set only.
- Distributed: under ``torchrun --nproc_per_node=N`` (env WORLD_SIZE > 1) it runs
  DistributedDataParallel, gloo on CPU (nccl with CUDA), DistributedSampler; rank 0 writes
  checkpoints and prints; validation is split across ranks and summed.

Run directly: ``python -m fusion_poser_ros.model.train --config config/train.yaml``.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import pickle
import re
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import BatchSampler, DistributedSampler

from .. import bodyframe, config, skeleton
from ..atomic import atomic_path
from ..paths import out_dir as default_out_dir
from ..progress import progress
from ..split import SPLIT_FILE
from . import data as D
from .networks import PoseNet, build_model, count_parameters
from .settings import CHECKPOINT_FORMAT, TrainSettings, from_plain, load_settings, used_offsets

RESUME_FREE_KEYS = ("epochs", "max_steps", "threads", "out_dir", "data_dir")
EVAL_INDEX = torch.as_tensor(skeleton.EVAL_INDEX)


# --------------------------------------------------------------------------------------
# distributed helpers


@dataclass
class World:
    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1


def init_world() -> World:
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    if not dist.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        dist.init_process_group(backend=backend)
    return World(rank=dist.get_rank(), size=dist.get_world_size(),
                 local_rank=int(os.environ.get("LOCAL_RANK", "0")))


def _all_sum(t: torch.Tensor, world: World) -> torch.Tensor:
    if world.distributed:
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t


class _Len:
    """A sized stand-in for DistributedSampler (it only needs len())."""

    def __init__(self, n: int):
        self.n = n

    def __len__(self) -> int:
        return self.n


# Validation figure that picks best.pt (settings.select_by).
SELECT_KEYS = {"lab_mean": "lab_mean_mpjpe_mm", "overall": "mpjpe_mm"}


class WeightedEpochSampler:
    """Indices drawn with replacement from ``weights``, a fresh (seed, epoch) draw each
    epoch, dealt to the ranks in turn (every rank the same count)."""

    def __init__(self, weights: torch.Tensor, num_replicas: int, rank: int, seed: int):
        self.weights = weights
        self.num_replicas, self.rank, self.seed = num_replicas, rank, seed
        self.total = (len(weights) // num_replicas) * num_replicas
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.total // self.num_replicas

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch)
        idx = torch.multinomial(self.weights, self.total, replacement=True, generator=g)
        return iter(idx[self.rank::self.num_replicas].tolist())


# --------------------------------------------------------------------------------------
# losses and metrics


def losses(pred: tuple[torch.Tensor, torch.Tensor, torch.Tensor], batch: dict,
           settings: TrainSettings) -> tuple[torch.Tensor, dict[str, float]]:
    pos, vel, rot = pred
    w = settings.loss
    d = [((pos - batch["positions"]) ** 2).sum(-1),            # squared distances
         ((vel - batch["root_velocity"]) ** 2).sum(-1),
         ((rot - batch["rotations"]) ** 2).sum((-1, -2))]
    if w.distance == "euclidean":
        # eps inside the root: a zero error has no direction, and sqrt'(0) is infinite.
        d = [torch.sqrt(x + 1e-12) for x in d]
    l_pos, l_vel, l_rot = (x.mean() for x in d)
    total = w.positions * l_pos + w.root_velocity * l_vel + w.rotations * l_rot
    return total, {"positions": l_pos.item(), "root_velocity": l_vel.item(),
                   "rotations": l_rot.item()}


def geodesic_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle (deg) of a^T b for rotation matrices (..., 3, 3)."""
    tr = (a * b).sum((-1, -2))
    return torch.rad2deg(torch.acos(((tr - 1) / 2).clamp(-1.0, 1.0)))


def model_inputs(model: PoseNet, batch: dict) -> tuple:
    if model.uses_body:
        return batch["inputs"], batch["standing_height"], batch["body"]
    if model.uses_standing_height:
        return batch["inputs"], batch["standing_height"]
    return (batch["inputs"],)


def validate(model: PoseNet, data: D.WindowSet, settings: TrainSettings, world: World,
             batch_size: int = 2048) -> dict:
    """MPJPE (mm, 15 eval joints, body frame), angle error (deg, eval joints), velocity
    error (m/s), loss; overall, per source and on low-pose frames. Ranks share the work."""
    model.eval()
    n_src = len(data.sources)
    # sums: [mpjpe, angle, vel, loss, count] overall, low-pose, and per source
    acc = torch.zeros(2 + n_src, 5, dtype=torch.float64)
    idx_all = torch.arange(world.rank, len(data), world.size)
    with torch.no_grad():
        for s in range(0, len(idx_all), batch_size):
            idx = idx_all[s:s + batch_size]
            b = data.batch(idx)
            pred = model(*model_inputs(model, b))
            pos, vel, rot = pred
            e = (pos[:, EVAL_INDEX] - b["positions"][:, EVAL_INDEX]).norm(dim=-1).mean(-1) * 1000
            ang = geodesic_deg(rot[:, EVAL_INDEX], b["rotations"][:, EVAL_INDEX]).mean(-1)
            ve = (vel - b["root_velocity"]).norm(dim=-1)
            loss, _ = losses(pred, b, settings)
            rows = torch.stack([e, ang, ve, torch.full_like(e, float(loss)),
                                torch.ones_like(e)], -1).double()
            acc[0] += rows.sum(0)
            acc[1] += rows[b["low_pose"]].sum(0)
            acc[2:] += torch.zeros(n_src, 5, dtype=torch.float64).index_add_(0, b["source"], rows)
    acc = _all_sum(acc, world)

    def _mean(row: torch.Tensor) -> dict:
        c = float(row[4])
        if c == 0:
            return {"windows": 0}
        return {"mpjpe_mm": float(row[0]) / c, "angle_deg": float(row[1]) / c,
                "velocity_mps": float(row[2]) / c, "windows": int(c)}

    out = _mean(acc[0])
    out["loss"] = float(acc[0, 3] / max(float(acc[0, 4]), 1.0))
    out["low_pose"] = _mean(acc[1])
    out["by_source"] = {s: _mean(acc[2 + i]) for i, s in enumerate(data.sources)}
    # Labs pool their sources' windows (Bandai 1 and 2: one skeleton); the unweighted mean
    # over labs is the figure for new people, where the frame-weighted one is Bandai's.
    labs: dict[str, torch.Tensor] = {}
    for i, s in enumerate(data.sources):
        lab = D.lab_of(s)
        labs[lab] = labs.get(lab, torch.zeros(5, dtype=torch.float64)) + acc[2 + i]
    out["by_lab"] = {lab: _mean(row) for lab, row in sorted(labs.items())}
    seen = [v for v in out["by_lab"].values() if v["windows"] > 0]
    if seen:
        out["lab_mean_mpjpe_mm"] = sum(v["mpjpe_mm"] for v in seen) / len(seen)
        out["lab_mean_angle_deg"] = sum(v["angle_deg"] for v in seen) / len(seen)
    model.train()
    return out


# --------------------------------------------------------------------------------------
# checkpoints


def atomic_save(obj: dict, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no checkpoint")
    # weights_only: a checkpoint is untrusted input, and a full unpickler runs any code
    # a file carries; ours hold only tensors and plain types (make_ckpt).
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        m = re.search(r"GLOBAL (\S+)", str(e))
        if m is None:       # not a pickle at all (torn, or another kind of file)
            raise ValueError(f"{path}: not a readable checkpoint (no torch file)") from None
        raise ValueError(f"{path}: refused: a checkpoint holds only tensors and plain "
                         f"values, and loading this one would run code (it asks for "
                         f"{m.group(1)})") from None
    except Exception as e:
        raise ValueError(f"{path}: not a readable checkpoint ({e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a fusion_poser checkpoint of format {CHECKPOINT_FORMAT}")
    return ckpt


def model_from_checkpoint(ckpt: dict | str | Path) -> tuple[PoseNet, dict]:
    """Rebuild the network (weights and normalisation) a checkpoint describes."""
    if not isinstance(ckpt, dict):
        ckpt = load_checkpoint(ckpt)
    settings = from_plain(ckpt["config"])
    model = PoseNet(settings, ckpt["window_offsets"])
    model.load_state_dict(ckpt["model_state"])
    model.eval()
    return model, ckpt


def _config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    keys = sorted(set(a) | set(b))
    out = []
    for k in keys:
        name = prefix + k
        if not prefix and k in RESUME_FREE_KEYS:
            continue
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _config_diff(va, vb, name + ".")
        elif va != vb:
            out.append(f"{name}: {va!r} -> {vb!r}")
    return out


# --------------------------------------------------------------------------------------
# the loop


class WeightAverage:
    """An exponential moving average of a network's weights (``ema_decay``), updated after
    every optimiser step; its decay warms up as (1 + t) / (10 + t) so that the random
    initial weights are forgotten within the first hundred steps."""

    def __init__(self, model: PoseNet, decay: float):
        self.decay = decay
        self.model = copy.deepcopy(model)
        self.model.eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: PoseNet, step: int) -> None:
        d = min(self.decay, (1.0 + step) / (10.0 + step))
        for a, p in zip(self.model.parameters(), model.parameters(), strict=True):
            a.lerp_(p.detach(), 1.0 - d)
        for a, b in zip(self.model.buffers(), model.buffers(), strict=True):
            a.copy_(b)


class _StopFlag:
    """First SIGINT (Ctrl-C) or SIGTERM: finish the step, save, stop. Second: abort at once.

    SIGTERM too, because torchrun's agent answers Ctrl-C by sending SIGTERM to its workers;
    the flag is summed over ranks every step, so all ranks stop after the same step.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self._old: dict = {}

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("\nstopping after this step (Ctrl-C again to abort without saving)",
              file=sys.stderr, flush=True)

    def __enter__(self):
        for sig in self.SIGNALS:
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: no handler, signals act as usual
                pass
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def _step_seed(seed: int, epoch: int, step: int, rank: int) -> int:
    return (seed * 1_000_003 + epoch * 100_003 + step * 101 + rank) % (2 ** 63 - 1)


def lr_at(step: int, total: int, settings: TrainSettings) -> float:
    """Linear warm-up, then cosine decay to lr * lr_min_ratio at the last step."""
    base = settings.lr
    if settings.warmup_steps > 0 and step < settings.warmup_steps:
        return base * (step + 1) / settings.warmup_steps
    t = min(1.0, (step - settings.warmup_steps) / max(1, total - settings.warmup_steps))
    lo = base * settings.lr_min_ratio
    return lo + (base - lo) * 0.5 * (1.0 + math.cos(math.pi * t))


def resolve_dirs(settings: TrainSettings) -> tuple[Path, Path]:
    data_dir = Path(settings.data_dir) if settings.data_dir else default_out_dir() / "shards"
    out = (Path(settings.out_dir) if settings.out_dir
           else default_out_dir() / "train" / settings.variant)
    return data_dir, out


def _augment(batch: dict, settings: TrainSettings, gen: torch.Generator,
             model: PoseNet) -> dict:
    a = settings.augment
    n = batch["inputs"].shape[0]
    if a.input_noise > 0:
        # noise of input_noise standard deviations of each normalised feature, in raw units
        scale = model.in_std.expand_as(batch["inputs"]).clone()
        if model.uses_standing_height:
            scale[..., 0] = scale[..., 0] * batch["standing_height"]
        batch = dict(batch)
        batch["inputs"] = batch["inputs"] + a.input_noise * scale * torch.randn(
            batch["inputs"].shape, generator=gen)
    if a.mirror > 0:
        batch = D.mirror(batch, torch.rand(n, generator=gen) < a.mirror)
    if a.standing_height_jitter > 0:
        batch = dict(batch)
        batch["standing_height"] = batch["standing_height"] * (
            1.0 + a.standing_height_jitter * torch.randn(n, 1, generator=gen))
    if model.uses_body and a.default_body > 0:
        batch = dict(batch)
        plain = torch.rand(n, 1, generator=gen) < a.default_body
        batch["body"] = torch.where(plain, D.DEFAULT_BODY, batch["body"])
    return batch


def run(config_path: str | Path | None = None, overrides: dict | None = None,
        resume: bool = False, step_callback=None, split_file: Path | str = SPLIT_FILE,
        quiet: bool = False) -> dict:
    """Train as ``config_path`` (+ dotted-key ``overrides``) says; returns a summary.

    step_callback(global_step, loss) is called after every optimiser step (tests use it).
    Raises KeyboardInterrupt after saving ``last.pt`` when interrupted.
    """
    settings = load_settings(config_path, overrides)
    world = init_world()
    if settings.threads > 0:
        torch.set_num_threads(settings.threads)
    say = (lambda *a, **k: print(*a, **k, flush=True)) if world.main and not quiet else (
        lambda *a, **k: None)
    data_dir, out = resolve_dirs(settings)
    last_path, best_path = out / "last.pt", out / "best.pt"

    ckpt = None
    if resume:
        if not last_path.exists():
            raise FileNotFoundError(f"{last_path}: nothing to resume (train without --resume)")
        ckpt = load_checkpoint(last_path)
        # Filled with defaults first: a key added since means what the run did without it.
        diff = _config_diff(config.to_dict(from_plain(ckpt["config"], str(last_path))),
                            config.to_dict(settings))
        if diff:
            raise config.ConfigError(f"{last_path}: --resume with a different config: "
                                     + "; ".join(diff))
        if ckpt.get("complete") and ckpt["epoch"] >= settings.epochs:
            say(f"{last_path}: already trained {ckpt['epoch']} epochs; nothing to do")
            return dict(ckpt.get("summary", {}), step_losses=[])

    manifest = D.read_manifest(data_dir)
    heading = manifest.get("heading", bodyframe.DEFAULT_HEADING)
    if ckpt is not None and ckpt.get("heading", bodyframe.DEFAULT_HEADING) != heading:
        raise config.ConfigError(f"{last_path}: --resume on shards of another heading "
                                 f"(eq. 9): trained on {ckpt.get('heading', 'forward')!r}, "
                                 f"{data_dir} has {heading!r}")
    stored = [int(f) for f in manifest["window_offsets"]]
    offsets = used_offsets(stored, settings.spec, settings.window_offsets)
    train_set = D.load_windows(data_dir, settings.train_parts, offsets, "training",
                               settings.sources, split_file)
    val_set = D.load_windows(data_dir, settings.val_parts, offsets, "validation (model "
                             "selection)", settings.sources, split_file)

    torch.manual_seed(settings.seed)
    model = build_model(settings, stored)
    if ckpt is None:
        mean, std = D.normalization(model.features, train_set)   # training set only
        model.set_normalization(mean, std)
        if model.uses_body:
            model.set_body_normalization(*D.body_normalization(train_set))
    else:
        # With ema_decay, model_state holds the average and train_state the trained weights.
        model.load_state_dict(ckpt.get("train_state", ckpt["model_state"]))
    average = WeightAverage(model, settings.ema_decay) if settings.ema_decay > 0 else None
    if average is not None and ckpt is not None:
        average.model.load_state_dict(ckpt["model_state"])
    kept = average.model if average is not None else model     # validated, saved, exported
    net = DistributedDataParallel(model) if world.distributed else model
    opt = torch.optim.Adam(model.parameters(), lr=settings.lr,
                           weight_decay=settings.weight_decay)
    if ckpt is not None:
        opt.load_state_dict(ckpt["optimizer_state"])

    sampler: DistributedSampler | WeightedEpochSampler
    if settings.sampling.uniform:
        sampler = DistributedSampler(_Len(len(train_set)), num_replicas=world.size,
                                     rank=world.rank, shuffle=True, seed=settings.seed)
    else:
        sampler = WeightedEpochSampler(
            D.sampling_weights(train_set, settings.sampling.source_power,
                               settings.sampling.low_pose_weight),
            world.size, world.rank, settings.seed)
    batches = BatchSampler(sampler, settings.batch_size, drop_last=False)
    steps_per_epoch = len(batches)
    total_steps = settings.epochs * steps_per_epoch
    if settings.max_steps > 0:
        total_steps = min(total_steps, settings.max_steps)

    start_epoch = ckpt["epoch"] if ckpt else 0
    skip = ckpt["step_in_epoch"] if ckpt else 0
    global_step = ckpt["global_step"] if ckpt else 0
    best = ckpt["best"] if ckpt else {"mpjpe_mm": float("inf"), "epoch": -1}
    history: list = list(ckpt["history"]) if ckpt else []
    data_summary = {"data_dir": str(data_dir), "manifest_fingerprint": manifest.get("fingerprint"),
                    "noise": manifest.get("noise"), "synth_seed": manifest.get("seed"),
                    "rate_hz": manifest.get("rate_hz"), "train": train_set.summary(),
                    "val": val_set.summary()}

    say(f"{settings.variant}: {count_parameters(model):,} parameters, window {offsets}, "
        f"train {len(train_set):,} windows ({len(train_set.takes)} takes), "
        f"val {len(val_set):,} windows, {world.size} process(es), "
        f"{torch.get_num_threads()} thread(s) each -> {out}")

    def make_ckpt(epoch: int, step_in_epoch: int, complete: bool) -> dict:
        return {"format": CHECKPOINT_FORMAT, "config": config.to_dict(settings),
                "variant": settings.variant, "window_offsets": offsets,
                "stored_window_offsets": stored, "rate_hz": manifest.get("rate_hz"),
                "feature_names": list(bodyframe.INPUT_NAMES),
                "joints": list(skeleton.JOINTS), "sites": list(skeleton.SENSOR_SITES),
                "uses_standing_height": model.uses_standing_height,
                "heading": heading,
                "normalization": {"mean": model.in_mean.tolist(), "std": model.in_std.tolist()},
                "model_state": kept.state_dict(), "optimizer_state": opt.state_dict(),
                **({"train_state": model.state_dict()} if average is not None else {}),
                "epoch": epoch, "step_in_epoch": step_in_epoch, "global_step": global_step,
                "best": best, "history": history, "data": data_summary,
                "complete": complete, "torch_version": str(torch.__version__),
                "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}

    step_losses: list[tuple[int, float]] = []
    gen = torch.Generator()
    windows_done, train_time = 0, 0.0
    stopped = False
    model.train()
    with _StopFlag() as stop:
        epoch = start_epoch
        while epoch < settings.epochs and global_step < total_steps:
            sampler.set_epoch(epoch)
            bar = progress(total=steps_per_epoch, initial=skip, desc=f"epoch {epoch + 1}",
                           unit="batch", disable=not world.main or quiet,
                           leave=False)
            ep_loss, ep_n, ep_windows, t_epoch = 0.0, 0, 0, 0.0
            step_in_epoch = 0
            for step_in_epoch, idx in enumerate(batches):
                if step_in_epoch < skip:
                    continue
                t0 = time.perf_counter()
                seed = _step_seed(settings.seed, epoch, step_in_epoch, world.rank)
                gen.manual_seed(seed)
                torch.manual_seed(seed)
                b = _augment(train_set.batch(torch.as_tensor(idx)), settings, gen, model)
                for g in opt.param_groups:
                    g["lr"] = lr_at(global_step, total_steps, settings)
                pred = net(*model_inputs(model, b))
                loss, _ = losses(pred, b, settings)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if settings.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), settings.grad_clip)
                opt.step()
                global_step += 1
                if average is not None:
                    average.update(model, global_step)
                dt = time.perf_counter() - t0
                t_epoch += dt
                ep_windows += len(idx)
                lv = loss.item()
                ep_loss += lv
                ep_n += 1
                step_losses.append((global_step, lv))
                bar.update()
                if ep_n % 10 == 0:
                    bar.set_postfix(loss=f"{lv:.4f}",
                                    win_s=f"{ep_windows * world.size / t_epoch:.0f}")
                if step_callback is not None:
                    step_callback(global_step, lv)
                flag = torch.tensor([1.0 if stop.requested else 0.0])
                if world.distributed:
                    _all_sum(flag, world)
                if float(flag) > 0 or global_step >= total_steps:
                    stopped = float(flag) > 0
                    break
            bar.close()
            skip = 0
            windows_done += ep_windows * world.size
            train_time += t_epoch
            finished_epoch = not stopped and step_in_epoch + 1 >= steps_per_epoch
            if not finished_epoch:
                # interrupted, or max_steps reached mid-epoch: resume at the next batch
                if world.main:
                    atomic_save(make_ckpt(epoch, step_in_epoch + 1, False), last_path)
                say(f"saved {last_path} at epoch {epoch + 1}, step {step_in_epoch + 1}/"
                    f"{steps_per_epoch}" + ("; resume with --resume" if stopped else ""))
                break
            val = validate(kept, val_set, settings, world)
            trained = validate(model, val_set, settings, world) if average is not None \
                else None
            throughput = ep_windows * world.size / max(t_epoch, 1e-9)
            rec = {"epoch": epoch + 1, "step": global_step,
                   "train_loss": ep_loss / max(ep_n, 1), "val": val,
                   "train_windows_per_s": throughput, "lr": lr_at(global_step, total_steps,
                                                                  settings)}
            if trained is not None:
                rec["val_trained"] = trained
            history.append(rec)
            key = SELECT_KEYS[settings.select_by]
            score = val.get(key, float("inf"))
            improved = score < best.get("score", best["mpjpe_mm"])
            if improved:
                best = {"mpjpe_mm": val["mpjpe_mm"], "angle_deg": val.get("angle_deg"),
                        "epoch": epoch + 1, "select_by": settings.select_by, "score": score}
            epoch += 1
            if world.main:
                c = make_ckpt(epoch, 0, epoch >= settings.epochs)
                if improved:
                    atomic_save(c, best_path)
                atomic_save(c, last_path)
            low = val["low_pose"].get("mpjpe_mm")
            labs = "  ".join(f"{k} {v['mpjpe_mm']:.1f}" for k, v in val["by_lab"].items()
                             if v["windows"])
            say(f"epoch {epoch}/{settings.epochs}  loss {rec['train_loss']:.5f}  "
                f"val MPJPE {val.get('mpjpe_mm', float('nan')):.1f} mm"
                f" (lab mean {val.get('lab_mean_mpjpe_mm', float('nan')):.1f}: {labs})"
                + (f" (low poses {low:.1f})" if low is not None else "")
                + f"  angle {val.get('angle_deg', float('nan')):.1f} deg  "
                + (f"(trained weights: lab mean {trained.get('lab_mean_mpjpe_mm', math.nan):.1f}"
                   f", angle {trained.get('angle_deg', math.nan):.1f})  " if trained else "")
                + f"{throughput:,.0f} windows/s" + ("  *best" if improved else ""))
    summary = {"variant": settings.variant, "out_dir": str(out), "last": str(last_path),
               "best": str(best_path), "best_val": best, "epochs_done": epoch,
               "global_step": global_step, "train_windows_per_s":
               windows_done / train_time if train_time > 0 else 0.0,
               "history": history, "step_losses": step_losses, "world_size": world.size,
               "rank": world.rank,
               "interrupted": stopped}
    if stopped:
        raise KeyboardInterrupt
    if world.main and history:
        say(f"best val MPJPE {best['mpjpe_mm']:.1f} mm at epoch {best['epoch']}; "
            f"training throughput {summary['train_windows_per_s']:,.0f} windows/s -> {best_path}")
    return summary


def parse_set(values: list[str] | None) -> dict:
    """``KEY=VALUE`` pairs (VALUE as YAML: numbers, lists, true/false) -> overrides."""
    import yaml

    out = {}
    for item in values or []:
        if "=" not in item:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def main(argv: list[str] | None = None) -> int:
    """The `fusion-poser train` arguments, for torchrun (``-m fusion_poser_ros.model.train``)."""
    from ..cli import run_command
    from .commands import cmd_train, train_arguments

    ap = train_arguments(argparse.ArgumentParser(prog="python -m fusion_poser_ros.model.train",
                                                 description=__doc__.split("\n")[0]))
    ap.add_argument("--debug", action="store_true", help="print the traceback of an error too")
    args = ap.parse_args(argv)
    return run_command(cmd_train, args, "fusion-poser train", args.debug)  # cli's policy


if __name__ == "__main__":
    sys.exit(main())
