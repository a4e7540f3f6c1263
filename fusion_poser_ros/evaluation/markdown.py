"""report.md of `fusion-poser eval`, from the metrics.json document (``summary``).

The headline is per source: each source's MPJPE, angle, root and low-pose figures, with
their unweighted mean first, since the frame-weighted overall is dominated by whichever
source has most frames. The frame-weighted figures follow, labelled as such.
"""

from __future__ import annotations

from pathlib import Path

from .summary import source_mean

SOURCE_ORDER = ("bandai", "cmu", "hdm05")
# The default model's goals and the paper's numbers (its own data), for context.
GOALS = {"mpjpe_mm": 40.0, "angle_deg": 10.0, "root_cm": 3.0}
PAPER = {"mpjpe_mm": 50.51, "angle_deg": 11.31, "root_cm": 9.41}
MEAN_LABEL = "**mean over sources** (unweighted)"
OVERALL_LABEL = "overall (frame-weighted)"


def fmt(v, digits: int = 1) -> str:
    """A figure for a table: '-' for a missing one."""
    return "-" if v is None else f"{v:.{digits}f}"


def sources(d: dict) -> list[str]:
    """The groups of ``d`` in report order (bandai, cmu, hdm05, then any other)."""
    return sorted(d, key=lambda s: (SOURCE_ORDER.index(s) if s in SOURCE_ORDER else 99, s))


def _row(name: str, g: dict) -> str:
    j = g["jitter"]
    return (f"| {name} | {g['takes']} | {g['frames']} | {fmt(g['mpjpe_mm'])} | "
            f"{fmt(g['angle_deg'])} | {fmt(g['root_cm'])} | {fmt(g['global_mpjpe_mm'])} | "
            f"{fmt(j['prediction'])} / {fmt(j['truth'])} |")


def source_table(doc: dict) -> list[str]:
    """The headline: the mean over sources, then one row per source, with low poses."""
    mean = doc.get("source_mean") or source_mean(doc["per_source"],
                                                 doc.get("per_source_low_pose"))
    low = doc.get("per_source_low_pose") or {}
    lines = ["| source | takes | frames | MPJPE (mm) | angle (deg) | root (cm) | "
             "low-pose frames | low-pose MPJPE (mm) | low-pose angle (deg) | "
             "low-pose root (cm) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def row(name, g, lp, takes, frames, low_frames):
        return (f"| {name} | {takes} | {frames} | {fmt(g['mpjpe_mm'])} | "
                f"{fmt(g['angle_deg'])} | {fmt(g['root_cm'])} | {low_frames} | "
                f"{fmt(lp.get('mpjpe_mm'))} | {fmt(lp.get('angle_deg'))} | "
                f"{fmt(lp.get('root_cm'))} |")

    names = sources(doc["per_source"])
    lines.append(row(MEAN_LABEL, mean, mean["low_pose"], f"{len(mean['sources'])} sources",
                     "-", "-"))
    for src in names:
        g = doc["per_source"][src]
        lp = low.get(src, {})
        lines.append(row(src, g, lp, g["takes"], g["frames"], lp.get("frames", "-")))
    return lines


def markdown(doc: dict, plots: dict[str, str]) -> str:
    m, e = doc["model"], doc["eval"]
    head = ("| group | takes | frames | MPJPE (mm) | angle (deg) | root (cm) | "
            "global MPJPE (mm) | jitter pred / truth (m/s^3) |")
    sep = "|---|---:|---:|---:|---:|---:|---:|---:|"
    lines = [
        f"# Evaluation: {Path(m['path']).name} on {e['what']}, noise `{e['noise']}`",
        "",
        f"Model: variant **{m['variant']}**, window {m['window_frames']} frames "
        f"{m['window_offsets']} at {m['rate_hz']:g} Hz, lookahead "
        f"{m['lookahead_s'] * 1000:.0f} ms, history {m['history_s'] * 1000:.0f} ms, inputs "
        f"{', '.join(m['inputs'])}; trained on {m['trained_on'] or 'unknown'} takes "
        f"(noise {m['training_noise']}, epochs {m['epochs']}).",
        "",
        f"{e['takes']} takes evaluated ({e['resumed']} from an earlier run), "
        f"{len(doc['failures'])} failed; seed {e['seed']}, calibration `{e['calibrate']}`, "
        f"stamps `{e['stamps']}`; {e['date']}, {e['elapsed_s']:.0f} s.",
        "",
        _estimator_line(e),
        "",
        "MPJPE and angle over the 15 evaluation joints in the body frame (posture); root: "
        "recovered vs recorded root in the tracking frame; global MPJPE: joints in the "
        "tracking frame after the whole streaming pipeline. Low pose: head less than 75 % "
        "of the person's standing height above the lower ankle.",
        "",
        "## Per source",
        "",
        "The mean over sources counts each source once (low poses: over the sources that "
        "have low-pose frames).",
        "",
        *source_table(doc),
        "",
        "## Frame-weighted",
        "",
        "Every frame counts once, so the source with most frames dominates "
        f"`{OVERALL_LABEL}`.",
        "",
        head, sep,
        _row("**overall**", doc["overall"]),
    ]
    for src in sources(doc["per_source"]):
        lines.append(_row(src, doc["per_source"][src]))
    lines.append(_row("**low pose**", doc["low_pose"]))
    for src in sources(doc["per_source_low_pose"]):
        g = doc["per_source_low_pose"][src]
        if g["frames"]:
            lines.append(_row(f"{src}, low pose", g))
    o = doc["overall"]
    lat = doc["latency_ms"]
    lines += [
        "",
        f"Against the goals of the default model and the paper (its own data), {OVERALL_LABEL}: "
        + "; ".join(f"{k} {fmt(o[k], 1)} (goal <= {GOALS[k]:g}, paper {PAPER[k]:g})"
                    for k in GOALS) + ".",
        "",
        f"Latency (lookahead + processing, per output): mean {fmt(lat['mean'])} ms, "
        f"p50 {fmt(lat['p50'])} ms, p99 {fmt(lat['p99'])} ms.",
        "",
    ]
    if plots:
        lines += ["## Plots", ""]
        for title, name in plots.items():
            lines += [f"### {title}", "", f"![{title}]({name})", ""]
    worst = sorted(doc["takes"], key=lambda t: -t["mpjpe_mm"])[:5]
    if worst:
        lines += ["## Worst takes (MPJPE)", "",
                  "| take | frames | low-pose frames | MPJPE (mm) | angle (deg) | root (cm) |",
                  "|---|---:|---:|---:|---:|---:|"]
        lines += [f"| {t['take_id']} | {t['frames']} | {t['low_pose_frames']} | "
                  f"{t['mpjpe_mm']:.1f} | {t['angle_deg']:.1f} | {t['root_cm']:.1f} |"
                  for t in worst]
        lines.append("")
    if doc["failures"]:
        lines += ["## Failed takes (skipped)", ""]
        lines += [f"- `{f['take_id']}` ({f['path']}): {f['error']}" for f in doc["failures"]]
        lines.append("")
    lines.append("Every number, per take too: `metrics.json`.")
    return "\n".join(lines) + "\n"


def _estimator_line(e: dict) -> str:
    """The estimator's file and the settings that move every figure (older reports lack it)."""
    st = e.get("estimator_settings")
    if not st:
        return "Estimator settings: not recorded."
    sk, f = st.get("skeleton", {}), st.get("output_filter", {})
    filt = (f"on, {f.get('min_cutoff_hz')} Hz / {f.get('beta')}, {f.get('order', 1)} "
            f"stage(s)" if f.get("enabled") else "off")
    line = (f"Estimator: `{Path(e['estimator_config']).name}`; skeleton positions "
            f"`{sk.get('positions')}`, bones `{sk.get('bones')}`, measured "
            f"{list(sk.get('measured', []))}; output filter {filt}.")
    # A diagnosis run says so where its figures are read.
    if e.get("bones"):
        line += " Every take on other bones: " + ", ".join(
            f"{k} x{v:g}" for k, v in e["bones"].items()) + "."
    if e.get("blank"):
        line += " Network inputs held neutral: " + ", ".join(e["blank"]) + "."
    return line
