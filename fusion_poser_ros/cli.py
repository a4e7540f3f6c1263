"""`fusion-poser <command>`: the project's command line.

Errors, one policy for every command (``run_command``): a user's mistake (a bad config
key or type, a missing or malformed file, a refused checkpoint; ``USER_ERRORS`` or a
``SystemExit`` with a message) prints one line ``fusion-poser <command>: <message>`` and
exits 2; ``--debug`` (anywhere on the line) adds the traceback. Any other exception is a
bug and keeps its traceback. Commands raise; they do not print their own errors.
"""

from __future__ import annotations

import argparse
import json
import sys
import tarfile
import traceback
import zipfile
from collections.abc import Callable
from pathlib import Path

from .atomic import write_atomic
from .paths import data_dir, out_dir

# What a user's mistake raises (the project's errors are ValueError subclasses naming the
# file, key or topic): one line and exit 2. Anything else is a bug and keeps its traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (
    ValueError, OSError, zipfile.BadZipFile, tarfile.TarError, EOFError)
USAGE_ERROR = 2


def is_user_error(e: BaseException) -> bool:
    # A text that cannot be encoded or decoded is our bug (names are escaped for printing).
    return isinstance(e, USER_ERRORS) and not isinstance(e, UnicodeError)


def printable(text: str) -> str:
    """``text`` safe to print: the undecodable bytes of a file name (os.fsdecode's
    surrogate escapes) as ``\\xNN``."""
    from .mocap.sources import printable_name

    return printable_name(text)


def run_command(func: Callable[[argparse.Namespace], int | None], args: argparse.Namespace,
                prog: str, debug: bool = False) -> int:
    """The one error policy of every command: a user error (``is_user_error``, or a
    ``SystemExit`` carrying a message) prints ``prog: message`` on one line and returns 2;
    ``debug`` prints the traceback too. Other exceptions propagate (tracebacks for bugs)."""
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted; finished work is kept, run again to resume", file=sys.stderr)
        return 130
    except SystemExit as e:
        if not isinstance(e.code, str):
            raise
        error: BaseException = e
        message = e.code
    except Exception as e:
        if not is_user_error(e):
            raise
        error, message = e, str(e) or type(e).__name__
    if debug:
        traceback.print_exception(error)
    print(f"{prog}: {printable(message)}", file=sys.stderr)
    return USAGE_ERROR


def _add_debug_flag(parser: argparse.ArgumentParser) -> None:
    """``--debug`` on every (sub)command, so it goes anywhere on the line; SUPPRESS keeps
    a subcommand from resetting a ``--debug`` given before it."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                child.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                                   help="print the traceback of an error too")
                _add_debug_flag(child)


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("paths", nargs="*", type=Path,
                   help="mocap files, folders or archives (default: all shared data)")
    p.add_argument("--joint-map", type=Path, help="YAML joint map for a skeleton without preset")


def _data_paths(args: argparse.Namespace) -> list[Path]:
    if args.paths:
        return list(args.paths)
    from .mocap.sources import SHARED_CONTAINERS

    d = data_dir()
    return [d / where for where in SHARED_CONTAINERS.values()]


def cmd_check(args: argparse.Namespace) -> int:
    """Load every take, run the anatomical sanity checks, report per take and per source."""
    from .mocap import sanity
    from .mocap.retarget import JointMap
    from .mocap.sources import discover, load_take
    from .progress import progress

    jmap = JointMap.from_yaml(args.joint_map) if args.joint_map else None
    refs = [r for p in _data_paths(args) for r in discover(p)]
    reports, failures = [], []
    for ref in progress(refs, desc="check", unit="take"):
        try:
            reports.append(sanity.check(load_take(ref, jmap)))
        except Exception as e:  # one bad file is reported and skipped, never silently
            failures.append({"take_id": ref.take_id, "error": str(e)})
            print(f"error: {e}", file=sys.stderr)
    summary = sanity.summarise(reports)
    for src, s in summary.items():
        print(f"{src:8s} takes {s['takes']:5d}  problems {s['with_problems']:3d}  "
              f"known data quirks {s['known_quirks']:3d}  "
              f"worst bone stretch {s['worst_stretch_mm']:.2f} mm  retarget error mean "
              f"{s['mean_retarget_mm']:.1f} / worst {s['worst_retarget_mm']:.1f} mm")
    for r in reports:
        if not r.ok:
            note = f"  [known: {r.known_quirk}]" if r.known_quirk else "  [PROBLEM]"
            print(f"  {r.take_id}: {'; '.join(r.problems)}{note}")
    if args.json:
        _write_json(args.json, {"summary": summary, "failures": failures,
                                "takes": [r.as_dict() for r in reports]})
    return 1 if failures or any(not r.acceptable for r in reports) else 0


def cmd_split(args: argparse.Namespace) -> int:
    from .mocap.sources import discover
    from .split import SPLIT_FILE, part_by_rule, write_split

    ids = [r.take_id for p in _data_paths(args) for r in discover(p)]
    counts: dict[str, int] = {}
    for t in ids:
        counts[part_by_rule(t)] = counts.get(part_by_rule(t), 0) + 1
    print(" ".join(f"{k}={v}" for k, v in sorted(counts.items())))
    if args.write:
        write_split(ids)
        print(f"wrote {SPLIT_FILE}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from .mocap.retarget import JointMap
    from .mocap.sources import resolve_take
    from .render import render_take_frame

    take = resolve_take(args.take, JointMap.from_yaml(args.joint_map) if args.joint_map else None)
    out = render_take_frame(take, args.frame, args.out, config=args.config)
    print(f"wrote {printable(str(out))}")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    if args.bag is not None:      # one take as a bag (ros/bags/commands.py)
        from .ros.bags.commands import cmd_synth_bag

        return cmd_synth_bag(args)
    from .mocap.retarget import JointMap
    from .split import PARTS
    from .synth.shards import synthesize_shards

    parts = tuple(args.parts.split(","))
    unknown = sorted(set(parts) - {*PARTS, "user"})
    if unknown:
        raise SystemExit(f"--parts: unknown part(s) {', '.join(unknown)} (parts: "
                         f"{', '.join((*PARTS, 'user'))})")
    if args.joint_map:
        JointMap.from_yaml(args.joint_map)   # a bad map refuses the run, not each take
    manifest = synthesize_shards(
        _data_paths(args), out=args.out, config_path=args.config, noise=args.noise,
        parts=parts, jobs=args.jobs, seed=args.seed,
        limit=args.limit, joint_map=args.joint_map, body_shapes=args.body_shapes,
    )
    print(f"{manifest['totals']['takes']} takes, {manifest['totals']['windows']} windows "
          f"in {manifest['elapsed_s']:.0f} s -> {args.out}")
    return 1 if manifest["failures"] else 0


DEMO_TAKE = "cmu/amc/13_30"   # held-out test subject: jumping jacks, twists, squats, jog


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: the held-out demo take played as live sensors to the estimator node over
    DDS (loopback), recorded to an MCAP bag, with a report against the ground truth."""
    from .ros import demo

    out = Path(args.out)
    from .cpu_load import CpuLoad

    with CpuLoad(args.load):
        doc = demo.run(out, take=args.take, noise=args.noise, seed=args.seed,
                       bag=not args.no_bag, teleop=args.teleop, vmc=args.vmc, bvh=args.bvh,
                       estimator_config=args.estimator_config)
    doc_load = f", beside {args.load} CPU burner(s)" if args.load else ""
    live, off = doc["live"], doc["offline_same_samples"]
    nan = float("nan")
    print(f"live over DDS: MPJPE {live.get('mpjpe_mm', nan):.1f} mm, root "
          f"{live.get('root_cm', nan):.1f} cm, {live.get('frames', 0)} poses; same samples "
          f"offline: MPJPE {off.get('mpjpe_mm', nan):.1f} mm, root "
          f"{off.get('root_cm', nan):.1f} cm")
    same = doc["same_frames"]
    print(f"on the {same['live'].get('frames', 0)} frames both have: live MPJPE "
          f"{same['live'].get('mpjpe_mm', nan):.1f} mm, offline "
          f"{same['offline'].get('mpjpe_mm', nan):.1f} mm (live only: {same['live_only']} "
          f"frames, the take's end; offline only: {same['offline_only']})")
    p = doc["processing_ms"]
    print(f"processing latency p50 {p['p50']:.2f} ms, p99 {p['p99']:.2f} ms "
          f"(+ {doc['lookahead_ms']:.0f} ms lookahead){doc_load}")
    age = doc["pose_age_on_arrival_ms"]
    states = ", ".join(f"{v} {k}" for k, v in sorted(doc["states"].items()))
    live_states, off_states = (", ".join(f"{v} {k}" for k, v in sorted(doc[key].items()))
                               for key in ("states_before_the_end",
                                           "states_offline_same_samples"))
    print(f"pose age on arrival p50 {age['p50']:.0f} ms, p99 {age['p99']:.0f} ms (with the "
          f"take's end {doc['pose_age_with_the_end_ms']['p99']:.0f} ms); poses: {states}; "
          f"without the last {demo.END_S:g} s: {live_states} (offline, same samples: "
          f"{off_states})")
    print(f"wrote {out / 'report.md'}, {out / 'skeletons.png'}"
          + (f", {doc['bag']}" if doc["bag"] else ""))
    return 0 if live.get("frames", 0) else 1


def _write_json(path: Path, obj) -> None:
    write_atomic(path, json.dumps(obj, indent=1, default=float))


def main(argv: list[str] | None = None) -> int:
    from .config import CONFIG_DIR

    argv = sys.argv[1:] if argv is None else list(argv)
    first = 1 if argv[:1] == ["--debug"] else 0
    if argv[first:first + 1] == ["live"]:   # its own parser: argparse cannot pass options
        from .ros.live import main as live_main

        live_argv = [a for a in argv[first + 1:] if a != "--debug"]
        return run_command(lambda _: live_main(live_argv), argparse.Namespace(),
                           "fusion-poser live", "--debug" in argv)
    ap = argparse.ArgumentParser(prog="fusion-poser", description=__doc__)
    ap.add_argument("--debug", action="store_true",
                    help="print the traceback of an error too (any command)")
    sub = ap.add_subparsers(dest="command", required=True)
    synth_cfg = CONFIG_DIR / "synth.yaml"

    p = sub.add_parser("check", help="load takes and run anatomical sanity checks")
    _add_data_args(p)
    p.add_argument("--json", type=Path, help="write every figure to this JSON file")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("split", help="show (or --write) the official split of the data")
    _add_data_args(p)
    p.add_argument("--write", action="store_true", help="rewrite config/split.tsv")
    p.set_defaults(func=cmd_split)

    p = sub.add_parser("show", help="draw a retargeted frame and its six virtual sensors")
    p.add_argument("take", help="a mocap file or a take id such as cmu/amc/13_30")
    p.add_argument("--frame", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("take.png"))
    p.add_argument("--joint-map", type=Path)
    p.add_argument("--config", type=Path, default=synth_cfg)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("synth", help="virtual sensor streams -> windowed training shards")
    _add_data_args(p)
    p.add_argument("--out", type=Path, default=out_dir() / "shards")
    p.add_argument("--config", type=Path, default=synth_cfg)
    p.add_argument("--noise", default="realistic", help="sensor error profile")
    p.add_argument("--parts", default="train,val,test")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--limit", type=int, default=None, help="only the first N takes (a sample)")
    p.add_argument("--body-shapes", type=int, default=None, metavar="N",
                   help="N more shards of each training take, each on a random body "
                        "(config body_shapes; default: the config's)")
    from .ros.bags.commands import add_bag_parser, add_synth_bag_arguments

    add_synth_bag_arguments(p)
    p.set_defaults(func=cmd_synth)

    from .evaluation.commands import add_compare_parser, add_eval_parser
    from .model.commands import add_export_parser, add_train_parser

    add_train_parser(sub)
    add_export_parser(sub)
    add_eval_parser(sub)
    add_compare_parser(sub)
    add_bag_parser(sub)

    p = sub.add_parser("demo", help="the demo take as live sensors -> estimator node over DDS "
                       "-> MCAP bag and report")
    p.add_argument("--out", type=Path, default=out_dir() / "demo")
    p.add_argument("--take", default=DEMO_TAKE, help=f"take id or mocap file (default {DEMO_TAKE})")
    p.add_argument("--noise", default="realistic", help="noise profile (config/synth.yaml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-bag", action="store_true", help="do not record the MCAP bag")
    p.add_argument("--teleop", nargs="?", const="", metavar="CONFIG",
                   help="also publish teleop targets (engaged; CONFIG: a teleop YAML)")
    p.add_argument("--vmc", nargs="?", const="", metavar="CONFIG",
                   help="also stream the body over VMC (default config/vmc.yaml: "
                        "localhost:39539)")
    p.add_argument("--bvh", type=Path, metavar="OUT.bvh", help="write the body as BVH")
    p.add_argument("--estimator-config", type=Path, metavar="YAML",
                   help="estimator settings (default config/estimator.yaml, 200 ms lookahead; "
                        "config/estimator_low_latency.yaml: the live default, no lookahead)")
    p.add_argument("--load", type=int, default=0, metavar="N",
                   help="N CPU-burning processes beside the demo (a busy machine)")
    p.set_defaults(func=cmd_demo)

    sub.add_parser("live", help="the real rig from config/live.yaml: serial drivers + "
                   "estimator (fusion-poser live --help)")

    _add_debug_flag(ap)
    args = ap.parse_args(argv)
    prog = " ".join(["fusion-poser", args.command]
                    + ([args.bag_command] if getattr(args, "bag_command", None) else []))
    return run_command(args.func, args, prog, args.debug)


if __name__ == "__main__":
    sys.exit(main())
