"""`fusion-poser eval`: takes -> virtual sensors -> streaming Estimator -> metrics -> report.

``evaluate(EvalOptions(...))`` selects the takes and runs them (``runner``: the per-take
work, its cache and the process pool), assembles the metrics.json document (``summary``)
and writes report.md (``markdown``) and the plots (``plots``). A model whose contract
does not fit the estimator settings is refused once, before any take runs.

Report files in ``<out>``: ``report.md`` (per-source tables with their unweighted mean,
the frame-weighted figures and the model's metadata), ``metrics.json`` (every number:
source_mean, per_source, per_source_low_pose, overall, low_pose, per-joint errors,
latency, per take, failures) and the PNG plots of ``plots.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..atomic import write_atomic
from ..config import to_dict
from ..paths import out_dir
from ..runtime import settings as est_settings
from .markdown import OVERALL_LABEL, fmt, markdown, sources
from .runner import (  # noqa: F401 - the eval API, re-exported
    EvalConfig,
    check_model_fits,
    fingerprint,
    read_cache,
    run_takes,
    select_refs,
    session_standing_heights,
    snapshot_frames,
)
from .summary import TakeResult, build_report, build_results, model_summary  # noqa: F401

# --user-bones: the configured bones, each take's own (a bone file), the lengths a tape
# gives of them (skeleton.bone_lengths)
USER_BONES = ("config", "take", "tape")


@dataclass
class EvalOptions:
    """One evaluation: what to run and where the report goes (``fusion-poser eval``'s
    options; ``add_arguments`` says what each one means)."""

    model: Path
    split: str | None = "test"            # None: every take (with ``data``)
    noise: str = "realistic"
    out: Path | None = None               # None: ``default_out``
    data: Path | None = None              # None: the shared data
    joint_map: Path | None = None
    limit: int | None = None
    takes: list[str] | None = None
    standing: str = "session"             # session | take
    seed: int = 0
    jobs: int = 1
    plots: bool = True
    synth_config: Path | None = None
    estimator_config: Path | None = None
    json_path: Path | None = None         # a copy of metrics.json
    bones: dict[str, float] | None = None  # every take on other bones (body_shape factors)
    user_bones: str = "config"            # the rigid skeleton's bones: config | take | tape
    blank: tuple[str, ...] = ()           # input groups held neutral (input_blanking)
    quiet: bool = False


def bone_factors(bones: dict[str, float] | None) -> tuple[tuple[str, float], ...]:
    """Checked, sorted (group, factor) pairs of ``--bones``."""
    from ..synth.body_shape import joint_scales

    if not bones:
        return ()
    joint_scales(bones)                          # names the unknown groups
    for k, v in bones.items():
        if not 0.5 <= v <= 2.0:
            raise ValueError(f"--bones {k}={v}: a factor between 0.5 and 2")
    return tuple(sorted((k, float(v)) for k, v in bones.items()))


def blank_groups(groups) -> tuple[str, ...]:
    """Checked ``--blank`` groups, in the order given (an unknown one: ValueError naming it)."""
    from ..runtime.input_blanking import InputBlanking

    return InputBlanking(tuple(groups)).groups


def parse_bones(text: str | None) -> dict[str, float] | None:
    """``legs=1.12,arms=1.15`` -> {"legs": 1.12, "arms": 1.15}."""
    if not text:
        return None
    out = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"--bones {item!r}: expected GROUP=FACTOR, e.g. legs=1.12")
    return out


def default_out(model: Path, what: str, noise: str) -> Path:
    return out_dir() / "eval" / f"{Path(model).stem}_{what}_{noise}"


def evaluate(options: EvalOptions) -> dict:
    """Run the evaluation and write the report; returns the metrics.json document."""
    from ..synth.settings import load_settings

    o = options
    t0 = time.monotonic()
    model = Path(o.model)
    if not model.is_file():
        raise FileNotFoundError(f"model {model} not found")
    load_settings(o.synth_config).profile(o.noise)      # refuse an unknown profile early
    what = (o.split or "all") if o.data is None else f"{Path(o.data).name.split('.')[0]}" + (
        f"_{o.split}" if o.split else "")
    out = Path(o.out) if o.out is not None else default_out(model, what, o.noise)
    cfg = EvalConfig(model=str(model), noise=o.noise, seed=o.seed,
                     synth_config=str(o.synth_config) if o.synth_config else None,
                     estimator_config=str(o.estimator_config) if o.estimator_config else None,
                     joint_map=str(o.joint_map) if o.joint_map else None,
                     bones=bone_factors(o.bones), user_bones=o.user_bones,
                     blank=blank_groups(o.blank))
    info = {"model": model_summary(model)}          # also refuses a file without metadata
    check_model_fits(cfg)                           # once, not once per take
    refs = select_refs(o.split, o.data, o.limit, o.takes)
    if not refs:
        raise ValueError(f"no takes to evaluate ({'split ' + o.split if o.split else ''}"
                         f"{' in ' + str(o.data) if o.data else ''})")
    if o.user_bones not in USER_BONES:
        raise ValueError(f"user_bones must be one of {', '.join(USER_BONES)}, got "
                         f"{o.user_bones!r}")
    if o.standing not in ("session", "take"):
        raise ValueError(f"standing must be 'session' or 'take', got {o.standing!r}")
    if o.standing == "session":
        cfg = dataclasses.replace(cfg, standing_heights=session_standing_heights(refs, cfg,
                                                                                 o.quiet))
    raw, failures, resumed = run_takes(refs, cfg, out, jobs=o.jobs, quiet=o.quiet)
    results = build_results(raw)
    info["eval"] = {
        "what": f"{o.data if o.data is not None else 'the shared data'}"
                + (f", split {o.split}" if o.split else ""),
        "split": o.split, "data": str(o.data) if o.data is not None else None,
        "noise": o.noise, "seed": o.seed, "limit": o.limit, "takes": len(results),
        "takes_selected": len(refs), "out": str(out), "resumed": resumed,
        "failed": len(failures), "calibrate": cfg.calibrate, "stamps": cfg.stamps,
        "fingerprint": fingerprint(cfg), "standing": o.standing,
        "bones": dict(cfg.bones), "user_bones": cfg.user_bones, "blank": list(cfg.blank),
        # Which estimator produced these figures, as read (an ``extends`` chain resolved):
        # the skeleton mode and the filter change every number, so a report says them.
        "estimator_config": str(o.estimator_config or est_settings.DEFAULT_PATH),
        "estimator_settings": to_dict(est_settings.load_estimator_settings(o.estimator_config)),
        "standing_heights_m": dict(cfg.standing_heights),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
        "elapsed_s": time.monotonic() - t0,
    }
    doc = build_report(results, failures, info)
    written = {}
    if o.plots and results:
        from . import plots as P

        written = P.write_all(results, doc, out)
    doc["plots"] = written
    text = json.dumps(doc, indent=1, default=float, allow_nan=False)
    write_atomic(out / "metrics.json", text)
    if o.json_path is not None:
        write_atomic(Path(o.json_path), text)
    write_atomic(out / "report.md", markdown(doc, written))
    return doc


def summary_text(doc: dict) -> str:
    """The figures `fusion-poser eval` prints: the mean over sources, each source with its
    low poses, then the frame-weighted overall and low poses."""
    def figures(g: dict) -> str:
        return (f"MPJPE {fmt(g.get('mpjpe_mm'))} mm  angle {fmt(g.get('angle_deg'))} deg  "
                f"root {fmt(g.get('root_cm'))} cm")

    sm = doc["source_mean"]
    low = doc["per_source_low_pose"]
    lines = [f"{doc['eval']['takes']} takes; mean over sources, unweighted "
             f"({', '.join(sm['sources'])}): {figures(sm)}; low pose {figures(sm['low_pose'])}"]
    for src in sources(doc["per_source"]):
        g = doc["per_source"][src]
        lp = low.get(src, {})
        lines.append(f"  {src:7s} {g['takes']:4d} takes  {figures(g)}; low pose "
                     f"{lp.get('frames', 0)} frames  {figures(lp)}")
    o = doc["overall"]
    lines.append(f"{OVERALL_LABEL}, {o['frames']} frames: {figures(o)}, global MPJPE "
                 f"{fmt(o['global_mpjpe_mm'])} mm, jitter {fmt(o['jitter']['prediction'])} "
                 f"(truth {fmt(o['jitter']['truth'])}) m/s^3")
    lp = doc["low_pose"]
    lines.append(f"  low pose {lp['frames']} frames  {figures(lp)}")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--model", type=Path, required=True, help="exported ONNX model")
    p.add_argument("--split", default="test", choices=("train", "val", "test", "all"),
                   help="part of the official split (default test; 'all' with --data: "
                        "every take found)")
    p.add_argument("--noise", default="realistic", help="sensor error profile (synth.yaml)")
    p.add_argument("--out", type=Path, help="report folder (default "
                   "out/eval/<model stem>_<split>_<noise>/)")
    p.add_argument("--json", type=Path, help="also write metrics.json to this file")
    p.add_argument("--data", type=Path, help="a mocap file, folder or archive instead of "
                   "the shared data (with the shared data's takes, --split still applies)")
    p.add_argument("--joint-map", type=Path, help="YAML joint map for a skeleton without "
                   "preset")
    p.add_argument("--limit", type=int, help="only N takes, spread over the sorted list")
    p.add_argument("--standing", choices=("session", "take"), default="session",
                   help="user's standing height: per person over the session's takes "
                        "(default) or from each take's first second")
    p.add_argument("--take", action="append", dest="takes", metavar="ID",
                   help="only this take id (e.g. cmu/amc/13_30); repeatable")
    p.add_argument("--seed", type=int, default=0, help="noise seed (per take)")
    p.add_argument("--jobs", type=int, default=1, help="parallel processes over takes")
    p.add_argument("--config", type=Path, help="synthesis settings (default "
                   "config/synth.yaml)")
    p.add_argument("--estimator-config", type=Path, help="estimator settings (default "
                   "config/estimator.yaml)")
    p.add_argument("--no-plots", action="store_true", help="numbers only")
    p.add_argument("--bones", metavar="GROUP=F,...", help="every take on other bones: "
                   "factors of size, legs, feet, hips, torso, head, shoulders, arms "
                   "(e.g. legs=1.12): error growth for other body proportions")
    p.add_argument("--blank", metavar="GROUP,...", help="hold these network inputs "
                   "neutral: head_height, orientations, accelerations, a site (head, "
                   "pelvis, left_wrist, ...) or SITE.orientation / SITE.acceleration: what "
                   "the network gets from each input")
    p.add_argument("--user-bones", choices=USER_BONES, default="config",
                   help="bones of the rigid skeleton: as the estimator config says "
                   "(skeleton.bones: measured at calibration), each take's own (a user "
                   "with a bone file), or the lengths a tape gives of each take's bones "
                   "set onto the configured ones (skeleton.bone_lengths)")
    return p


def run_args(args: argparse.Namespace) -> int:
    split = None if args.split == "all" else args.split
    if args.data is None and split is None:
        raise SystemExit("--split all needs --data")
    options = EvalOptions(
        model=args.model, split=split, noise=args.noise, out=args.out, data=args.data,
        joint_map=args.joint_map, limit=args.limit, takes=args.takes, standing=args.standing,
        seed=args.seed, jobs=args.jobs, plots=not args.no_plots, synth_config=args.config,
        estimator_config=args.estimator_config, json_path=args.json,
        user_bones=args.user_bones,
        blank=tuple(g.strip() for g in (args.blank or "").split(",") if g.strip()))
    try:
        options.bones = parse_bones(args.bones)
        doc = evaluate(options)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(summary_text(doc))
    print(f"report: {doc['eval']['out']}/report.md")
    if doc["failures"]:
        print(f"{len(doc['failures'])} take(s) failed and were skipped (listed in the report)",
              file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    p = add_arguments(argparse.ArgumentParser(prog="fusion-poser eval", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter))
    return run_args(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
