"""seeme-eval output: the console tables, the Markdown report and its PNG plots (matplotlib, Agg backend). The demo
session's figures are ``session_figures.py``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from seeme_ros.body.skeleton import JOINT_NAMES
from seeme_ros.eval.runner import BREAKDOWN_VALUES, EvalResult

COLUMNS = (
    ("mpjpe_mm", "MPJPE mm", "{:.1f}"),
    ("pa_mpjpe_mm", "PA-MPJPE mm", "{:.1f}"),
    ("orientation_error", "orient.", "{:.3f}"),
    ("translation_mm", "transl. mm", "{:.1f}"),
    ("accel_mm_per_frame2", "accel mm/f^2", "{:.2f}"),
    ("accel_mm_per_s2", "accel mm/s^2", "{:.0f}"),
    ("windows", "windows", "{:d}"),
)
BREAKDOWN_TITLES = {
    "distance": "wearer-interactee distance (m)",
    "gaze30": "mutual gaze within 30 deg",
    "gaze60": "mutual gaze within 60 deg",
}


def _cells(m: dict) -> list[str]:
    out = []
    for key, _, fmt in COLUMNS:
        v = m.get(key)
        out.append("-" if v is None else fmt.format(int(v) if key == "windows" else v))
    return out


def _table(rows: list[tuple[str, list[str]]], first: str, markdown: bool) -> str:
    head = [first] + [c[1] for c in COLUMNS]
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join([name] + cells) + " |" for name, cells in rows]
        return "\n".join(lines)
    widths = [max(len(head[i]), *(len(([n] + c)[i]) for n, c in rows)) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(n, *c) for n, c in rows])


def settings_table(doc: dict, markdown: bool = False) -> str:
    rows = []
    for name, m in doc["settings"].items():
        label = next((f"{name} (baseline {a})" for a, b in doc.get("baselines", {}).items() if b["setting"] == name),
                     name)  # fmt: skip
        if not m.get("available", True):
            rows.append((label, ["unavailable"] + [""] * (len(COLUMNS) - 1)))
            continue
        rows.append((label, _cells(m)))
        if m.get("best_of_k"):
            rows.append((f"  {name} best-of-{m['best_of_k']['k']} (oracle)", _cells(m["best_of_k"])))
    return _table(rows, "setting", markdown)


def breakdown_tables(doc: dict, markdown: bool = False, setting: str | None = None) -> str:
    b = doc["breakdowns"] if setting is None else doc["settings"][setting]["breakdowns"]
    parts = []
    for key, values in BREAKDOWN_VALUES.items():
        rows = [(v, _cells(b[key][v])) for v in values]
        title = BREAKDOWN_TITLES[key]
        parts.append((f"**{title}**\n\n" if markdown else f"{title}:\n") + _table(rows, key, markdown))
    return "\n\n".join(parts)


def unavailable_notes(doc: dict) -> list[str]:
    return [f"{n}: unavailable ({m['reason']})" for n, m in doc["settings"].items() if not m.get("available", True)]


def baseline_notes(doc: dict) -> list[str]:
    return [f"baseline ({a}) = {b['setting']}: {b['description']}" for a, b in doc.get("baselines", {}).items()
            if b["setting"] in doc["settings"]]  # fmt: skip


def console_summary(doc: dict) -> str:
    head = (f"checkpoint {doc['checkpoint']}  seed {doc['seed']}  source {doc['source']}  sequences {doc['sequences']}"
            f"  K={doc['num_samples']}  steps={doc['steps']}  guidance={doc['guidance']}  stride={doc['stride']}"
            f"  warm_strength={doc.get('warm_strength')}  blend_frames={doc.get('blend_frames')}"
            f"  head_anchor={doc.get('head_anchor')}")  # fmt: skip
    out = [head, "", settings_table(doc)]
    out += ["", *baseline_notes(doc)] if baseline_notes(doc) else []
    out += ["", *doc["warnings"]] if doc.get("warnings") else []
    out += ["", *unavailable_notes(doc)] if unavailable_notes(doc) else []
    if doc.get("breakdowns_setting"):
        out += ["", f"breakdowns ({doc['breakdowns_setting']}):", breakdown_tables(doc)]
    gaps = [(n, m) for n, m in doc["settings"].items() if m.get("available", True)
            and (m.get("frames_without_estimate") or m.get("frames_without_ground_truth"))]  # fmt: skip
    for n, m in gaps:
        out.append(f"{n}: {m['frames']} frames, {m['frames_without_estimate']} without an estimate, "
                   f"{m['frames_without_ground_truth']} estimated frames without ground truth, "
                   f"{m['windows_skipped']} windows skipped (< 3 ground-truth frames)")  # fmt: skip
    return "\n".join(out)


# ---- plots -------------------------------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_error_vs_distance(result: EvalResult, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    settings = [s for s, m in result.results["settings"].items() if m.get("available", True)]
    bins = np.array([0.0, 1.0, 2.0, np.inf])
    for s in settings:
        recs = [r for r in result.records if r.setting == s and r.distance_m is not None]
        if not recs:
            continue
        d = np.array([r.distance_m for r in recs])
        e = np.array([r.metrics["mpjpe_mm"] for r in recs])
        pts = ax.scatter(d, e, s=10, alpha=0.35, label=f"{s} (windows)")
        centers, means = [], []
        for lo, hi in zip(bins[:-1], bins[1:], strict=True):
            sel = (d >= lo) & (d < hi) if hi < np.inf else d >= lo
            if sel.any():
                centers.append(float(d[sel].mean()))
                means.append(float(e[sel].mean()))
        ax.plot(centers, means, "o-", color=pts.get_facecolor()[0][:3], lw=2, label=f"{s} (bin mean)")
    for x in (1.0, 2.0):
        ax.axvline(x, color="0.7", ls="--", lw=1)
    ax.set_xlabel("mean horizontal pelvis distance, wearer to interactee (m)")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title("Error vs interpersonal distance (bins < 1 m, 1-2 m, > 2 m)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_per_joint(result: EvalResult, path: Path) -> None:
    plt = _plt()
    settings = [s for s, m in result.results["settings"].items() if m.get("available", True)]
    fig, ax = plt.subplots(figsize=(11, 4.5))
    width = 0.8 / max(1, len(settings))
    x = np.arange(len(JOINT_NAMES))
    for i, s in enumerate(settings):
        recs = [r for r in result.records if r.setting == s]
        if not recs:
            continue
        pj = np.mean([r.per_joint_mm for r in recs], axis=0)
        ax.bar(x + (i - (len(settings) - 1) / 2) * width, pj, width, label=s)
    ax.set_xticks(x, JOINT_NAMES, rotation=60, ha="right", fontsize=8)
    ax.set_ylabel("pelvis-aligned joint error (mm)")
    ax.set_title("Per-joint error (mean over windows)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_error_over_time(result: EvalResult, path: Path, setting: str | None = None, count: int = 4) -> None:
    plt = _plt()
    setting = setting or result.results.get("breakdowns_setting")
    recs = [r for r in result.records if r.setting == setting]
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=False)
    if recs:
        picks = [recs[i] for i in np.unique(np.linspace(0, len(recs) - 1, min(count, len(recs))).astype(int))]
        for r in picks:
            t = r.t_s - r.t_s[0]
            label = f"{r.sequence} #{r.index} (t0 {r.t_s[0]:.1f} s)"
            axes[0].plot(t, r.per_frame_mpjpe_mm, label=label)
            axes[1].plot(t, r.per_frame_translation_mm, label=label)
    axes[0].set_ylabel("MPJPE (mm)")
    axes[1].set_ylabel("translation error (mm)")
    axes[1].set_xlabel("time in window (s)")
    axes[0].set_title(f"Error over time, {setting}: a few windows")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


PLOTS = {
    "error_vs_distance.png": plot_error_vs_distance,
    "per_joint_error.png": plot_per_joint,
    "error_over_time.png": plot_error_over_time,
}


def write_report(result: EvalResult, out_dir, command: str = "", extra_notes=()) -> Path:
    """``out_dir``/report.md, results.json and the PNG plots. Returns the report path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = result.results
    for name, fn in PLOTS.items():
        fn(result, out / name)
    (out / "results.json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = [
        "# seeme-eval report",
        "",
        f"- checkpoint: `{doc['checkpoint']}`",
        f"- source: {doc['source']}, {doc['sequences']} sequence(s); seed {doc['seed']}",
        f"- samples K = {doc['num_samples']} (headline: mean of the samples), DDIM steps {doc['steps']}, guidance "
        f"{doc['guidance']}; windows of {doc['window_frames']} frames every {doc['stride']} frames (stream warm "
        f"start {doc.get('warm_strength')}, boundary blending over {doc.get('blend_frames')} frames; both act only "
        "on overlapping windows)",
        "- every window counts (no outlier exclusion); best-of-K picks, per window, the sample with the lowest MPJPE "
        "against the ground truth: an oracle, not an estimate.",
        "- metrics as the public SEE-ME code: MPJPE pelvis-aligned over 24 joints; translation error after aligning "
        "each "
        "sequence by its own head joint at the window's first frame; orientation error ||I - R_pred R_gt^T||_F of "
        "the root; acceleration error per frame^2 (the public code's unit) and per s^2. PA-MPJPE: per-frame "
        "Procrustes with scale.",
    ]
    if command:
        lines.insert(2, f"- command: `{command}`")
    lines += [f"- {n}" for n in (*baseline_notes(doc), *unavailable_notes(doc), *doc.get("warnings", ()), *extra_notes)]
    lines += ["", "## Settings", "", settings_table(doc, markdown=True), ""]
    counts = ["| setting | frames | without estimate | estimated without ground truth | windows skipped | "
              "interactee used | scene used |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for n, m in doc["settings"].items():
        if m.get("available", True):
            counts.append(f"| {n} | {m['frames']} | {m['frames_without_estimate']} | "
                          f"{m['frames_without_ground_truth']} | {m['windows_skipped']} | "
                          f"{100 * m['interactee_used_fraction']:.0f}% | "
                          f"{100 * m['scene_used_fraction']:.0f}% |")  # fmt: skip
    lines += ["## Coverage", "", *counts, ""]
    for n, m in doc["settings"].items():
        if m.get("available", True):
            lines += [f"## Breakdowns: {n}", "", breakdown_tables(doc, markdown=True, setting=n), ""]
    lines += ["## Plots", "", "![error vs distance](error_vs_distance.png)", "",
              "![per-joint error](per_joint_error.png)", "", "![error over time](error_over_time.png)", ""]  # fmt: skip
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
