"""CLI hooks for `fusion-poser train` and `fusion-poser export` (torch is imported lazily).

cli.py registers them:

    from .model.commands import add_export_parser, add_train_parser
    add_train_parser(sub)
    add_export_parser(sub)

so ``fusion-poser --help`` and every other command work without torch installed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..config import CONFIG_DIR

TORCH_MISSING = ("this command needs the training extra (torch, onnx): "
                 "pip install 'fusion_poser_ros[train]'")


def cmd_train(args: argparse.Namespace) -> int:
    try:
        from .train import parse_set, run
    except ImportError as e:
        raise SystemExit(f"{TORCH_MISSING} ({e})") from None
    overrides = parse_set(args.set)
    if args.variant:
        overrides["variant"] = args.variant
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    if args.out is not None:
        overrides["out_dir"] = str(args.out)
    if args.data is not None:
        overrides["data_dir"] = str(args.data)
    try:
        summary = run(args.config, overrides, resume=args.resume)
        import torch.distributed as dist

        if dist.is_initialized():
            # Every rank done before any tears gloo down: a rank that left first while
            # rank 0 still wrote its checkpoint was once aborted in teardown (CI).
            dist.barrier()
    except KeyboardInterrupt:
        print("interrupted; the checkpoint is saved: run the same command with --resume",
              file=sys.stderr)
        return 130
    finally:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()
    if args.json and summary.get("rank", 0) == 0:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({k: v for k, v in summary.items()
                                         if k != "step_losses"}, indent=1, default=str))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    try:
        from .export import export
    except ImportError as e:
        raise SystemExit(f"{TORCH_MISSING} ({e})") from None
    meta = export(args.checkpoint, args.out, half=args.half, int8=args.int8,
                  members=args.members)
    members = f" (an ensemble of {len(meta['ensemble'])})" if "ensemble" in meta else ""
    print(f"wrote {args.out}: variant {meta['variant']}{members}, window "
          f"{meta['window_offsets']} "
          f"at {meta['rate_hz']:g} Hz (lookahead {meta['lookahead_s'] * 1000:.0f} ms), "
          f"inputs {', '.join(meta['inputs'])}"
          + (f"; weights stored as {meta['weights_storage']}"
             if "weights_storage" in meta else ""))
    return 0


def train_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--config", type=Path, default=CONFIG_DIR / "train.yaml")
    p.add_argument("--resume", action="store_true", help="continue from <out>/last.pt")
    p.add_argument("--variant", help="fusion_poser, fc, conv_rnn, birnn, only_current, "
                                     "non_head, non_acc, dip, low_latency")
    p.add_argument("--epochs", type=int)
    p.add_argument("--out", type=Path, help="checkpoint folder (config out_dir)")
    p.add_argument("--data", type=Path, help="shard folder (config data_dir)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a config key, e.g. --set model.rnn_hidden=64 (repeatable)")
    p.add_argument("--json", type=Path, help="write the training summary to this file")
    p.set_defaults(func=cmd_train)
    return p


def add_train_parser(sub) -> argparse.ArgumentParser:
    """`fusion-poser train`; under torchrun: torchrun --nproc_per_node=2 -m
    fusion_poser_ros.model.train --config config/train.yaml (same arguments)."""
    return train_arguments(sub.add_parser(
        "train", help="train the network on shards (torchrun for several processes); "
                      "resumable with --resume"))


def _member_list(text: str) -> list[int]:
    try:
        members = [int(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected member numbers such as 0,2") from None
    if not members or min(members) < 0 or len(set(members)) != len(members):
        raise argparse.ArgumentTypeError(f"{text!r}: distinct member numbers >= 0")
    return members


def add_export_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("export", help="checkpoint -> ONNX model with metadata")
    p.add_argument("checkpoint", type=Path, nargs="+",
                   help="best.pt or last.pt of a training run, or a model exported by "
                        "this command (its networks are rebuilt); several: one model, "
                        "their mean (an ensemble)")
    p.add_argument("--out", type=Path, default=Path("model.onnx"))
    p.add_argument("--half", action="store_true",
                   help="store the weights as float16 (half the file; computed in float32)")
    p.add_argument("--int8", action="store_true",
                   help="the LSTMs' weights as int8 (ONNX Runtime dynamic quantisation: "
                        "faster live, per pose; the rest as --half says)")
    p.add_argument("--members", type=_member_list, metavar="I,J,...",
                   help="keep only these networks (0-based, in the order the sources list "
                        "them): e.g. one member of an exported ensemble on its own")
    p.set_defaults(func=cmd_export)
    return p
