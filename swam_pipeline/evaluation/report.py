"""report.md from scores.json: the tables, the choices made on val, the diagnostics and the targets."""

from __future__ import annotations

import json
import numpy as np
from swam_pipeline.baselines.nwm import PREVIOUS_RULES
from swam_pipeline.baselines.oracle import HEADROOM_ORACLE, ORACLES
from swam_pipeline.comparison import interval_text
from swam_pipeline.evaluation.scores import ABLATION_ROWS, EXTRA_ABLATIONS, PAPER_TABLE2, SWAM_VARIANTS, first_run_ate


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
    if name in PREVIOUS_RULES:
        return f"{name} (previous rule: {PREVIOUS_RULES[name][1]})"
    return f"{name} (oracle)" if name in ORACLES else name


def _by_ate(methods: dict) -> list[tuple[str, dict]]:
    """The rows by ATE, each previous-rule row right after the row of the rule that replaced it."""

    def key(item):
        name, m = item
        beside = PREVIOUS_RULES.get(name, (None,))[0]
        return (methods[beside]["ate"], 1) if beside in methods else (m["ate"], 0)

    return sorted(methods.items(), key=key)


def _batched_text(batched: dict | None) -> str:
    """The world-model planners' time a query with their rollouts batched, beside the sequential time charged."""
    if not batched:
        return ""
    return (
        " With the rollouts batched instead, a query took "
        + ", ".join(f"{method} {seconds:.3f} s" for method, seconds in batched.items())
        + " (test queries, training run 0)."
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
        [r["seconds"] / 60 for r in runs if r.get("seconds") is not None],
        [r["steps"] for r in runs if r.get("steps") is not None],
    )

    def span(values, fmt):
        if not values:
            return "?"
        low, high = min(values), max(values)
        return fmt(low) if low == high else f"{fmt(low)}-{fmt(high)}"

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
    for name, m in _by_ate(methods):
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
            f"World-model planners: {run.get('world_model_timing', 'rollouts as timed')}."
            + _batched_text(run.get("world_model_batched_seconds")),
            "",
            "| method | time / episode (s) | parts (s) |",
            "|---|---|---|",
        ]
        for name, m in sorted(timed.items(), key=lambda item: item[1]["time_s"] or 0):
            parts = ", ".join(f"{part} {seconds:.4f}" for part, seconds in m["time_breakdown"].items())
            lines.append(f"| {name} | {_fmt(m['time_s'], 3)} | {parts} |")
    lines += live_lines(run.get("live_bench"))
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
    lines += choices_lines(run.get("choices"), methods)
    lines += ["", "## Targets", ""] + targets_lines(methods)
    lines += stage_lines(run.get("stages"))
    lines += ["", "## What was run", ""]
    for key, value in run.items():
        if key not in ("lpips_note", "splits", "depth", "choices", "stages", "live_bench"):
            lines.append(f"- {key}: {json.dumps(value) if isinstance(value, dict) else value}")
    others = {
        caption: path
        for caption, path in figures.items()
        if caption not in ("ATE against training minutes", CLOSED_LOOP_FIGURE)
    }
    if others:
        lines += ["", "## Figures", ""] + [f"![{caption}]({path})" for caption, path in others.items()]
    return "\n".join(lines) + "\n"


def live_lines(live: dict | None) -> list[str]:
    """The run's live model over zenoh at a camera's rates (`swam live-bench`, live_bench.json)."""
    if not live:
        return []
    lines = [
        "",
        "### Live, at the camera's rate",
        "",
        f"`swam live` on loopback zenoh with {live['checkpoint']} ({live['why']}), {live.get('cores', '?')} cores: "
        "the run's frames replayed at each rate, each plan timed from its frame's publication to its arrival "
        "back (`swam live-bench`).",
        "",
        "| input | plans/s | frames dropped | latency median (s) | latency p90 (s) | in the bridge (s) |",
        "|---|---|---|---|---|---|",
    ]
    for rate in live["rates"]:
        parts = ", ".join(f"{k} {v:.3f}" for k, v in rate.get("bridge_parts_median_s", {}).items())
        lines.append(
            f"| {rate['input_hz']:g} Hz | {rate['plans_per_s']:.2f} | {rate['dropped']} of {rate['frames']} | "
            f"{_fmt(rate['latency_median_s'], 3)} | {_fmt(rate['latency_p90_s'], 3)} | {parts} |"
        )
    return lines


def stage_lines(stages: dict | None) -> list[str]:
    """The latest run of each stage on the folder: its wall time and peak resident memory (its stage_log.jsonl)."""
    if not stages:
        return []
    lines = [
        "",
        "## Stage time and memory",
        "",
        "The latest run of each stage on this folder (`stage_log.jsonl`): wall time, and the peak resident memory "
        "of its process (of rank 0's, where torchrun ran several).",
        "",
        "| stage | time (s) | peak RSS (MB) | processes |",
        "|---|---|---|---|",
    ]
    for name, row in stages.items():
        lines.append(f"| {name} | {row['seconds']:.0f} | {row['peak_rss_mb']:,.0f} | {row.get('processes', 1)} |")
    return lines


def choices_lines(choices: list[dict] | None, methods: dict | None = None) -> list[str]:
    if not choices:
        return []
    kept = [name for name in PREVIOUS_RULES if name in (methods or {})]
    lines = [
        "",
        "## Choices made on val",
        "",
        "Every setting below was chosen by a rule that reads the val queries only, before test was scored; the "
        "figures are the val ones it chose by (`run.choices`)."
        + (
            " Where a rule changed, the tables keep the previous rule's row beside the new one's: "
            + "; ".join(f"{name} beside {PREVIOUS_RULES[name][0]} ({PREVIOUS_RULES[name][1]})" for name in kept)
            + "."
            if kept
            else ""
        ),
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
    """The training report a method's row shows: the world-model planners show their world model's (a released
    model's rows, none: it was not trained here)."""
    return "world_model" if method.startswith("nwm_") and not method.endswith("_released") else method


def diagnostics_lines(diagnostics: dict | None) -> list[str]:
    """How much each joint model's actions follow the conditions (swam_pipeline.evaluation.diagnostics)."""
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

    for name, m in _by_ate(other):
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
            if name != "mean_path"
            and name not in ORACLES
            and name not in PREVIOUS_RULES
            and m.get("vs_mean_path_interval")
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
    others = {
        name: m
        for name, m in methods.items()
        if name not in SWAM_VARIANTS and name not in ORACLES and name not in PREVIOUS_RULES
    }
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
