"""Scores of every method on the test queries, the scores.json contract and the report.

scores.json:
    methods.<name>: ate, rpe, success@1.0, success@0.5, success@0.25, psnr, ssim, lpips, depth_psnr, depth_ssim,
                    depth_lpips, goal_psnr, time_s, time_breakdown {part: seconds}, queries, seeds, training_runs,
                    ate_runs (the ATE of each training run), ate_std and rpe_std (over training runs when there are
                    several, else over sampling seeds; `spread` says which), ate_seed_std, vs_swam_interval (the
                    method's ATE minus SWAM's with its paired 95 % bootstrap interval over trajectories and training
                    runs, swam_pipeline.comparison) and vs_swam (better / worse where that interval excludes zero,
                    else tie; "not ranked" without training-run spread; null for the oracles), headroom_share
                    ((mean path - method) / (mean path -
                    oracle_goal_pose) in ATE). The oracle_* methods plan from the true goal pose or distance
                    (swam_pipeline.baselines.oracle): a robot has neither. Each metric is the mean over training runs
                    of the mean over sampling seeds of the mean over queries; null where a method does not predict
                    frames or a metric is unavailable. Frame metrics are over the predicted frames 1-7; frame 8 is the
                    goal, an input, reported apart as goal_psnr. time_s is what a robot pays, from the two RGB images
                    to the actions (time_breakdown: its parts; decoding predicted frames is not in it).
    frame_floors: {copy_start, start_goal_blend}: the trivial predictors' PSNR/SSIM on frames 1-7 diagnostics.<joint
    model>: {queries, goal_replaced, start_goal_swapped, x0_ate: {t=T, mid, end}, vgar_frames_ate: {predicted, blend,
    true}} (swam_pipeline.diagnostics)
    per_query: [{id, method, run, seed, pred_xy, gt_xy, ate, rpe, final_distance, time_s}] (8 waypoints, waypoint
                    units); every method covers every query of the table in every training run and seed. zero_shot
    (when the run has one): {dataset, queries, methods.<name>: {ate, rpe, success@..., seeds}}, the run's
                    models scored on an unseen scene style without retraining
    success_curves.<name>: {tau: [...], rate: [...]}
    run: what was scored: dataset, queries, splits (trajectories and queries per split), training.<method>
         (steps, samples_seen, seconds, budget_s, stopped_early), depth (backend, accuracy on val and test),
         samplers, machine
"""

from __future__ import annotations

import json
import math
import platform
from dataclasses import dataclass, field

import numpy as np

from swam_pipeline.baselines.oracle import HEADROOM_ORACLE, ORACLES, headroom_share
from swam_pipeline.comparison import ate_table, compact_per_query, field_of, interval_text, paired_interval
from swam_pipeline.comparison import verdict as paired_verdict
from swam_pipeline.errors import InputError
from swam_pipeline.metrics import SUCCESS_THRESHOLDS, ate, final_distance, rpe, success_curve, success_rate

SCORES_FORMAT = 2
# The paper's Table 2 (RECON, waypoint units) and time per episode on its GPU, for reference beside ours.
PAPER_TABLE2 = {
    "gnm": {"ate": 1.85, "rpe": 0.54, "time_s": 0.12},
    "nomad": {"ate": 1.90, "rpe": 0.53, "time_s": 0.21},
    "nwm_nomad_x16": {"ate": 1.53, "rpe": 0.49, "time_s": 245.98},
    "cogvideox_joint": {"ate": 2.09, "rpe": 0.73, "time_s": 14.12},
    "swam": {"ate": 0.93, "rpe": 0.43, "time_s": 16.91},
}

# The paper's Table 5 (RECON): method -> (depth, TSR, VGAR), and its ATE, RPE, PSNR. `make ablation` trains the
# variants under these names; cogvideox_joint is also the paper's CogVideoX baseline of Table 2.
ABLATION_ROWS = {
    "cogvideox_joint": ((False, False, False), (2.09, 0.70, 16.65)),
    "swam_depth": ((True, False, False), (1.70, 0.47, 17.54)),
    "swam_tsr": ((False, True, False), (2.06, 0.69, 16.37)),
    "swam_depth_tsr": ((True, True, False), (1.01, 0.45, 17.30)),
    "swam": ((True, True, True), (0.94, 0.43, 17.31)),
}
# Variants of our own beside the paper's (`make ablation`).
EXTRA_ABLATIONS = {
    "swam_oracle_depth": "the full model on the dataset's true depth (an oracle: a robot has only its estimate)",
    "swam_no_condition_encoder": "the full model without the ConditionEncoder: the action tokens read start and goal "
    "through the transformer alone",
    "condition_encoder_only": "SWAM's ConditionEncoder trained alone as a regressor on the same latents: what the "
    "joint model adds to it",
    "swam_vgar": "the full model planning with VGAR's refined actions (the paper's), whichever its val chose",
    "swam_diffusion_actions": "the full model planning with the diffusion's own actions, whichever its val chose",
    "swam_no_frame_loss": "the full model trained without the frames' losses (the same model and inputs, no world "
    "modelling): what predicting the frames adds to the actions",
    "swam_blend_prior": "the full model diffusing the frames' residual from the blend of start and goal latents (the "
    "goal slot is then given)",
    "swam_distilled": "the full model distilled into one sampling step (`swam distill`): what the speed costs",
    "swam_condition_tokens": "the full model whose action tokens read the ConditionEncoder's feature map as tokens "
    "through attention instead of having its vector added",
    "swam_no_depth": "the full model without depth (no depth latents, no depth conditions): what depth adds, in "
    "distribution and zero-shot",
    "swam_long": "the full model trained twice as long as every other method (not a fair row: what training length "
    "buys)",
    "swam_tsr_on_diffusion": "the full model whose TSR also trains the backbone through the diffusion's own x0 "
    "estimate of the actions (the paper's loss), besides VGAR's output",
    "swam_two_styles": "the full model trained on the mix's first two styles only, same budget (the mix's breadth; "
    "its test queries include the two styles it never saw)",
    "swam_one_style": "the full model trained on the mix's first style only, same budget (its test queries include "
    "the styles it never saw)",
}
# Ablation variants, which are not baselines SWAM must beat.
SWAM_VARIANTS = {*ABLATION_ROWS, *EXTRA_ABLATIONS} - {"swam"}
# Methods without training randomness: their spread over training runs is zero.
DETERMINISTIC = {"mean_path", *ORACLES}

# Frame metrics; an absent one (LPIPS without its weights, every metric for methods without frames) aggregates to null.
IMAGE_METRICS = ("psnr", "ssim", "lpips", "depth_psnr", "depth_ssim", "depth_lpips", "goal_psnr")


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
    image: dict[str, float] = field(
        default_factory=dict
    )  # IMAGE_METRICS of the predicted frames (LPIPS only with its weights)
    run: str = "0"  # the training run (seed) of the model that planned
    time_breakdown: dict[str, float] = field(default_factory=dict)

    def __post_init__(self):
        self.ate, self.rpe = ate(self.pred_xy, self.gt_xy), rpe(self.pred_xy, self.gt_xy)
        self.final_distance = final_distance(self.pred_xy, self.gt_xy)


def _mean(values) -> float | None:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(values)) if values else None


def _std(values: list[float], ddof: int) -> float:
    return float(np.std(values, ddof=ddof)) if len(values) > ddof else 0.0


def aggregate(scores: list[QueryScore]) -> dict[str, dict]:
    """methods.<name> of scores.json: per training run and sampling seed the mean over queries, then the mean over
    seeds, then over training runs."""
    methods: dict[str, dict] = {}
    for method in dict.fromkeys(s.method for s in scores):
        by_run: dict[str, dict[int, list[QueryScore]]] = {}
        for s in scores:
            if s.method == method:
                by_run.setdefault(s.run, {}).setdefault(s.seed, []).append(s)
        per_run, seed_stds = [], []
        for by_seed in by_run.values():
            per_seed = []
            for seed_scores in by_seed.values():
                distances = [s.final_distance for s in seed_scores]
                row = {
                    "ate": _mean(s.ate for s in seed_scores),
                    "rpe": _mean(s.rpe for s in seed_scores),
                    **{f"success@{tau}": success_rate(distances, tau) for tau in SUCCESS_THRESHOLDS},
                    "time_s": _mean(s.time_s for s in seed_scores),
                }
                for key in IMAGE_METRICS:
                    row[key] = _mean(s.image.get(key) for s in seed_scores)
                per_seed.append(row)
            per_run.append({key: _mean(row[key] for row in per_seed) for key in per_seed[0]})
            seed_stds.append((_std([row["ate"] for row in per_seed], 0), _std([row["rpe"] for row in per_seed], 0)))
        summary = {key: _mean(row[key] for row in per_run) for key in per_run[0]}
        runs = len(per_run)
        if runs > 1 or method in DETERMINISTIC:
            summary["ate_std"], summary["rpe_std"] = (
                _std([r["ate"] for r in per_run], 1),
                _std([r["rpe"] for r in per_run], 1),
            )
            summary["spread"] = "training runs" if method not in DETERMINISTIC else "none (deterministic)"
        else:
            summary["ate_std"], summary["rpe_std"] = seed_stds[0]
            summary["spread"] = "sampling seeds"
        summary["ate_seed_std"] = float(np.mean([std for std, _ in seed_stds]))
        ate_of_run = {label: run["ate"] for label, run in zip(by_run, per_run)}
        summary["training_runs"] = sorted(by_run)
        summary["ate_runs"] = [ate_of_run[label] for label in summary["training_runs"]]
        first = next(iter(by_run.values()))
        summary["queries"] = len(next(iter(first.values())))
        summary["seeds"] = sorted(first)
        parts: dict[str, list[float]] = {}
        for s in scores:
            if s.method == method:
                for part, seconds in s.time_breakdown.items():
                    parts.setdefault(part, []).append(seconds)
        summary["time_breakdown"] = {part: float(np.mean(values)) for part, values in parts.items()}
        methods[method] = summary
    add_comparisons(methods, scores)
    return add_headroom(methods)


def check_coverage(rows) -> None:
    """Every method plans every query of the table in each of its training runs and sampling seeds (rows: QueryScore
    or per-query dicts); InputError naming the first gap."""
    ids = {field_of(row, "id") for row in rows}
    planned: dict[tuple, set] = {}
    for row in rows:
        key = (field_of(row, "method"), str(field_of(row, "run")), field_of(row, "seed"))
        planned.setdefault(key, set()).add(field_of(row, "id"))
    for (method, run, seed), covered in planned.items():
        if covered != ids:
            missing = sorted(ids - covered)
            raise InputError(
                f"the plans of {method} (training run {run}, sampling seed {seed})",
                f"no plan for {len(missing)} of the table's {len(ids)} queries, {missing[0]} first",
            )


def add_comparisons(methods: dict[str, dict], rows) -> dict[str, dict]:
    """Each method's vs_swam_interval (paired_interval of its per-query ATE against SWAM's) and vs_swam verdict."""
    if "swam" not in methods:
        return methods
    reference = ate_table(rows, "swam")
    for name, m in methods.items():
        if name == "swam" or name in ORACLES:
            m["vs_swam"], m["vs_swam_interval"] = None, None
            continue
        m["vs_swam_interval"] = interval = paired_interval(reference, ate_table(rows, name))
        m["vs_swam"] = paired_verdict(interval, has_training_spread(methods["swam"]) and has_training_spread(m))
    return methods


def add_headroom(methods: dict[str, dict]) -> dict[str, dict]:
    """Each method's headroom_share: (mean path's ATE - its ATE) / (mean path's - the goal-pose oracle's), where both
    rows are there."""
    floor, oracle = (methods.get(name, {}).get("ate") for name in ("mean_path", HEADROOM_ORACLE))
    for m in methods.values():
        m["headroom_share"] = headroom_share(m.get("ate"), floor, oracle)
    return methods


def _verdict_cell(m: dict) -> str:
    interval = m.get("vs_swam_interval")
    if not m.get("vs_swam") or not interval:
        return m.get("vs_swam") or "—"
    return f"{m['vs_swam']} ({interval_text(interval)})"


def _interval_text(m: dict) -> str:
    interval = m.get("vs_swam_interval")
    return f"; its ATE minus SWAM's and the 95 % interval {interval_text(interval, 3)}" if interval else ""


def _share_cell(m: dict) -> str:
    share = m.get("headroom_share")
    return "—" if share is None else f"{round(100 * share) + 0:d} %"  # + 0: no "-0 %"


def _name_cell(name: str) -> str:
    return f"{name} (oracle)" if name in ORACLES else name


def has_training_spread(m: dict) -> bool:
    return m["spread"] != "sampling seeds"


def scores_document(scores: list[QueryScore], run_info: dict, frame_floors: dict | None = None) -> dict:
    check_coverage(scores)
    curves = {}
    for method in dict.fromkeys(s.method for s in scores):
        taus, rates = success_curve([s.final_distance for s in scores if s.method == method])
        curves[method] = {"tau": [round(float(t), 4) for t in taus], "rate": [float(r) for r in rates]}
    return {
        "format": SCORES_FORMAT,
        "methods": aggregate(scores),
        "frame_floors": frame_floors or {},
        "per_query": [
            {
                "id": s.id,
                "method": s.method,
                "run": s.run,
                "seed": s.seed,
                "pred_xy": np.round(s.pred_xy, 6).tolist(),
                "gt_xy": np.round(s.gt_xy, 6).tolist(),
                "ate": s.ate,
                "rpe": s.rpe,
                "final_distance": s.final_distance,
                "time_s": s.time_s,
            }
            for s in scores
        ],
        "success_curves": curves,
        "run": run_info,
    }


def machine_description() -> str:
    import os

    return (
        f"{platform.machine()} CPU, {os.cpu_count()} cores, {platform.system()} (python {platform.python_version()})"
    )


def _fmt(value, digits: int = 2) -> str:
    if value is None:
        return "n/a"
    return f"{value:.{digits}f}"


def _ate_cell(m: dict) -> str:
    if m["spread"] == "training runs":
        return f"{_fmt(m['ate'])} ± {m['ate_std']:.2f} ({len(m['training_runs'])} runs)"
    if m["spread"] == "sampling seeds" and len(m["seeds"]) > 1:
        return f"{_fmt(m['ate'])} ± {m['ate_std']:.2f} (seeds)"
    return _fmt(m["ate"])


def _training_cell(training: dict | None) -> str:
    if not training:
        return "—"
    runs = [training, *training.get("other_runs", [])]
    minutes, steps = (
        [r["seconds"] / 60 for r in runs if r.get("seconds")],
        [r["steps"] for r in runs if r.get("steps")],
    )
    span = lambda values, fmt: (
        fmt(min(values)) if min(values) == max(values) else f"{fmt(min(values))}-{fmt(max(values))}"
    )
    cell = f"{span(minutes, lambda v: f'{v:.1f}')} min, {span(steps, str)} steps of {training['batch_size']}"
    return (
        cell
        + (f" ({len(runs)} runs)" if len(runs) > 1 else "")
        + (" (stopped early)" if training.get("stopped_early") else "")
    )


def report_markdown(document: dict, figures: dict[str, str]) -> str:
    """report.md: the Table 2 and Table 1 analogues, the targets, what was run, and the figures."""
    methods, run = document["methods"], document["run"]
    training = run.get("training", {})
    lines = [f"# SWAM planning report: {run.get('dataset', '?')}", ""]
    preset = f", preset `{run['preset']}`" if run.get("preset") else ""
    splits = run.get("splits")
    split_text = (
        (
            " Splits: "
            + ", ".join(
                f"{name} {v['trajectories']} trajectories" + (f" / {v['queries']} queries" if v.get("queries") else "")
                for name, v in splits.items()
            )
            + "; every choice was made on val, test is read here alone."
        )
        if splits
        else ""
    )
    lines += [
        f"{run.get('queries', '?')} {run.get('query_split', 'test')} queries{preset}, machine: "
        f"{run.get('machine', '?')}.{split_text} "
        "ATE and RPE are in waypoint units (evo, translation part, no alignment, no scale correction, as NWM); "
        "success@tau: final position "
        "within tau of the goal. ± is the std over training runs where the method was trained several times (`make "
        "seeds`), otherwise over "
        "sampling seeds of one trained model (which says nothing of how another training run would score). SWAM is: "
        "SWAM's standing against the method, better or worse only where the 95 % interval of the paired difference "
        "in ATE excludes zero (a bootstrap that resamples the test trajectories, each with all its queries, and each "
        "method's training runs: swam_pipeline.comparison), else a tie; not ranked without several training runs. "
        "Beside it the method's ATE minus SWAM's and that interval. Rows marked oracle plan from the query's true "
        "goal pose (oracle_goal_pose: "
        f"{ORACLES['oracle_goal_pose']}) or distance travelled (oracle_distance: {ORACLES['oracle_distance']}), "
        "which no robot has: they show the headroom. Share of the headroom: (mean path's ATE - the method's) / (mean "
        "path's - oracle_goal_pose's); 0 % is the mean path, 100 % the oracle.",
        "",
    ]
    if figures.get("ATE against training minutes"):
        lines += [f"![ATE against training minutes]({figures['ATE against training minutes']})", ""]
    lines += [
        "## Planning (Table 2 analogue)",
        "",
        "| method | ATE | share of the headroom | RPE | success@1.0 | success@0.5 | success@0.25 | time / episode (s) "
        "| training | SWAM is | paper ATE / RPE (RECON) | paper time (s, GPU) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in sorted(methods.items(), key=lambda item: item[1]["ate"]):
        paper = PAPER_TABLE2.get(name)
        paper_cells = f"{paper['ate']:.2f} / {paper['rpe']:.2f} | {paper['time_s']:.2f}" if paper else "— | —"
        lines.append(
            f"| {_name_cell(name)} | {_ate_cell(m)} | {_share_cell(m)} | {_fmt(m['rpe'])} | "
            f"{_fmt(m['success@1.0'])} | "
            f"{_fmt(m['success@0.5'])} | "
            f"{_fmt(m['success@0.25'])} | {_fmt(m['time_s'], 3)} | {_training_cell(training.get(_trained_as(name)))} "
            f"| {_verdict_cell(m)} | {paper_cells} |"
        )
    timed = {name: m for name, m in methods.items() if m.get("time_breakdown")}
    if timed:
        lines += [
            "",
            "## Time per episode, in parts",
            "",
            "From the two RGB images to the action trajectory, as a robot pays it (decoding SWAM's predicted frames "
            "is not included). "
            f"World-model planners: {run.get('world_model_timing', 'rollouts as timed')}.",
            "",
            "| method | time / episode (s) | parts (s) |",
            "|---|---|---|",
        ]
        for name, m in sorted(timed.items(), key=lambda item: item[1]["time_s"] or 0):
            parts = ", ".join(f"{part} {seconds:.4f}" for part, seconds in m["time_breakdown"].items())
            lines.append(f"| {name} | {_fmt(m['time_s'], 3)} | {parts} |")
    lines += [
        "",
        "## Predicted frames (Table 1 analogue)",
        "",
        "Over the predicted frames 1-7 after the start (frame 8 is the goal, given to SWAM: its PSNR is the last "
        "column). "
        "The world-model rows are the frames nwm_nomad_x16 and nwm_cem's world model predicts for the path "
        "they chose.",
        "",
        "| method | PSNR (dB) | SSIM | LPIPS | depth PSNR (dB) | depth SSIM | depth LPIPS | goal-slot PSNR (dB) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, m in methods.items():
        if m.get("psnr") is not None:
            lines.append(
                f"| {name} | {_fmt(m['psnr'])} | {_fmt(m['ssim'], 3)} | {_fmt(m['lpips'], 3)} | "
                f"{_fmt(m['depth_psnr'])} | {_fmt(m['depth_ssim'], 3)} | "
                f"{_fmt(m['depth_lpips'], 3)} | {_fmt(m['goal_psnr'])} |"
            )
    for name, floor in document.get("frame_floors", {}).items():
        lines.append(
            f"| {name} (trivial floor) | {_fmt(floor['psnr'])} | {_fmt(floor['ssim'], 3)} | — | — | — | — | — |"
        )
    lines += ["", f"LPIPS: {run.get('lpips_note', 'not computed')}."]
    depth = run.get("depth")
    if depth:
        lines += [
            "",
            "## Depth the planner sees",
            "",
            f"Backend `{depth.get('backend')}`"
            + (f" ({depth['weights']})" if depth.get("weights") else "")
            + ". "
            + depth.get("note", ""),
            "",
        ]
        accuracy = {split: depth[split] for split in ("val", "test") if depth.get(split)}
        if accuracy:
            lines += [
                "| split | frames | AbsRel (metric depth) | δ < 1.25 | MAE of the normalised inverse depth |",
                "|---|---|---|---|---|",
            ]
            for split, a in accuracy.items():
                lines.append(
                    f"| {split} | {a['frames']} | {a['abs_rel']:.3f} | {a['delta1']:.3f} | "
                    f"{a['normalized_inverse_depth_mae']:.3f} |"
                )
    lines += ablation_lines(methods)
    lines += diagnostics_lines(document.get("diagnostics"))
    lines += val_lines(document.get("val"), methods)
    lines += zero_shot_lines(document.get("zero_shot"), methods)
    lines += horizon_lines(document.get("horizons"))
    lines += closed_loop_lines(document.get("closed_loop"), figures.get(CLOSED_LOOP_FIGURE))
    lines += choices_lines(run.get("choices"))
    lines += ["", "## Targets", ""] + targets_lines(methods)
    lines += ["", "## What was run", ""]
    for key, value in run.items():
        if key not in ("lpips_note", "splits", "depth", "choices"):
            lines.append(f"- {key}: {json.dumps(value) if isinstance(value, dict) else value}")
    others = {
        caption: path
        for caption, path in figures.items()
        if caption not in ("ATE against training minutes", CLOSED_LOOP_FIGURE)
    }
    if others:
        lines += ["", "## Figures", ""] + [f"![{caption}]({path})" for caption, path in others.items()]
    return "\n".join(lines) + "\n"


def val_choices(
    planners: dict[str, dict | None], training: dict[str, dict], swam_config: dict | None = None
) -> list[dict]:
    """run.choices of scores.json: every setting a rule chose on the val queries, for each training run, with the
    val figures it chose by, and the settings that are fixed (chosen earlier on val by a bench, or not chosen).
    `planners`: training run -> its SWAM checkpoint's planner.json; `training`: run.training; `swam_config`: the
    checkpoint's train_config.json."""
    choices = []
    for run, planner in planners.items():
        choice = (planner or {}).get("action_source_choice")
        if choice:
            choices.append(
                {
                    "what": "SWAM's action source",
                    "run": run,
                    "rule": "the lower val ATE, `swam train` after training",
                    "chosen": planner.get("sampling", {}).get("action_source"),
                    "val": {"ate": choice["val_ate"], "queries": choice["val_queries"]},
                }
            )
    nomad = training.get("nomad") or {}
    if nomad.get("temperature_val_ate"):
        choices.append(
            {
                "what": "NoMaD's sampling temperature",
                "run": "0",
                "rule": "the lowest val ATE, `swam baselines`",
                "chosen": nomad.get("temperature"),
                "val": {"ate": nomad["temperature_val_ate"]},
            }
        )
    for name in ("gnm", "nomad", "condition_encoder_only"):
        trained = training.get(name) or {}
        if trained.get("kept_step") is not None:
            choices.append(
                {
                    "what": f"{name}'s weights",
                    "run": "0",
                    "rule": "those of the lowest val loss, measured along training",
                    "chosen": f"step {trained['kept_step']} of {trained.get('steps')}",
                    "val": {"loss": trained.get("best_val_loss")},
                }
            )
    choices += [
        {
            "what": "training goals at several distances (GOAL_STEPS)",
            "run": "0",
            "rule": "the lower val ATE without and with them, one training run each (bench/bench_goal_reading.py, "
            "`swam train --goal-steps`; the figures: docs/results.md)",
            "chosen": {
                "gnm": (training.get("gnm") or {}).get("goal_steps"),
                "nomad": (training.get("nomad") or {}).get("goal_steps"),
                "swam": (swam_config or {}).get("condition_goal_steps"),
            },
            "val": None,
        },
    ]
    if nomad.get("candidate_temperature_val_ate"):
        choices.append(
            {
                "what": "NWM+NoMaD's candidate temperature",
                "run": "0",
                "rule": "the lowest val ATE of nwm_nomad_x16, on the first val queries (`swam baselines`)",
                "chosen": nomad["candidate_temperature"],
                "val": {
                    "ate": nomad["candidate_temperature_val_ate"],
                    "queries": nomad.get("candidate_temperature_val_queries"),
                },
            }
        )
    return choices


def choices_lines(choices: list[dict] | None) -> list[str]:
    if not choices:
        return []
    lines = [
        "",
        "## Choices made on val",
        "",
        "Every setting below was chosen by a rule that reads the val queries only, before test was scored; the "
        "figures are the val ones it chose by (`run.choices`).",
        "",
        "| what | training run | rule | chosen | val |",
        "|---|---|---|---|---|",
    ]

    def rounded(value):
        if isinstance(value, float):
            return round(value, 3)
        if isinstance(value, dict):
            return {k: rounded(v) for k, v in value.items()}
        return value

    for c in choices:
        val = json.dumps(rounded(c["val"])) if c["val"] is not None else "—"
        chosen = json.dumps(c["chosen"]) if isinstance(c["chosen"], dict) else c["chosen"]
        lines.append(f"| {c['what']} | {c['run']} | {c['rule']} | {chosen} | {val} |")
    return lines


def _trained_as(method: str) -> str:
    """The training report a method's row shows: the world-model planners show their world model's."""
    return "world_model" if method.startswith("nwm_") else method


def diagnostics_lines(diagnostics: dict | None) -> list[str]:
    """How much each joint model's actions follow the conditions (swam_pipeline.diagnostics)."""
    if not diagnostics:
        return []
    lines = [
        "",
        "## Do the actions read the conditions?",
        "",
        "Sensitivity: the planned path's change when the goal is replaced by another query's, or start and goal are "
        "swapped, as a fraction "
        "of the true path's change (1: as much as the world says; near 0: the actions ignore the conditions). x0 ATE: "
        "the model's estimate "
        "of the clean actions at the first sampling step (t = T, the posterior mean given start and goal), the middle "
        "step and the last, "
        "before VGAR. VGAR given: the ATE of VGAR's actions for the same sample when the final-layer pass it reads "
        "sees the predicted frames, the blend of start and goal latents instead (nothing beyond the conditions) or "
        "the true frames (an oracle): whether its actions use the frames the model predicts. One sampling seed.",
        "",
        "| model | queries | goal replaced | start and goal swapped | x0 ATE at t = T | mid | last "
        "| VGAR given predicted frames | blend | true frames (oracle) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, d in diagnostics.items():
        x0, vgar = d["x0_ate"], d.get("vgar_frames_ate") or {}
        lines.append(
            f"| {name} | {d['queries']} | {d['goal_replaced']:.2f} | {_fmt(d.get('start_goal_swapped'))} | "
            f"{x0['t=T']:.2f} | {x0['mid']:.2f} | {x0['end']:.2f} | "
            + " | ".join(_fmt(vgar.get(frames)) for frames in ("predicted", "blend", "true"))
            + " |"
        )
    return lines


def summary_over_runs(
    document: dict, training_runs: dict[str, dict] | None = None, variants: dict[str, dict] | None = None
) -> dict:
    """The zero-shot (or val) part of scores.json, from the scores.json of the run that planned those queries with
    the trained models and, from `make seeds`, of the other training runs' models on them ({label: scores.json}):
    then each method's figures are the mean over the training runs, with ate_runs and ate_std (over the runs) beside
    them. `variants` ({name: scores.json}, from `make ablation`): each ablation variant's own row, one training run."""
    keys = ("ate", "rpe", "success@1.0", "success@0.5", "success@0.25", "psnr", "seeds")
    styles = document["run"].get("styles")
    runs = {"0": document, **(training_runs or {})}
    methods = {}
    for name in document["methods"]:
        scored = {label: run["methods"][name] for label, run in runs.items() if name in run["methods"]}
        summary = {key: document["methods"][name].get(key) for key in keys}
        if len(scored) > 1:
            for key in keys[:-1]:
                summary[key] = _mean(m.get(key) for m in scored.values())
            ates = [m["ate"] for m in scored.values()]
            summary |= {"training_runs": list(scored), "ate_runs": ates, "ate_std": _std(ates, 1)}
        methods[name] = summary
    rows = [{**row, "run": label} for label, run in runs.items() for row in run.get("per_query", [])]
    for name, variant in (variants or {}).items():
        if name in variant["methods"] and name not in methods:
            methods[name] = {key: variant["methods"][name].get(key) for key in keys}
            rows += [{**row, "run": "0"} for row in variant.get("per_query", []) if row["method"] == name]
    for name, summary in methods.items():
        summary["spread"] = (
            "training runs"
            if len(summary.get("training_runs", [])) > 1
            else "none (deterministic)"
            if name in DETERMINISTIC
            else "sampling seeds"
        )
    add_comparisons(methods, rows)
    floor = ate_table(rows, "mean_path")
    for name, summary in methods.items():
        learned = name != "mean_path" and name not in ORACLES
        summary["vs_mean_path_interval"] = paired_interval(floor, ate_table(rows, name)) if learned and floor else None
    add_headroom(methods)
    return {
        "dataset": "+".join(styles) if styles else document["run"].get("dataset"),
        "queries": document["run"].get("queries"),
        "methods": methods,
        "per_query": compact_per_query(rows),
    }


def first_run_ate(method: dict | None) -> float | None:
    """A method's ATE from the run's own models (training run "0"): the models the zero-shot row plans with."""
    if not method:
        return None
    runs = dict(zip(method.get("training_runs", []), method.get("ate_runs", [])))
    return runs.get("0", method.get("ate"))


def zero_shot_lines(zero_shot: dict | None, methods: dict | None = None) -> list[str]:
    """Table 4's layout: each method zero-shot on the unseen style, beside its ATE in distribution (the same models:
    the run's own, or the mean over the training runs where `make seeds`' models were scored there too) and the mean
    path's zero-shot ATE."""
    if not zero_shot:
        return []
    return _beside_test_lines(
        zero_shot,
        methods,
        "## Zero-shot: an unseen scene style (Table 4 analogue)",
        f"The models trained above, without retraining, on {zero_shot['queries']} queries of an unseen scene style "
        f"(dataset `{zero_shot['dataset']}`, its run in the zero_shot/ folder); the mean path is the training "
        "set's. Paper (HuRoN): SWAM zero-shot ATE 2.94 / RPE 0.85 against NWM+NoMaD (x16) trained there 3.73 / 0.95.",
        ("ATE in distribution (these models)", "zero-shot"),
        "one unseen style",
    )


def val_lines(val: dict | None, methods: dict | None = None) -> list[str]:
    """Each method on the run's val queries (in distribution, where choices are made), beside its test ATE and the
    mean path's val ATE: whether it does better than the mean path, judged without reading test."""
    if not val:
        return []
    return _beside_test_lines(
        val,
        methods,
        "## Val: in distribution, where choices are made",
        f"The same models on the run's {val['queries']} val queries (`make val`, its run in the val/ folder): whether "
        "each method beats the mean path is judged here, not on test.",
        ("ATE test (these models)", "val"),
        "one val split",
    )


def _beside_test_lines(
    summary: dict, methods: dict | None, heading: str, intro: str, labels: tuple[str, str], scope: str
) -> list[str]:
    """A table of each method's figures on other queries than test (an unseen style's, val's) beside its test ATE
    and the mean path's ATE there; `labels`: the test column's heading and the other queries' name."""
    methods = methods or {}
    other = summary["methods"]
    floor = (other.get("mean_path") or {}).get("ate")
    runs = max((len(m.get("training_runs", ["0"])) for m in other.values()), default=1)
    seen_label, where = labels
    lines = [
        "",
        heading,
        "",
        intro + (f" ± is the std over {runs} training runs, each scored there." if runs > 1 else ""),
        "",
        f"| method | {seen_label} | ATE {where} | share of the headroom {where} | RPE {where} | success@1.0 {where} | "
        f"{where} ATE - mean path's [paired 95 % interval] | seeds |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def with_spread(ate, m: dict | None) -> str:
        several = len((m or {}).get("training_runs", [])) > 1 and (m or {}).get("ate_std") is not None
        return _fmt(ate) + (f" ± {m['ate_std']:.2f}" if several else "")

    for name, m in sorted(other.items(), key=lambda item: item[1]["ate"]):
        gap = "—" if name == "mean_path" or floor is None else f"{m['ate'] - floor:+.2f}"
        if m.get("vs_mean_path_interval"):
            gap += " [{:+.2f}, {:+.2f}]".format(*m["vs_mean_path_interval"]["interval"])
        seen = methods.get(name)
        several = len(m.get("training_runs", [])) > 1
        in_distribution = with_spread((seen or {}).get("ate"), seen) if several else _fmt(first_run_ate(seen))
        lines.append(
            f"| {_name_cell(name)} | {in_distribution} | {with_spread(m['ate'], m)} | {_share_cell(m)} | "
            f"{_fmt(m['rpe'])} | {_fmt(m['success@1.0'])} | {gap} | {len(m['seeds'])} |"
        )
    if floor is not None:
        intervals = {
            name: m["vs_mean_path_interval"]
            for name, m in other.items()
            if name != "mean_path" and name not in ORACLES and m.get("vs_mean_path_interval")
        }
        below = sorted(name for name, v in intervals.items() if v["interval"][1] < 0)
        above = sorted(name for name, v in intervals.items() if v["interval"][0] > 0)
        standing = (
            f"below the mean path's {where} ATE ({floor:.2f}): {', '.join(below) or 'none'}; above it: "
            f"{', '.join(above) or 'none'}; every other learned method ties with it"
        )
        if runs > 1:
            verdict = f"By a paired 95 % interval over {where} trajectories and {runs} training runs, {standing}."
            caveat = f"{scope.capitalize()}."
        else:
            verdict = (
                f"One training run: no method is ranked against the mean path. By a paired 95 % interval over "
                f"{where} trajectories alone (blind to how another training run would score), {standing}."
            )
            caveat = f"{scope.capitalize()}."
        lines += ["", f"{verdict} {caveat}"]
    return lines


def horizon_lines(horizons: dict | None) -> list[str]:
    """The long-horizon table (the paper's M9): per plan horizon, SWAM's scores on the test queries with the goal that
    far ahead, beside the training episodes' mean path at that horizon."""
    if not horizons:
        return []
    lines = [
        "",
        "## Long horizons",
        "",
        "Plans of H steps (`swam denoise --horizon H`, a model trained on several segment lengths) on the test "
        "queries with the goal H steps ahead (`swam decode --horizons`); the mean path is the training episodes' at "
        "that horizon. Success thresholds are in waypoint units at every horizon.",
        "",
        "| horizon | queries | SWAM ATE | SWAM RPE | SWAM success@1.0 | mean path ATE | "
        "oracle_goal_pose ATE (oracle) | SWAM's share of the headroom | SWAM time (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    spread = lambda m: f" ± {m['ate_std']:.2f} (seeds)" if len(m.get("seeds", [])) > 1 and "ate_std" in m else ""  # noqa: E731
    for horizon, methods in sorted(horizons.items(), key=lambda item: int(item[0])):
        swam, floor = methods.get("swam") or {}, methods.get("mean_path") or {}
        oracle = methods.get(HEADROOM_ORACLE) or {}
        lines.append(
            f"| {horizon} | {swam.get('queries', '—')} | {_fmt(swam.get('ate'))}{spread(swam)} | "
            f"{_fmt(swam.get('rpe'))} | {_fmt(swam.get('success@1.0'))} | {_fmt(floor.get('ate'))} | "
            f"{_fmt(oracle.get('ate'))} | {_share_cell(swam)} | {_fmt(swam.get('time_s'), 3)} |"
        )
    return lines


CLOSED_LOOP_FIGURE = "driven paths over the scene map"


def closed_loop_lines(closed_loop: dict | None, figure: str | None) -> list[str]:
    """The closed-loop table: every method of navigate.json (and sim.json's, across processes), overall and per
    goal band."""
    if not closed_loop:
        return []
    runs = closed_loop["runs"]
    first = next(iter(runs.values()))
    bands = sorted({band for run in runs.values() for m in run["methods"].values() for band in m["bands"]}, key=int)
    navigation = first["config"]["navigation"]
    lines = [
        "",
        "## Closed loop: driving to the goal image",
        "",
        f"Each method drives the embedded world's robot from a start pose to the pose its goal image was rendered at "
        f"({first['split']} scenes; goal bands {', '.join(bands)} frames of the drive; success within "
        f"{navigation['success_radius_units']:g} waypoint unit of the goal before "
        f"{navigation['step_limit_factor']:g}x the band's steps; touching an obstacle ends an episode). Means over "
        "episodes with bootstrap 95 % intervals; "
        "SPL is success weighted by the route's length over the length driven. `oracle` knows the robot's pose: a "
        "ceiling, not a method. Rows from `swam sim` drove the same episodes across processes over zenoh, the "
        "planner's latency in the loop (clock as stated).",
        "",
        "| method | loop | episodes | success | SPL | final distance (m) | collisions | "
        + " | ".join(f"success, band {b}" for b in bands)
        + " | planning s / step |",
        "|---|---|---|---|---|---|---|" + "---|" * len(bands) + "---|",
    ]

    def cell(value: dict, digits: int = 2) -> str:
        low, high = value["ci95"]
        return f"{value['mean']:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"

    spread_lines = []
    for loop, run in runs.items():
        for name, per_run in (run.get("training_runs") or {}).items():
            if len(per_run) > 1:
                success = np.array([r["success"] for r in per_run.values()])
                spl = np.array([r["spl"] for r in per_run.values()])
                spread_lines.append(
                    f"| {name} | {len(per_run)} | {success.mean():.2f} ± {success.std(ddof=1):.2f} | "
                    f"{spl.mean():.2f} ± {spl.std(ddof=1):.2f} | "
                    + ", ".join(f"{r['success']:.2f}" for r in per_run.values())
                    + " |"
                )
        ranked = sorted(run["methods"].items(), key=lambda item: -item[1]["all"]["success"]["mean"])
        for name, m in ranked:
            a = m["all"]
            band_cells = " | ".join(
                f"{m['bands'][b]['success']['mean']:.2f}" if b in m["bands"] else "—" for b in bands
            )
            lines.append(
                f"| {name} | {loop} | {a['episodes']} | {cell(a['success'])} | {cell(a['spl'])} | "
                f"{cell(a['final_distance_m'])} | {cell(a['collisions'])} | {band_cells} | "
                f"{a['planning_s_per_step']:.3f} |"
            )
    if spread_lines:
        lines += [
            "",
            "Over training runs (the run and `make seeds`' models, each driving the same episodes; ± the std over "
            "training runs):",
            "",
            "| method | training runs | success | SPL | success per run |",
            "|---|---|---|---|---|",
            *spread_lines,
        ]
    if figure:
        lines += ["", f"![{CLOSED_LOOP_FIGURE}]({figure})"]
    return lines


def ablation_lines(methods: dict) -> list[str]:
    """The Table 5 analogue, when `make ablation` has trained variants beside the full model."""
    if not any(name in methods for name in (*ABLATION_ROWS, *EXTRA_ABLATIONS) if name != "swam"):
        return []
    tick = lambda on: "✓" if on else ""  # noqa: E731
    lines = [
        "",
        "## Ablation (Table 5 analogue)",
        "",
        "Each variant trained with the full model's budget on the same data, scored on the same queries; ± is the "
        "std over training runs where the variant was trained several times (`make ablation-seeds-<name>`), else "
        "over sampling seeds of one model.",
        "",
        "| depth | TSR | VGAR | method | ATE | RPE | PSNR (dB) | SWAM is | paper ATE / RPE / PSNR (RECON) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, (flags, paper) in ABLATION_ROWS.items():
        if name in methods:
            m = methods[name]
            lines.append(
                f"| {' | '.join(tick(f) for f in flags)} | {name} | {_ate_cell(m)} | {_fmt(m['rpe'])} | "
                f"{_fmt(m['psnr'])} | {m.get('vs_swam') or '—'} | "
                f"{paper[0]:.2f} / {paper[1]:.2f} / {paper[2]:.2f} |"
            )
    for name, description in EXTRA_ABLATIONS.items():
        if name in methods:
            m = methods[name]
            lines.append(
                f"| | | | {name}: {description} | {_ate_cell(m)} | {_fmt(m['rpe'])} | {_fmt(m['psnr'])} | "
                f"{m.get('vs_swam') or '—'} | — |"
            )
    return lines


def targets_lines(methods: dict) -> list[str]:
    """SWAM against every baseline and the speed target, as measured (never claimed without the figure)."""
    swam = methods.get("swam")
    if swam is None:
        return ["- SWAM was not scored."]
    lines = []
    others = {name: m for name, m in methods.items() if name not in SWAM_VARIANTS and name not in ORACLES}
    if others:
        best_name, best = min(others.items(), key=lambda item: item[1]["ate"])
        lines.append(
            f"- SWAM against the best baseline, {best_name}: {best.get('vs_swam')} "
            f"(SWAM {_ate_cell(swam)}, {best_name} {_ate_cell(best)}{_interval_text(best)})."
        )
        wording = {
            "better": "SWAM better than",
            "tie": "SWAM tied with",
            "worse": "SWAM worse than",
            "not ranked (one training run)": "not ranked against SWAM (one training run)",
        }
        for verdict, text in wording.items():
            names = sorted(name for name, m in others.items() if m.get("vs_swam") == verdict)
            if names:
                lines.append(f"- {text}: {', '.join(names)}.")
    nwm = methods.get("nwm_nomad_x16")
    if nwm is not None and swam["time_s"]:
        ratio = nwm["time_s"] / swam["time_s"]
        lines.append(
            f"- SWAM at least 10x faster per episode than nwm_nomad_x16: {'met' if ratio >= 10 else 'MISSED'} "
            f"({ratio:.1f}x: "
            f"{nwm['time_s']:.2f} s against SWAM's {swam['time_s']:.3f} s, each from the two RGB images to the "
            f"actions)."
        )
    else:
        lines.append("- SWAM at least 10x faster than nwm_nomad_x16: not measured (nwm_nomad_x16 was not run).")
    return lines


def plot_closed_loop(shown: list[dict], folder) -> str:
    """The driven-path figure (navigation.path_figure's data) as closed_loop.png in `folder`; returns its name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(shown), figsize=(3.6 * len(shown), 3.8), squeeze=False)
    for ax, item in zip(axes[0], shown):
        for x, y, r in item["circles"]:
            ax.add_patch(plt.Circle((x, y), r, color="0.6"))
        for x0, y0, x1, y1 in item["segments"]:
            ax.plot([x0, x1], [y0, y1], color="0.4", lw=2)
        route = np.asarray(item["route"])
        ax.plot(route[:, 0], route[:, 1], "--", color="black", lw=1.2, label="route")
        ax.add_patch(plt.Circle(route[-1], item["goal_radius_m"], fill=False, ls=":", color="black"))
        for method, path in item["paths"].items():
            path = np.asarray(path)
            ax.plot(path[:, 0], path[:, 1], "-", lw=1.2, label=method)
        ax.plot(*route[0], "ko", ms=4)
        ax.plot(*route[-1], "k*", ms=9)
        ax.set_xlim(*item["window"][0])
        ax.set_ylim(*item["window"][1])
        ax.set_aspect("equal")
        ax.set_title(f"{item['episode']} (goal {item['band']} frames on)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=6, loc="best")
    fig.suptitle("driven paths (m, world frame): start ●, goal ★ and its success radius, obstacles grey", fontsize=9)
    fig.tight_layout()
    fig.savefig(folder / "closed_loop.png", dpi=120)
    plt.close(fig)
    return "closed_loop.png"


def plot_figures(document: dict, strip: dict | None, folder) -> dict[str, str]:
    """PNG figures in `folder`: success curves, predicted against true paths, a strip of predicted against true
    frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = {}
    budget = document.get("budget")
    if budget:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
        for ax, split in zip(axes, ("val", "test")):
            for name, points in budget["methods"].items():
                points = sorted(points, key=lambda point: point["minutes"])
                ax.plot([p["minutes"] for p in points], [p[f"{split}_ate"] for p in points], "-o", ms=3, label=name)
            ax.set_xscale("log")
            minutes = sorted({p["minutes"] for points in budget["methods"].values() for p in points})
            ax.set_xticks(minutes, [f"{m:g}" for m in minutes])
            ax.minorticks_off()
            ax.set_xlabel("training budget (minutes of wall clock)")
            ax.set_title(f"{split} queries", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("ATE (waypoint units)")
        axes[0].legend(fontsize=7)
        fig.suptitle(f"ATE against training minutes ({budget.get('machine', '')})", fontsize=9)
        fig.tight_layout()
        fig.savefig(folder / "budget.png", dpi=120)
        plt.close(fig)
        figures["ATE against training minutes"] = "budget.png"
    shown = (document.get("closed_loop") or {}).get("figure")
    if shown:
        figures[CLOSED_LOOP_FIGURE] = plot_closed_loop(shown, folder)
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
                    ax.plot(
                        [0] + [p[1] for p in pred["pred_xy"]], [0] + [p[0] for p in pred["pred_xy"]], "-", label=method
                    )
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
                ax.imshow(
                    images[c],
                    cmap="inferno" if images[c].ndim == 2 else None,
                    vmin=-1 if images[c].ndim == 2 else None,
                    vmax=1 if images[c].ndim == 2 else None,
                )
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
