"""swam score: every method's plans against the true paths of the test queries (the NWM protocol) -> 06_scores.mcap,
scores.json, report.md.

Reads SWAM's plans (05_plan.mcap, every sampling seed) and the baselines' (05_baselines.mcap) of the
run and of each training-seed run under <run>/seeds/<k> (`make seeds`: the report's spread over
training runs) and each ablation variant under <run>/ablation/<name>; SWAM's denoised latents
(04_denoised.mcap) and the world model's chosen rollouts (/baselines/rollout), whose frames it
decodes to score them against the true frames. This is the one stage that reads the test split's
answers: every choice before it was made on val. Writes per-query metrics (/scores/query),
scores.json and report.md with PNG figures in <run>/report/.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import pathlib

import numpy as np
import torch
from tqdm import tqdm

from stages.arguments import add_device_argument, add_split_argument
from stages.progress import report
from stages.run_folder import (
    DEPTH_MODEL,
    VAE,
    ABLATION,
    BASELINE_MODELS,
    BASELINES,
    CHECKPOINT,
    DECODED,
    DENOISED,
    DEPTH,
    LATENTS,
    NAVIGATE_JSON,
    NWM_METADATA,
    PLAN,
    REPORT,
    SCORES,
    SCORES_JSON,
    SCORE_MEMO,
    SEEDS,
    SIM_JSON,
    STAGE_METADATA,
    WORLD_MODEL,
    VAL,
    ZERO_SHOT,
    fingerprint,
    horizon_of,
    longer_horizon_files,
    read_run_file,
    record_provenance,
    tagged,
    up_to_date,
)
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder, atomic_write_text
from swam_pipeline.baselines.oracle import oracle_plans
from swam_pipeline.datasets.splits import selects
from swam_pipeline.depth import to_model_depth
from swam_pipeline.depth.base import METRIC_DEPTH
from swam_pipeline.errors import InputError
from swam_pipeline.datasets.actions import HORIZON, segment_waypoints
from swam_pipeline.frames import frames_at, mean_training_path, read_true_depth_frames, segment_poses, true_path
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.live import PREDICTED_FRAME_PERIOD_NS as LIVE_PERIOD_NS
from swam_pipeline.lpips import ALEXNET_FILE, LINEAR_FILE, load_lpips
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, from_timestamp, to_timestamp
from swam_pipeline.metrics import SUCCESS_THRESHOLDS, psnr, ssim
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner, read_planner_info
from swam_pipeline.proto.swam.metrics_pb2 import Metric, QueryMetrics
from swam_pipeline.scoring import (
    QueryScore,
    aggregate,
    horizon_lines,
    machine_description,
    plot_figures,
    report_markdown,
    scores_document,
    summary_over_runs,
    val_choices,
)
from swam_pipeline.tensors import from_tensor

NAME = "score"
# Written by bench/bench_budget.py: val and test ATE against training minutes, the report's main figure.
BUDGET_JSON = "budget.json"
# Frames 1-7 of the 8 predicted are scored; the 8th is the goal, which SWAM is given.
SCORED_FRAMES = 7
# Test queries the condition diagnostics run on (three plans each).
DIAGNOSTIC_QUERIES = 50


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


def closed_loop_files(run_dir: pathlib.Path) -> list[pathlib.Path]:
    """navigate.json, sim.json and their tagged siblings (--tag)."""
    return [
        path
        for name in (NAVIGATE_JSON, SIM_JSON)
        for path in ([run_dir / name] if (run_dir / name).is_file() else []) + sorted(run_dir.glob(tagged(name, "*")))
    ]


def _closed_loop(run_dir: pathlib.Path) -> dict | None:
    """navigate.json's summaries (in process) and sim.json's (across processes), for the report's closed-loop table;
    the episode lists stay in their files."""
    runs, figure = {}, None
    for path in closed_loop_files(run_dir):
        loop = "in process" if path.name.startswith(NAVIGATE_JSON.partition(".")[0]) else "zenoh"
        tag = path.stem.partition("_")[2]
        try:
            document = json.loads(path.read_text())
            summary = {key: document[key] for key in ("split", "config", "methods")}
            if loop == "in process" and not tag:
                summary["training_runs"] = _closed_loop_training_runs(run_dir, document)
        except (json.JSONDecodeError, KeyError, TypeError) as error:
            raise InputError(path, f"not a closed-loop summary ({type(error).__name__}: {error})") from None
        if loop == "zenoh":
            loop = f"zenoh, {document['config'].get('clock', '?')}" + (
                "" if document.get("complete", True) else ", incomplete"
            )
        runs[loop + (f" ({tag})" if tag else "")] = summary
        figure = figure or document.get("figure")
    return {"runs": runs, "figure": figure} if runs else None


def _closed_loop_training_runs(run_dir: pathlib.Path, document: dict) -> dict:
    """Each method's overall success and SPL per training run: the run's own navigate.json (training seed 0) and
    those of `make seeds` (<run>/seeds/<k>/navigate.json) driven on the same episode set."""
    per_run = {"0": document}
    for folder in sorted((run_dir / SEEDS).glob("*")):
        path = folder / NAVIGATE_JSON
        if path.is_file():
            other = json.loads(path.read_text())
            if other.get("config", {}).get("navigation") == document["config"]["navigation"]:
                per_run[folder.name] = other
    return {
        method: {
            run: {key: d["methods"][method]["all"][key]["mean"] for key in ("success", "spl")}
            for run, d in per_run.items()
            if method in d["methods"]
        }
        for method in document["methods"]
    }


def run(args: argparse.Namespace) -> int:
    if args.recording:
        return _score_recording(args.recording, args.out or args.recording.with_name(f"{args.recording.stem}_scores"))
    run_dir = args.run_dir
    checkpoint = args.ckpt or run_dir / CHECKPOINT
    # (training run, folder): the run itself is training seed 0; `make seeds` adds <run>/seeds/<k>.
    training_runs = [("0", run_dir)] + [
        (folder.name, folder) for folder in sorted((run_dir / SEEDS).glob("*")) if folder.is_dir()
    ]
    ablations = [
        folder
        for folder in sorted((run_dir / ABLATION).glob("*"))
        if (folder / PLAN).is_file() or (folder / BASELINES).is_file()
    ]
    # A variant's other training runs (make ablation-seeds-<name>): <variant>/seeds/<k>.
    ablation_runs = [
        (seed.name, seed) for folder in ablations for seed in sorted((folder / SEEDS).glob("*")) if seed.is_dir()
    ]
    plan_files = [
        (label, folder / name)
        for label, folder in [*training_runs, *(("0", folder) for folder in ablations), *ablation_runs]
        for name in (PLAN, BASELINES)
        if (folder / name).is_file()
    ]
    if not plan_files:
        raise InputError(run_dir, f"nothing to score: no {PLAN} (swam refine) or {BASELINES} (swam baselines)")
    frame_runs = [
        folder for folder in (run_dir, *ablations) if (folder / DENOISED).is_file() and (folder / PLAN).is_file()
    ]
    config = {
        "frames": not args.no_frames,
        "diagnostics": not args.no_diagnostics,
        "ckpt": str(checkpoint.resolve()),
        "lpips": str(args.lpips_weights.resolve()) if args.lpips_weights else None,
        "scored_frames": SCORED_FRAMES,
        "training_runs": [label for label, _ in training_runs],
    }
    if args.split != "test":
        config["split"] = args.split
    zero_shot = run_dir / ZERO_SHOT / SCORES_JSON
    # `make seeds`' models scored on the unseen style too: the zero-shot row's spread over training runs.
    zero_shot_runs = {
        label: folder / ZERO_SHOT / SCORES_JSON
        for label, folder in training_runs[1:]
        if (folder / ZERO_SHOT / SCORES_JSON).is_file()
    }
    # `make ablation`'s variants scored there as well: what moves the zero-shot ATE.
    zero_shot_variants = {
        folder.name: folder / ZERO_SHOT / SCORES_JSON
        for folder in ablations
        if (folder / ZERO_SHOT / SCORES_JSON).is_file()
    }
    # The same models on the run's val queries (make val), the run's and `make seeds`' models.
    val_scores = {
        label: folder / VAL / SCORES_JSON for label, folder in training_runs if (folder / VAL / SCORES_JSON).is_file()
    }
    horizon_plans = longer_horizon_files(run_dir, PLAN)
    digest = fingerprint(
        NAME,
        config,
        [
            run_dir / DECODED,
            *[folder / DENOISED for folder in frame_runs],
            *[path for _, path in plan_files],
            *horizon_plans,
            zero_shot,
            *zero_shot_runs.values(),
            *zero_shot_variants.values(),
            *val_scores.values(),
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
    episodes = {episode.name: episode for episode in decoded.episodes()}
    truth, reverse_truth = _query_truth(decoded, episodes, split=args.split)
    plans = []  # (training run, swam.Plan)
    for label, path in plan_files:
        for record in read_run_file(path).messages([channels.PLAN.topic]):
            record.message.method = record.message.method or "swam"
            plans.append((label, record.message))
    missing = sorted({p.id for _, p in plans} - set(truth))
    if missing:
        raise InputError(
            plan_files[0][1],
            f"plans for queries that are not {args.split} queries of the decoded run: {', '.join(missing[:3])}",
        )

    nwm = (
        read_run_file(run_dir / BASELINES).metadata(NWM_METADATA) if (run_dir / BASELINES).is_file() else None
    ) or {}
    lpips, lpips_note = load_lpips(args.lpips_weights)
    frames = _FrameScorer(run_dir, decoded, lpips, args.split)
    methods_of = {folder: _plan_method(folder) for folder in (run_dir, *ablations) if (folder / PLAN).is_file()}
    image_metrics, strip = {}, None  # (method, query id, seed) -> frame metrics
    if not args.no_frames:
        # resolved 04_denoised -> its frame metrics: a variant planning from the run's own samples shares them
        scored = {}
        for folder in frame_runs:
            method, samples_path = methods_of[folder], (folder / DENOISED).resolve()
            if samples_path not in scored:
                model = checkpoint if folder == run_dir else folder / CHECKPOINT
                score_samples = lambda: frames.score(  # noqa: E731
                    [r.message for r in read_run_file(samples_path).messages([channels.DENOISED.topic])],
                    Planner.from_pretrained(model, device=args.device),
                    method,
                )
                if folder == run_dir:  # scored every time: the report's strip comes from the run's own frames
                    scored[samples_path] = score_samples()
                else:
                    digest = fingerprint(
                        f"{NAME} frames",
                        {"lpips": config["lpips"], "scored_frames": SCORED_FRAMES, "split": args.split},
                        [samples_path, model, run_dir / DECODED, run_dir / DEPTH, run_dir / LATENTS],
                    )
                    memo = _memoized(folder, "frames", digest, lambda: frames.to_memo(score_samples()[0]), args.force)
                    scored[samples_path] = frames.from_memo(memo), None
            metrics, folder_strip = scored[samples_path]
            image_metrics.update({(method, *key): value for key, value in metrics.items()})
            strip = folder_strip if folder == run_dir else strip
        rollouts = (
            [r.message for r in read_run_file(run_dir / BASELINES).messages([channels.WORLD_MODEL_ROLLOUT.topic])]
            if (run_dir / BASELINES).is_file()
            else []
        )
        world_model = pathlib.Path(nwm.get("world_model") or run_dir / WORLD_MODEL)
        for method in dict.fromkeys(sample.method for sample in rollouts):
            metrics, _ = frames.score(
                [s for s in rollouts if s.method == method],
                Planner.from_pretrained(world_model, world_model=True, device=args.device),
                method,
            )
            image_metrics.update({(method, *key): value for key, value in metrics.items()})
    diagnostics = (
        {}
        if args.no_diagnostics
        else _condition_diagnostics(
            run_dir, checkpoint, methods_of, truth, reverse_truth, args.device, args.split, args.force
        )
    )
    scores = [
        QueryScore(
            p.id,
            p.method,
            int(p.seed),
            np.array([[w.x, w.y] for w in p.waypoints_units]),
            truth[p.id][0],
            float(p.planning_latency_s),
            image=image_metrics.get((p.method, p.id, int(p.seed)), {}) if label == "0" else {},
            run=label,
            time_breakdown={part.name: part.seconds for part in p.time_breakdown},
        )
        for label, p in plans
    ]
    mean_path = next((s.pred_xy for s in scores if s.method == "mean_path"), None)
    if mean_path is None:
        mean_path = mean_training_path(decoded, HORIZON)
    if mean_path is not None:
        scores += _oracle_scores(truth, sorted({p.id for _, p in plans}), mean_path)
    frame_methods = {method for method, _, _ in image_metrics}

    run_info = {
        **_run_info(run_dir, checkpoint, decoded, list(episodes.values()), len(truth), nwm, ablations, args.split),
        "lpips_note": lpips_note,
    }
    document = scores_document(scores, run_info, frames.floors())
    document["diagnostics"] = diagnostics
    if horizon_plans:
        own = [run_dir / PLAN] if (run_dir / PLAN).is_file() else []
        document["horizons"] = _horizon_scores(decoded, episodes, own + horizon_plans)
    if zero_shot.is_file():
        document["zero_shot"] = summary_over_runs(
            json.loads(zero_shot.read_text()),
            {label: json.loads(path.read_text()) for label, path in zero_shot_runs.items()},
            {name: json.loads(path.read_text()) for name, path in zero_shot_variants.items()},
        )
    if "0" in val_scores:
        val = {label: json.loads(path.read_text()) for label, path in val_scores.items()}
        document["val"] = summary_over_runs(val.pop("0"), val)
    if (run_dir / BUDGET_JSON).is_file():
        document["budget"] = json.loads((run_dir / BUDGET_JSON).read_text())
    closed_loop = _closed_loop(run_dir)
    if closed_loop:
        document["closed_loop"] = closed_loop
    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for s in scores:
            values = {"ate": s.ate, "rpe": s.rpe, "final_distance": s.final_distance, "time_s": s.time_s, **s.image}
            metrics = [Metric(name=k, value=float(v), available=True) for k, v in values.items()]
            metrics += [
                Metric(name=k, available=False)
                for k in ("lpips", "depth_lpips")
                if s.method in frame_methods and s.run == "0" and k not in values
            ]
            time_ns = truth[s.id][1]
            writer.write(
                channels.QUERY_METRICS,
                QueryMetrics(
                    timestamp=to_timestamp(time_ns),
                    query_id=s.id,
                    method=s.method if s.run == "0" else f"{s.method}@run{s.run}",
                    seed=s.seed,
                    metrics=metrics,
                ),
                time_ns,
            )
        _write_report(run_dir, document, strip)
    report(NAME, f"wrote {output}, {run_dir / SCORES_JSON} and {run_dir / REPORT}: {_ate_table(document)}")
    return 0


def _query_truth(
    decoded: ChannelReader, episodes: dict, horizon: int = HORIZON, split: str = "test"
) -> tuple[dict, dict]:
    """Query id -> (true waypoints, log time of its start frame, heading change at its goal), and -> the path from its
    goal back, for the queries of `split` with the goal `horizon` steps ahead."""
    truth, reverse_truth = {}, {}
    for record in decoded.messages([channels.SEGMENT.topic]):
        query = record.message
        if selects(query, split, horizon):
            episode = episodes[query.episode]
            position, yaw, waypoints = true_path(
                segment_poses(decoded, episode, query), episode.metric_waypoint_spacing
            )
            heading = float(np.angle(np.exp(1j * (yaw[-1] - yaw[0]))))
            truth[query.id] = (waypoints, record.log_time_ns, heading)
            reverse_truth[query.id] = segment_waypoints(
                position[::-1], yaw[::-1], 0, len(position) - 1, episode.metric_waypoint_spacing
            )
    return truth, reverse_truth


def _horizon_scores(decoded: ChannelReader, episodes: dict, paths: list[pathlib.Path]) -> dict:
    """horizons of scores.json: per plan horizon, the scores of the plans of `paths` (05_plan.mcap, 05_plan_h<H>.mcap)
    on the test queries with the goal that far ahead, beside the mean path of the training episodes at that horizon."""
    keys = (
        "ate",
        "ate_std",
        "rpe",
        *(f"success@{tau}" for tau in SUCCESS_THRESHOLDS),
        "time_s",
        "queries",
        "seeds",
        "headroom_share",
    )
    summary = {}
    for path in paths:
        horizon = horizon_of(path)
        truth, _ = _query_truth(decoded, episodes, horizon)
        plans = [r.message for r in read_run_file(path).messages([channels.PLAN.topic])]
        stray = sorted({p.id for p in plans} - set(truth))
        if stray:
            raise InputError(path, f"plans for queries that are not test queries of horizon {horizon}: {stray[0]}")
        scores = [
            QueryScore(
                p.id,
                p.method or "swam",
                int(p.seed),
                np.array([[w.x, w.y] for w in p.waypoints_units]),
                truth[p.id][0],
                float(p.planning_latency_s),
            )
            for p in plans
        ]
        floor = mean_training_path(decoded, horizon)
        if floor is not None:
            ids = sorted({p.id for p in plans})
            scores += [QueryScore(i, "mean_path", 0, floor, truth[i][0], 0.0) for i in ids]
            scores += _oracle_scores(truth, ids, floor)
        summary[str(horizon)] = {name: {k: m.get(k) for k in keys} for name, m in aggregate(scores).items()}
    return summary


def _oracle_scores(truth: dict, ids: list[str], mean_path: np.ndarray) -> list[QueryScore]:
    """The oracles' scores on the queries `ids` (swam_pipeline.baselines.oracle: from the true goal pose)."""
    return [
        QueryScore(i, name, 0, path, truth[i][0], 0.0)
        for i in ids
        for name, path in oracle_plans(truth[i][0], truth[i][2], mean_path).items()
    ]


def _plan_method(folder: pathlib.Path) -> str:
    """The method a folder's 05_plan.mcap plans under (its first plan's)."""
    return next(read_run_file(folder / PLAN).messages([channels.PLAN.topic])).message.method or "swam"


def _condition_diagnostics(
    run_dir: pathlib.Path,
    checkpoint: pathlib.Path,
    methods_of: dict,
    truth: dict,
    reverse_truth: dict,
    device: str = "cpu",
    split: str = "test",
    force: bool = False,
) -> dict:
    """Per joint model (the run's and each ablation variant's, each checkpoint once): its actions' sensitivity to
    the conditions and the ATE of its clean-action estimate along sampling, on the first DIAGNOSTIC_QUERIES `split`
    queries (one sampling seed), from each model's own latent cache (an oracle variant's holds the true depth); kept
    in the folder's SCORE_MEMO for the same model, cache and queries."""
    from swam_pipeline.diagnostics import condition_diagnostics

    results, caches, diagnosed = {}, {}, set()
    for folder, method in methods_of.items():
        model = (checkpoint if folder == run_dir else folder / CHECKPOINT).resolve()
        if model in diagnosed:
            continue
        diagnosed.add(model)
        cache = (folder / LATENTS).resolve()
        if cache not in caches:
            caches[cache] = load_segments(read_run_file(cache), split)
        latents = caches[cache]
        rows = [row for row, segment_id in enumerate(latents.ids) if segment_id in truth][:DIAGNOSTIC_QUERIES]
        if len(rows) < 2:
            continue
        ids = [latents.ids[row] for row in rows]
        results[method] = _memoized(
            folder,
            "diagnostics",
            fingerprint(f"{NAME} diagnostics", {"split": split, "queries": ids}, [model, cache, run_dir / DECODED]),
            lambda: condition_diagnostics(
                Planner.from_pretrained(model, device=device),
                latents,
                rows,
                np.stack([truth[i][0] for i in ids]),
                np.stack([reverse_truth[i] for i in ids]),
            ),
            force,
        )
    return results


def _memo_checksum(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


def _finite(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_finite(v) for v in value)
    return True


def _memoized(folder: pathlib.Path, part: str, digest: str, compute, force: bool = False):
    """compute()'s JSON value, or the value kept under `part` in folder/SCORE_MEMO for the same input digest (a memo
    that does not parse, was made from other inputs, or whose value no longer matches its checksum, edited or
    damaged, is computed again before anything is written)."""
    path = folder / SCORE_MEMO
    memo = _read_json(path)
    memo = memo if isinstance(memo, dict) else {}
    entry = memo.get(part)
    if not force and isinstance(entry, dict) and entry.get("fingerprint") == digest and "value" in entry:
        if entry.get("checksum") == _memo_checksum(entry["value"]) and _finite(entry["value"]):
            report(NAME, f"{part} of {folder} from {path.name}")
            return entry["value"]
        report(NAME, f"{path}: {part} does not match its checksum (edited or damaged): computed again")
    value = compute()
    memo[part] = {"fingerprint": digest, "value": value, "checksum": _memo_checksum(value)}
    atomic_write_text(path, json.dumps(memo))
    return value


def _write_report(folder: pathlib.Path, document: dict, strip: dict | None) -> None:
    with atomic_folder(folder / "report") as figures_folder:
        figures = {
            caption: f"report/{name}" for caption, name in plot_figures(document, strip, figures_folder).items()
        }
    atomic_write_text(folder / SCORES_JSON, json.dumps(document, indent=1))
    atomic_write_text(folder / REPORT, report_markdown(document, figures))


def _ate_table(document: dict) -> str:
    table = ", ".join(
        f"{name} ATE {m['ate']:.2f}"
        for name, m in sorted(document["methods"].items(), key=lambda item: item[1]["ate"])
    )
    horizons = document.get("horizons")
    if horizons:
        table += "\n" + "\n".join(horizon_lines(horizons)).strip()
    return table


def _score_recording(recording: pathlib.Path, out: pathlib.Path) -> int:
    """A live session's plans against the path the robot then drove (/robot/pose at the 8 next 4 Hz stamps)."""
    reader = ChannelReader(recording)
    poses = {from_timestamp(r.message.timestamp): r.message.pose for r in reader.messages([channels.ROBOT_POSE.topic])}
    plans = [r.message for r in reader.messages([channels.PLAN.topic])]
    if not plans or not poses:
        raise InputError(
            recording,
            f"scoring a recording needs /plan and /robot/pose messages ({len(plans)} plans, {len(poses)} poses)",
        )
    scores, unscored = [], 0
    for plan in plans:
        source = from_timestamp(plan.source_stamp)
        stamps = [source + k * LIVE_PERIOD_NS for k in range(len(plan.waypoints_units) + 1)]
        if not all(stamp in poses for stamp in stamps):
            unscored += 1  # the robot's path after this frame was not recorded (the end of the session)
            continue
        truth = true_path([poses[stamp] for stamp in stamps], plan.actions.metric_waypoint_spacing)[2]
        scores.append(
            QueryScore(
                plan.id,
                plan.method or "swam",
                int(plan.seed),
                np.array([[w.x, w.y] for w in plan.waypoints_units]),
                truth,
                float(plan.planning_latency_s),
                time_breakdown={part.name: part.seconds for part in plan.time_breakdown},
            )
        )
    if not scores:
        raise InputError(recording, f"none of the {len(plans)} plans has the 8 recorded poses after its frame")
    stats = reader.metadata("swam.live") or {}
    info = {
        "dataset": f"live recording {recording.name}",
        "queries": len(scores),
        "unscored_plans": unscored,
        "machine": machine_description(),
        "live": ", ".join(f"{k} {v}" for k, v in stats.items()),
        "lpips_note": "no frames are scored for a recording",
    }
    out.mkdir(parents=True, exist_ok=True)
    document = scores_document(scores, info)
    _write_report(out, document, None)
    report(
        NAME,
        f"wrote {out / SCORES_JSON} and {out / REPORT}: {len(scores)} plans scored ({unscored} without the path that "
        f"followed); {_ate_table(document)}",
    )
    return 0


class _FrameScorer:
    """PSNR/SSIM (and LPIPS with its weights) of predicted frames 1-7 against the true ones, RGB and depth, the goal
    slot apart; and the trivial predictors' floor on the same queries. The true depth is the dataset's own where it
    ships one (normalised as the model sees depth), else the run's depth labels."""

    def __init__(self, run_dir: pathlib.Path, decoded: ChannelReader, lpips, split: str = "test"):
        self.run_dir, self.decoded, self.lpips, self.split = run_dir, decoded, lpips, split
        self.shipped_depth = bool(decoded.episodes()) and all(e.has_depth for e in decoded.episodes())
        self.depth_labels = read_run_file(run_dir / DEPTH) if (run_dir / DEPTH).is_file() else None
        # (query id, what, size) -> frames, shared by the seeds of a query and by the methods
        self.true_frames: dict = {}
        self.floor_scores: dict[str, dict[str, list[float]]] = {}
        self._latents = None

    def _truth(self, sample, what: str, size) -> np.ndarray:
        key = (sample.segment.id, what, size)
        if key not in self.true_frames:
            stamps = [from_timestamp(sample.timestamp)] + [from_timestamp(s) for s in sample.frame_stamps]
            if what == "rgb":
                frames = frames_at(self.decoded, channels.CAMERA_IMAGE, stamps)
            elif self.shipped_depth:
                frames = to_model_depth(frames_at(self.decoded, channels.CAMERA_DEPTH, stamps), METRIC_DEPTH)
            elif self.depth_labels is not None:
                frames = frames_at(self.depth_labels, channels.DEPTH_IMAGE, stamps)
            else:
                return None
            self.true_frames[key] = fit_to_size(frames, size)
        return self.true_frames[key]

    def _image_metrics(self, predicted: np.ndarray, true: np.ndarray, data_range: float, prefix: str) -> dict:
        scored = slice(0, SCORED_FRAMES)
        metrics = {
            f"{prefix}psnr": float(np.mean([psnr(p, t, data_range) for p, t in zip(predicted[scored], true[scored])])),
            f"{prefix}ssim": float(np.mean([ssim(p, t, data_range) for p, t in zip(predicted[scored], true[scored])])),
        }
        if self.lpips is not None:
            distance = self.lpips.rgb_distance if predicted.ndim == 4 else self.lpips.depth_distance
            metrics[f"{prefix}lpips"] = float(np.mean(distance(predicted[scored], true[scored])))
        if not prefix:
            metrics["goal_psnr"] = psnr(predicted[SCORED_FRAMES], true[SCORED_FRAMES], data_range)
        return metrics

    def score(self, samples, planner: Planner, method: str) -> tuple[dict, dict | None]:
        """(query id, seed) -> metrics of each sample's decoded frames; and a strip of the first for the report."""
        if self._latents is None:
            self._latents = load_segments(read_run_file(self.run_dir / LATENTS), self.split)
            self._row_of = {segment_id: row for row, segment_id in enumerate(self._latents.ids)}
        results, strip = {}, None
        tensor = lambda t: torch.from_numpy(from_tensor(t).copy())[None]  # noqa: E731
        for sample in tqdm(samples, desc=f"score: {method} frames", unit="sample"):
            start = self._latents.batch(torch.tensor([self._row_of[sample.segment.id]]))
            pred_rgb, pred_depth = planner.decode_frames(
                tensor(sample.rgb),
                tensor(sample.depth) if sample.depth.data else None,
                start["start_rgb"],
                start["start_depth"],
            )
            with_start = self._truth(sample, "rgb", planner.image_size)
            self._floors(sample.segment.id, with_start)
            true_rgb = with_start[1:]
            metrics = self._image_metrics(pred_rgb, true_rgb, 255.0, "")
            true_depth = None
            if pred_depth is not None:
                depth_with_start = self._truth(sample, "depth", planner.image_size)
                if depth_with_start is not None:
                    true_depth = depth_with_start[1:]
                    metrics |= self._image_metrics(pred_depth, true_depth, 2.0, "depth_")
            results[(sample.segment.id, int(sample.seed))] = metrics
            if strip is None:
                strip = {
                    "id": sample.segment.id,
                    "true_rgb": true_rgb,
                    "pred_rgb": pred_rgb,
                    "true_depth": true_depth,
                    "pred_depth": pred_depth,
                }
        return results, strip

    def to_memo(self, results: dict) -> dict:
        """score()'s metrics, with the trivial predictors' floors on the same queries, as JSON."""
        queries = {query_id for query_id, _ in results}
        return {
            "metrics": [[query_id, seed, metrics] for (query_id, seed), metrics in results.items()],
            "floors": {
                name: {query_id: by_query[query_id] for query_id in queries if query_id in by_query}
                for name, by_query in self.floor_scores.items()
            },
        }

    def from_memo(self, memo: dict) -> dict:
        """to_memo()'s metrics back; its floors join those of the queries scored so far."""
        for name, by_query in memo["floors"].items():
            for query_id, value in by_query.items():
                self.floor_scores.setdefault(name, {}).setdefault(query_id, tuple(value))
        return {(query_id, int(seed)): metrics for query_id, seed, metrics in memo["metrics"]}

    def _floors(self, query_id: str, frames: np.ndarray) -> None:
        """Copying the start frame, and a linear blend of start and goal, scored on frames 1-7 (once a query)."""
        if query_id in self.floor_scores.get("copy_start", {}):
            return
        start, goal, true = frames[0].astype(np.float64), frames[-1].astype(np.float64), frames[1 : 1 + SCORED_FRAMES]
        steps = len(frames) - 1
        candidates = {
            "copy_start": [start] * SCORED_FRAMES,
            "start_goal_blend": [
                np.round((1 - k / steps) * start + (k / steps) * goal) for k in range(1, 1 + SCORED_FRAMES)
            ],
        }
        for name, predicted in candidates.items():
            self.floor_scores.setdefault(name, {})[query_id] = (
                float(np.mean([psnr(p, t, 255.0) for p, t in zip(predicted, true)])),
                float(np.mean([ssim(p, t, 255.0) for p, t in zip(predicted, true)])),
            )

    def floors(self) -> dict:
        return {
            name: {
                "psnr": float(np.mean([v[0] for v in by_query.values()])),
                "ssim": float(np.mean([v[1] for v in by_query.values()])),
                "queries": len(by_query),
            }
            for name, by_query in self.floor_scores.items()
        }


def _read_json(path: pathlib.Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def world_styles(decoded: ChannelReader) -> list[str]:
    """The embedded-world styles the run was decoded from (each folder's world.json, as decode's provenance names
    the folders); empty for other datasets."""
    from swam_pipeline.world.layout import read_manifest

    config = json.loads((decoded.metadata(STAGE_METADATA) or {}).get("config", "{}"))
    folders = [source["data_dir"] for source in config.get("sources", [])] or [config.get("data_dir")]
    styles = []
    for folder in folders:
        if folder and (pathlib.Path(folder) / "world.json").is_file():
            styles.append(read_manifest(folder).world.style)
    return styles


def dataset_mix(episodes: list) -> list[dict] | None:
    """A run decoded from several datasets (or worlds of several spacings): each one's spacing and trajectories per
    split; None for one dataset."""
    groups: dict[tuple, dict] = {}
    for e in episodes:
        group = groups.setdefault((e.dataset, round(e.metric_waypoint_spacing, 4)), {"train": 0, "val": 0, "test": 0})
        group[e.split] = group.get(e.split, 0) + 1
    if len(groups) < 2:
        return None
    return [
        {"dataset": name, "metric_waypoint_spacing": spacing, "trajectories": counts}
        for (name, spacing), counts in groups.items()
    ]


def _run_info(
    run_dir: pathlib.Path,
    checkpoint: pathlib.Path,
    decoded: ChannelReader,
    episodes: list,
    queries: int,
    nwm: dict,
    ablations: list,
    query_split: str = "test",
) -> dict:
    info = {"dataset": episodes[0].dataset if episodes else "?", "queries": queries, "machine": machine_description()}
    if query_split != "test":
        info["query_split"] = query_split
    query_counts: dict[str, int] = {}
    for record in decoded.messages([channels.SEGMENT.topic]):
        for split in ("val", "test"):
            query_counts[split] = query_counts.get(split, 0) + selects(record.message, split)
    info["splits"] = {
        split: {
            "trajectories": sum(e.split == split for e in episodes),
            **({"queries": query_counts[split]} if split in query_counts else {}),
        }
        for split in ("train", "val", "test")
    }
    mix = dataset_mix(episodes)
    if mix:
        info["mix"] = mix
    styles = world_styles(decoded)
    if styles:
        info["styles"] = styles
    train_config = _read_json(checkpoint / "train_config.json")
    if train_config:
        info["preset"] = train_config.get("preset")
    training = {}
    sources = {
        "swam": checkpoint,
        "world_model": run_dir / WORLD_MODEL,
        **{folder.name: folder / CHECKPOINT for folder in ablations},
    }
    for name, folder in sources.items():
        trained = _read_json(folder / "train_report.json")
        if trained:
            training[name] = trained
    for path in [
        *sorted((run_dir / BASELINE_MODELS).glob("*/train_report.json")),
        *(f / BASELINE_MODELS / f.name / "train_report.json" for f in ablations),
    ]:
        if path.is_file():
            training[path.parent.name] = _read_json(path)
    for folder in sorted(
        p for p in (run_dir / SEEDS).glob("*") if p.is_dir()
    ):  # the other training runs' costs, beside the run's
        for name, path in [
            ("swam", folder / CHECKPOINT / "train_report.json"),
            ("world_model", folder / WORLD_MODEL / "train_report.json"),
            *((p.parent.name, p) for p in sorted((folder / BASELINE_MODELS).glob("*/train_report.json"))),
        ]:
            trained = _read_json(path) if path.is_file() else None
            if trained and name in training:
                training[name].setdefault("other_runs", []).append(
                    {"run": folder.name, **{k: trained.get(k) for k in ("steps", "seconds", "kept_step")}}
                )
    info["training"] = training
    budgets = sorted({round(t["budget_s"]) for t in training.values() if t and t.get("budget_s")})
    info["training_budget"] = (
        f"{budgets[0]} s of wall-clock training each (steps follow from each method's measured step time)"
        if len(budgets) == 1
        else f"budgets differ: {budgets} s"
        if budgets
        else "a fixed step count per method (the training column; swam_pipeline.budget.PRESET_STEPS)"
    )
    fitted = [
        name
        for name, folder in (("the VAE (fit-vae)", VAE), ("the depth network (fit-depth)", DEPTH_MODEL))
        if (run_dir / folder / "fit_report.json").is_file()
    ]
    if fitted:
        info["training_budget"] += (
            f"; {' and '.join(fitted)}, fitted on the training frames, serve SWAM and the world model only and are "
            "counted in no method's budget"
        )
    seeds_runs = sorted(p.name for p in (run_dir / SEEDS).glob("*") if p.is_dir())
    info["training_runs"] = (
        f"seed 0 (this run) and {', '.join(seeds_runs)} (seeds/)"
        if seeds_runs
        else "one training run (seed 0): `make seeds` adds two"
    )
    planners = {"0": read_planner_info(checkpoint, missing_ok=True)} | {
        folder.name: read_planner_info(folder / CHECKPOINT, missing_ok=True)
        for folder in sorted(p for p in (run_dir / SEEDS).glob("*") if p.is_dir())
    }
    info["choices"] = val_choices(planners, training, train_config)
    info["depth"] = _depth_info(run_dir, decoded, episodes, query_split)
    if "planner" in nwm:
        info["world_model_planners"] = nwm["planner"]
        info |= {key: nwm[key] for key in ("nwm_nomad", "nwm_cem") if key in nwm}
        info["world_model_timing"] = nwm.get("timing", "")
    nomad = training.get("nomad") or {}
    if "temperature" in nomad:
        info["nomad_temperature"] = f"{nomad['temperature']}" + (
            " (chosen on val: ATE " + ", ".join(f"{t}: {v}" for t, v in nomad["temperature_val_ate"].items()) + ")"
            if nomad.get("temperature_val_ate")
            else ""
        )
    denoised = (
        next(read_run_file(run_dir / DENOISED).messages([channels.DENOISED.topic]), None)
        if (run_dir / DENOISED).is_file()
        else None
    )
    if denoised is not None:
        provenance = read_run_file(run_dir / DENOISED).metadata(STAGE_METADATA) or {}
        noise_scale = json.loads(provenance.get("config", "{}")).get("noise_scale")
        sample = denoised.message
        info["swam_sampler"] = (
            f"{sample.sampler}, {sample.steps} steps, {sample.timestep_spacing or 'leading'} spacing"
            + (f", noise scale {noise_scale}" if noise_scale is not None else "")
        )
    return info


def _depth_info(run_dir: pathlib.Path, decoded: ChannelReader, episodes: list, split: str = "test") -> dict | None:
    """The depth backend the run's depth stage used, and a learned one's accuracy on val (its fit) and, when the test
    queries are scored, on the test frames."""
    if not (run_dir / DEPTH).is_file():
        return None
    meta = read_run_file(run_dir / DEPTH).metadata("swam.depth") or {}
    backend, weights = meta.get("backend", "?"), meta.get("weights") or None
    info = {"backend": backend, "weights": weights}
    if backend == "dataset":
        info["note"] = "The dataset's own depth: an oracle a robot does not have."
        return info
    if backend != "learned" or not weights:
        info["note"] = "Estimated from RGB."
        return info
    fit = _read_json(pathlib.Path(weights) / "fit_report.json") or {}
    info["note"] = (
        f"Estimated from the RGB frame alone by the run's monocular network (`swam fit-depth`: "
        f"{fit.get('parameters', '?')} parameters, "
        f"{fit.get('steps', '?')} steps in {fit.get('seconds', '?')} s on {fit.get('training_frames', '?')} training "
        f"frames)."
    )
    info["val"] = fit.get("val")
    test = [e for e in episodes if e.split == "test" and e.has_depth]
    if test and split == "test":
        from swam_pipeline.depth.learned import LearnedDepth
        from swam_pipeline.depth.mono import depth_accuracy

        model = LearnedDepth(weights)
        predicted, true = [], []
        for rgb, metric in read_true_depth_frames(decoded, test):
            predicted.append(model.predict(rgb))
            true.append(metric)
        info["test"] = depth_accuracy(np.concatenate(predicted), np.concatenate(true)).as_dict()
    return info
