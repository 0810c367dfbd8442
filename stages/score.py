"""swam score: every method's plans against the true paths of the test queries (the NWM protocol) -> 06_scores.mcap,
scores.json, report.md.

Reads SWAM's plans (05_plan.mcap, every sampling seed) and the baselines' (05_baselines.mcap) of the
run and of each training-seed run under <run>/seeds/<k> (`make seeds`: the report's spread over
training runs) and each ablation variant under <run>/ablation/<name>; SWAM's denoised latents
(04_denoised.mcap) and the world model's chosen rollouts (/baselines/rollout), whose frames it
decodes to score them against the true frames. This is the one stage that reads the test split's
answers: every choice before it was made on val. Writes per-query metrics (/scores/query),
scores.json and report.md with PNG figures in <run>/report/. The scoring is swam_pipeline.evaluation's.
"""

from __future__ import annotations

import argparse
import json
import pathlib

from stages.arguments import add_device_argument, add_split_argument
from stages.progress import report
from stages.closed_loop import closed_loop_files, closed_loop_summary
from stages.run_description import run_info
from stages.run_folder import (
    BASELINES,
    CHECKPOINT,
    DECODED,
    DENOISED,
    PLAN,
    REPORT,
    SCORES,
    SCORES_JSON,
    fingerprint,
    horizon_of,
    longer_horizon_files,
    read_run_file,
    record_provenance,
    up_to_date,
)
from stages.score_parts import (
    BUDGET_JSON,
    ScoredRun,
    condition_diagnostics,
    frame_metrics,
    write_query_metrics,
    write_report,
)
from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.evaluation import PlanSet, query_truth, score_plans, score_recording
from swam_pipeline.evaluation.frame_metrics import SCORED_FRAMES
from swam_pipeline.evaluation.queries import attach_frame_metrics, horizon_summary
from swam_pipeline.evaluation.report import horizon_lines
from swam_pipeline.evaluation.scores import scores_document, summary_over_runs
from swam_pipeline.lpips import ALEXNET_FILE, LINEAR_FILE, load_lpips
from swam_pipeline.mcap_io import ChannelWriter

NAME = "score"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--run-dir", type=pathlib.Path, help="a pipeline run folder")
    target.add_argument(
        "--recording", type=pathlib.Path, help="a `swam live` recording: its plans against the recorded /robot/pose"
    )
    parser.add_argument(
        "--out",
        type=pathlib.Path,
        help="with --recording: where scores.json and report.md go (default: <recording>_scores/)",
    )
    parser.add_argument("--ckpt", type=pathlib.Path, help="checkpoint folder (default: <run-dir>/ckpt)")
    parser.add_argument("--no-frames", action="store_true", help="skip decoding the predicted frames (no PSNR/SSIM)")
    parser.add_argument(
        "--no-diagnostics",
        action="store_true",
        help="skip the joint models' condition diagnostics (sensitivity, x0 ATE along sampling)",
    )
    parser.add_argument(
        "--lpips-weights",
        type=pathlib.Path,
        help=f"folder with {ALEXNET_FILE} and {LINEAR_FILE} (LPIPS AlexNet v0.1); without it LPIPS is null",
    )
    add_split_argument(parser)
    add_device_argument(parser)
    parser.add_argument("--force", action="store_true")


def _json(path: pathlib.Path) -> dict:
    return json.loads(path.read_text())


def run(args: argparse.Namespace) -> int:
    if args.recording:
        out = args.out or args.recording.with_name(f"{args.recording.stem}_scores")
        document = score_recording(args.recording)
        out.mkdir(parents=True, exist_ok=True)
        write_report(out, document, None)
        report(
            NAME,
            f"wrote {out / SCORES_JSON} and {out / REPORT}: {document['run']['queries']} plans scored "
            f"({document['run']['unscored_plans']} without the path that followed); {_ate_table(document)}",
        )
        return 0
    scored = ScoredRun(args.run_dir, args.ckpt or args.run_dir / CHECKPOINT)
    if not scored.plan_files:
        raise InputError(scored.run_dir, f"nothing to score: no {PLAN} (swam refine) or {BASELINES} (swam baselines)")
    run_dir, checkpoint = scored.run_dir, scored.checkpoint
    config = {
        "frames": not args.no_frames,
        "diagnostics": not args.no_diagnostics,
        "ckpt": str(checkpoint.resolve()),
        "lpips": str(args.lpips_weights.resolve()) if args.lpips_weights else None,
        "scored_frames": SCORED_FRAMES,
        "training_runs": [label for label, _ in scored.training_runs],
    }
    if args.split != "test":
        config["split"] = args.split
    horizon_plans = longer_horizon_files(run_dir, PLAN)
    digest = fingerprint(
        NAME,
        config,
        [
            run_dir / DECODED,
            *[folder / DENOISED for folder in scored.frame_runs],
            *[path for _, path in scored.plan_files],
            *horizon_plans,
            scored.zero_shot,
            *scored.zero_shot_runs.values(),
            *scored.zero_shot_variants.values(),
            *scored.val_scores.values(),
            run_dir / BUDGET_JSON,
            *closed_loop_files(run_dir),
        ],
    )
    output = run_dir / SCORES
    if (
        not args.force
        and up_to_date(output, digest)
        and (run_dir / SCORES_JSON).is_file()
        and (run_dir / REPORT).is_file()
    ):
        report(NAME, f"{output} is up to date")
        return 0

    decoded = read_run_file(run_dir / DECODED)
    truth = query_truth(decoded, args.split)
    plan_sets = []
    for label, path in scored.plan_files:
        plans = [record.message for record in read_run_file(path).messages([channels.PLAN.topic])]
        for plan in plans:
            plan.method = plan.method or "swam"
        plan_sets.append(PlanSet(path, plans, label))
    scores = score_plans(decoded, plan_sets, args.split, truth)
    lpips, lpips_note = load_lpips(args.lpips_weights)
    image_metrics, strip, floors = ({}, None, {}) if args.no_frames else frame_metrics(scored, decoded, lpips, args)
    attach_frame_metrics(scores, image_metrics)
    diagnostics = {} if args.no_diagnostics else condition_diagnostics(scored, truth, args)

    info = run_info(
        run_dir, checkpoint, decoded, list(decoded.episodes()), len(truth), scored.nwm, scored.ablations, args.split
    )
    document = scores_document(scores, {**info, "lpips_note": lpips_note}, floors)
    document["diagnostics"] = diagnostics
    if horizon_plans:
        own = [run_dir / PLAN] if (run_dir / PLAN).is_file() else []
        document["horizons"] = horizon_summary(
            decoded,
            {
                horizon_of(path): (path, [r.message for r in read_run_file(path).messages([channels.PLAN.topic])])
                for path in own + horizon_plans
            },
        )
    if scored.zero_shot.is_file():
        document["zero_shot"] = summary_over_runs(
            _json(scored.zero_shot),
            {label: _json(path) for label, path in scored.zero_shot_runs.items()},
            {name: _json(path) for name, path in scored.zero_shot_variants.items()},
        )
    if "0" in scored.val_scores:
        val = {label: _json(path) for label, path in scored.val_scores.items()}
        document["val"] = summary_over_runs(val.pop("0"), val)
    if (run_dir / BUDGET_JSON).is_file():
        document["budget"] = _json(run_dir / BUDGET_JSON)
    closed_loop = closed_loop_summary(run_dir)
    if closed_loop:
        document["closed_loop"] = closed_loop
    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        write_query_metrics(writer, scores, truth, {method for method, _, _ in image_metrics})
        write_report(run_dir, document, strip)
    report(NAME, f"wrote {output}, {run_dir / SCORES_JSON} and {run_dir / REPORT}: {_ate_table(document)}")
    return 0


def _ate_table(document: dict) -> str:
    table = ", ".join(
        f"{name} ATE {m['ate']:.2f}"
        for name, m in sorted(document["methods"].items(), key=lambda item: item[1]["ate"])
    )
    horizons = document.get("horizons")
    if horizons:
        table += "\n" + "\n".join(horizon_lines(horizons)).strip()
    return table
