"""Scores of every method on the evaluation queries, the scores.json contract and the report.

scores.json:
    methods.<name>: ate, rpe, success@1.0, success@0.5, success@0.25, psnr, ssim, lpips, time_s,
                    queries, seeds (each metric the mean over seeds of the mean over queries;
                    null where a method does not predict frames or a metric is unavailable),
                    plus ate_std / rpe_std over seeds, depth_psnr, depth_ssim, depth_lpips; nwm_nomad_xN also
                    time_s_sequential, its time with the N rollouts one after another (the paper's timing)
    per_query: [{id, method, seed, pred_xy, gt_xy, ate, rpe, time_s}] (8 waypoints, waypoint units)
    zero_shot (when the run has one): {dataset, queries, methods.<name>: {ate, rpe, success@..., seeds}}, the run's
                    models scored on an unseen scene style without retraining
    success_curves.<name>: {tau: [...], rate: [...]}
    run: what was scored (dataset, queries, preset, training budgets, machine)
"""

from __future__ import annotations

import math
import platform
from dataclasses import dataclass, field

import numpy as np

from swam_pipeline.metrics import SUCCESS_THRESHOLDS, ate, final_distance, rpe, success_curve, success_rate

SCORES_FORMAT = 1
# The paper's Table 2 (RECON, waypoint units) and time per episode on its GPU, for reference beside ours.
PAPER_TABLE2 = {
    "gnm": {"ate": 1.85, "rpe": 0.54, "time_s": 0.12},
    "nomad": {"ate": 1.90, "rpe": 0.53, "time_s": 0.21},
    "nwm_nomad_x16": {"ate": 1.53, "rpe": 0.49, "time_s": 245.98},
    "cogvideox_joint": {"ate": 2.09, "rpe": 0.73, "time_s": 14.12},
    "swam": {"ate": 0.93, "rpe": 0.43, "time_s": 16.91},
}

# The paper's Table 5 (RECON): method -> (depth, TSR, VGAR), and its ATE, RPE, PSNR. `make ablation` trains the variants
# under these names; cogvideox_joint is also the paper's CogVideoX baseline of Table 2.
ABLATION_ROWS = {
    "cogvideox_joint": ((False, False, False), (2.09, 0.70, 16.65)),
    "swam_depth": ((True, False, False), (1.70, 0.47, 17.54)),
    "swam_tsr": ((False, True, False), (2.06, 0.69, 16.37)),
    "swam_depth_tsr": ((True, True, False), (1.01, 0.45, 17.30)),
    "swam": ((True, True, True), (0.94, 0.43, 17.31)),
}
# Ablation variants of SWAM itself, which are not baselines it must beat.
SWAM_VARIANTS = {name for name in ABLATION_ROWS if name.startswith("swam")}

# Frame metrics; an absent one (LPIPS without its weights, every metric for methods without frames) aggregates to null.
IMAGE_METRICS = ("psnr", "ssim", "lpips", "depth_psnr", "depth_ssim", "depth_lpips")


@dataclass
class QueryScore:
    id: str
    method: str
    seed: int
    pred_xy: np.ndarray
    gt_xy: np.ndarray
    time_s: float
    ate: float = 0.0
    rpe: float = 0.0
    final_distance: float = 0.0
    image: dict[str, float] = field(default_factory=dict)  # IMAGE_METRICS of the predicted frames (LPIPS only with its weights)

    def __post_init__(self):
        self.ate, self.rpe = ate(self.pred_xy, self.gt_xy), rpe(self.pred_xy, self.gt_xy)
        self.final_distance = final_distance(self.pred_xy, self.gt_xy)


def _mean(values) -> float | None:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(values)) if values else None


def aggregate(scores: list[QueryScore]) -> dict[str, dict]:
    """methods.<name> of scores.json: per seed the mean over queries, then the mean over seeds."""
    methods: dict[str, dict] = {}
    for method in dict.fromkeys(s.method for s in scores):
        by_seed: dict[int, list[QueryScore]] = {}
        for s in scores:
            if s.method == method:
                by_seed.setdefault(s.seed, []).append(s)
        per_seed = []
        for seed_scores in by_seed.values():
            distances = [s.final_distance for s in seed_scores]
            row = {"ate": _mean(s.ate for s in seed_scores), "rpe": _mean(s.rpe for s in seed_scores),
                   **{f"success@{tau}": success_rate(distances, tau) for tau in SUCCESS_THRESHOLDS},
                   "time_s": _mean(s.time_s for s in seed_scores)}
            for key in IMAGE_METRICS:
                row[key] = _mean(s.image.get(key) for s in seed_scores)
            per_seed.append(row)
        summary = {key: _mean(row[key] for row in per_seed) for key in per_seed[0]}
        summary["ate_std"] = float(np.std([row["ate"] for row in per_seed]))
        summary["rpe_std"] = float(np.std([row["rpe"] for row in per_seed]))
        summary["queries"] = len(next(iter(by_seed.values())))
        summary["seeds"] = sorted(by_seed)
        methods[method] = summary
    return methods


def scores_document(scores: list[QueryScore], run_info: dict) -> dict:
    curves = {}
    for method in dict.fromkeys(s.method for s in scores):
        taus, rates = success_curve([s.final_distance for s in scores if s.method == method])
        curves[method] = {"tau": [round(float(t), 4) for t in taus], "rate": [float(r) for r in rates]}
    return {
        "format": SCORES_FORMAT,
        "methods": aggregate(scores),
        "per_query": [{"id": s.id, "method": s.method, "seed": s.seed, "pred_xy": np.round(s.pred_xy, 6).tolist(), "gt_xy": np.round(s.gt_xy, 6).tolist(),
                       "ate": s.ate, "rpe": s.rpe, "time_s": s.time_s} for s in scores],
        "success_curves": curves,
        "run": run_info,
    }


def add_sequential_times(document: dict, seconds_per_candidate: float, queries: int) -> None:
    """nwm_nomad_xN's time with its N rollouts one after another: N times the measured per-candidate time."""
    from swam_pipeline.baselines.nwm import METHOD_PREFIX  # here: the rest of scoring needs no torch

    for name, m in document["methods"].items():
        if name.startswith(METHOD_PREFIX):
            m["time_s_sequential"] = int(name[len(METHOD_PREFIX):]) * seconds_per_candidate
    document["run"]["nwm_nomad_sequential_timing"] = f"rollouts one after another on {queries} queries: {seconds_per_candidate:.3f} s per candidate"


def machine_description() -> str:
    import os

    return f"{platform.machine()} CPU, {os.cpu_count()} cores, {platform.system()} (python {platform.python_version()})"


def _fmt(value, digits: int = 2) -> str:
    if value is None:
        return "n/a"
    return f"{value:.{digits}f}"


def report_markdown(document: dict, figures: dict[str, str]) -> str:
    """report.md: the Table 2 and Table 1 analogues, the targets, what was run, and the figures."""
    methods, run = document["methods"], document["run"]
    lines = [f"# SWAM planning report: {run.get('dataset', '?')}", ""]
    preset = f", preset `{run['preset']}`" if run.get("preset") else ""
    lines += [f"{run.get('queries', '?')} evaluation queries{preset}, machine: {run.get('machine', '?')}. "
              "Each figure is the mean over the method's sampling seeds of the mean over queries; ATE and RPE are in waypoint units "
              "(evo, translation part, no alignment, no scale correction, as NWM); success@tau: final position within tau of the goal.", ""]
    lines += ["## Planning (Table 2 analogue)", "",
              "| method | ATE | RPE | success@1.0 | success@0.5 | success@0.25 | time / episode (s) | seeds | paper ATE / RPE (RECON) | paper time (s, GPU) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, m in sorted(methods.items(), key=lambda item: item[1]["ate"]):
        paper = PAPER_TABLE2.get(name)
        paper_cells = f"{paper['ate']:.2f} / {paper['rpe']:.2f} | {paper['time_s']:.2f}" if paper else "— | —"
        std = f" ± {m['ate_std']:.2f}" if len(m["seeds"]) > 1 else ""
        time_cell = _fmt(m["time_s"], 3) + (f" ({m['time_s_sequential']:.3f} one by one)" if m.get("time_s_sequential") is not None else "")
        lines.append(f"| {name} | {_fmt(m['ate'])}{std} | {_fmt(m['rpe'])} | {_fmt(m['success@1.0'])} | {_fmt(m['success@0.5'])} | "
                     f"{_fmt(m['success@0.25'])} | {time_cell} | {len(m['seeds'])} | {paper_cells} |")
    lines += ["", "## Predicted frames (Table 1 analogue)", "", "| method | PSNR (dB) | SSIM | LPIPS | depth PSNR (dB) | depth SSIM | depth LPIPS |", "|---|---|---|---|---|---|---|"]
    for name, m in methods.items():
        if m.get("psnr") is not None:
            lines.append(f"| {name} | {_fmt(m['psnr'])} | {_fmt(m['ssim'], 3)} | {_fmt(m['lpips'], 3)} | {_fmt(m['depth_psnr'])} | {_fmt(m['depth_ssim'], 3)} | {_fmt(m['depth_lpips'], 3)} |")
    lines += ["", f"LPIPS: {run.get('lpips_note', 'not computed')}."]
    lines += ablation_lines(methods)
    lines += zero_shot_lines(document.get("zero_shot"))
    lines += ["", "## Targets", ""] + targets_lines(methods)
    lines += ["", "## What was run", ""]
    for key, value in run.items():
        if key not in ("lpips_note",):
            lines.append(f"- {key}: {value}")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{caption}]({path})" for caption, path in figures.items()]
    return "\n".join(lines) + "\n"


def zero_shot_summary(document: dict) -> dict:
    """The zero-shot part of scores.json, from the scores.json of the unseen style's run."""
    keys = ("ate", "rpe", "success@1.0", "success@0.5", "success@0.25", "psnr", "seeds")
    return {"dataset": document["run"].get("dataset"), "queries": document["run"].get("queries"),
            "methods": {name: {key: m.get(key) for key in keys} for name, m in document["methods"].items()}}


def zero_shot_lines(zero_shot: dict | None) -> list[str]:
    if not zero_shot:
        return []
    lines = ["", "## Zero-shot: an unseen scene style (Table 4 analogue)", "",
             f"The models trained above, without retraining, on {zero_shot['queries']} queries of an unseen scene style "
             f"(dataset `{zero_shot['dataset']}`, its run in the zero_shot/ folder). "
             "Paper (HuRoN): SWAM zero-shot ATE 2.94 / RPE 0.85 against NWM+NoMaD (x16) trained there 3.73 / 0.95.", "",
             "| method | ATE | RPE | success@1.0 | success@0.5 | success@0.25 | seeds |", "|---|---|---|---|---|---|---|"]
    for name, m in sorted(zero_shot["methods"].items(), key=lambda item: item[1]["ate"]):
        lines.append(f"| {name} | {_fmt(m['ate'])} | {_fmt(m['rpe'])} | {_fmt(m['success@1.0'])} | {_fmt(m['success@0.5'])} | {_fmt(m['success@0.25'])} | {len(m['seeds'])} |")
    return lines


def ablation_lines(methods: dict) -> list[str]:
    """The Table 5 analogue, when `make ablation` has trained variants beside the full model."""
    if not any(name in methods for name in ABLATION_ROWS if name != "swam"):
        return []
    tick = lambda on: "✓" if on else ""  # noqa: E731
    lines = ["", "## Ablation (Table 5 analogue)", "", "Each variant trained with the full model's budget on the same data, scored on the same queries.", "",
             "| depth | TSR | VGAR | method | ATE | RPE | PSNR (dB) | paper ATE / RPE / PSNR (RECON) |", "|---|---|---|---|---|---|---|---|"]
    for name, (flags, paper) in ABLATION_ROWS.items():
        if name in methods:
            m = methods[name]
            lines.append(f"| {' | '.join(tick(f) for f in flags)} | {name} | {_fmt(m['ate'])} | {_fmt(m['rpe'])} | {_fmt(m['psnr'])} | "
                         f"{paper[0]:.2f} / {paper[1]:.2f} / {paper[2]:.2f} |")
    return lines


def targets_lines(methods: dict) -> list[str]:
    """The issue's targets, met or missed by how much (never claimed without the figure)."""
    swam = methods.get("swam")
    if swam is None:
        return ["- SWAM was not scored."]
    lines = []
    others = {name: m for name, m in methods.items() if name not in SWAM_VARIANTS}
    if others:
        best_name, best = min(others.items(), key=lambda item: item[1]["ate"])
        verdict = "met" if swam["ate"] < best["ate"] else f"MISSED by {swam['ate'] - best['ate']:.2f} units"
        lines.append(f"- SWAM's ATE lower than every baseline's: {verdict} (SWAM {swam['ate']:.2f}, best baseline {best_name} {best['ate']:.2f}).")
    nwm = methods.get("nwm_nomad_x16")
    if nwm is not None and swam["time_s"]:
        batched = nwm["time_s"] / swam["time_s"]
        batched_text = f"{batched:.1f}x with nwm_nomad's 16 rollouts run as one batch, each candidate charged its share"
        if nwm.get("time_s_sequential") is not None:
            ratio = nwm["time_s_sequential"] / swam["time_s"]
            lines.append(f"- SWAM at least 10x faster per episode than nwm_nomad_x16: {'met' if ratio >= 10 else 'MISSED'} with the paper's timing "
                         f"({ratio:.1f}x: the 16 rollouts one after another, {nwm['time_s_sequential']:.2f} s against SWAM's {swam['time_s']:.3f} s); "
                         f"{batched_text}.")
        else:
            lines.append(f"- SWAM at least 10x faster per episode than nwm_nomad_x16: {'met' if batched >= 10 else 'MISSED'} ({batched_text}; "
                         "`swam baselines --sequential-timing Q` also times them one after another, as the paper does).")
    else:
        lines.append("- SWAM at least 10x faster than nwm_nomad_x16: not measured (nwm_nomad_x16 was not run: `swam baselines --methods` without it).")
    return lines


def plot_figures(document: dict, strip: dict | None, folder) -> dict[str, str]:
    """PNG figures in `folder`: success curves, predicted against true paths, a strip of predicted against true frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = {}
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, curve in document["success_curves"].items():
        ax.plot(curve["tau"], curve["rate"], label=name)
    ax.set_xlabel("tau (waypoint units)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(folder / "success_curves.png", dpi=120)
    plt.close(fig)
    figures["success@tau curves"] = "success_curves.png"

    rows = document["per_query"]
    ids = list(dict.fromkeys(r["id"] for r in rows))[:6]
    if ids:
        fig, axes = plt.subplots(2, 3, figsize=(9, 6))
        for ax, query in zip(axes.flat, ids):
            truth = next(r for r in rows if r["id"] == query)["gt_xy"]
            ax.plot([0] + [p[1] for p in truth], [0] + [p[0] for p in truth], "k-o", ms=3, label="true")
            for method in dict.fromkeys(r["method"] for r in rows):
                pred = next((r for r in rows if r["id"] == query and r["method"] == method), None)
                if pred is not None:
                    ax.plot([0] + [p[1] for p in pred["pred_xy"]], [0] + [p[0] for p in pred["pred_xy"]], "-", label=method)
            ax.set_title(query, fontsize=8)
            ax.invert_xaxis()  # y is left: draw it to the left
            ax.set_aspect("equal", adjustable="datalim")
        axes.flat[0].legend(fontsize=7)
        fig.suptitle("predicted against true paths (x forward up, y left), waypoint units")
        fig.tight_layout()
        fig.savefig(folder / "trajectories.png", dpi=120)
        plt.close(fig)
        figures["predicted against true trajectories"] = "trajectories.png"

    if strip is not None:
        rows_of = [("true RGB", strip["true_rgb"]), ("predicted RGB", strip["pred_rgb"])]
        if strip.get("true_depth") is not None and strip.get("pred_depth") is not None:
            rows_of += [("true depth", strip["true_depth"]), ("predicted depth", strip["pred_depth"])]
        count = len(strip["true_rgb"])
        fig, axes = plt.subplots(len(rows_of), count, figsize=(1.3 * count, 1.4 * len(rows_of)))
        for r, (label, images) in enumerate(rows_of):
            for c in range(count):
                ax = axes[r, c]
                ax.imshow(images[c], cmap="inferno" if images[c].ndim == 2 else None, vmin=-1 if images[c].ndim == 2 else None, vmax=1 if images[c].ndim == 2 else None)
                ax.set_xticks([])
                ax.set_yticks([])
                if c == 0:
                    ax.set_ylabel(label, fontsize=7)
        fig.suptitle(f"query {strip['id']}: the 8 frames after the start", fontsize=8)
        fig.tight_layout()
        fig.savefig(folder / "frames.png", dpi=120)
        plt.close(fig)
        figures["predicted against true RGB and depth frames"] = "frames.png"
    return figures
