"""swam score: every method's plans against the true paths (the NWM protocol) -> 06_scores.mcap, scores.json, report.md.

Reads SWAM's plans (05_plan.mcap, every sampling seed), the baselines' (05_baselines.mcap, when
present) and SWAM's denoised latents (04_denoised.mcap), whose frames it decodes to score them
against the true frames. Writes per-query metrics (/scores/query), scores.json and report.md with
PNG figures in <run>/report/.
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np
import torch
from tqdm import tqdm

from stages._common import ABLATION, NWM_METADATA, WORLD_MODEL, ZERO_SHOT, BASELINES, BASELINE_MODELS, CHECKPOINT, DECODED, DENOISED, DEPTH, LATENTS, PLAN, REPORT, SCORES, SCORES_JSON, STAGE_METADATA, fingerprint, record_provenance, report, up_to_date
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder, atomic_write_text
from swam_pipeline.errors import InputError
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.lpips import ALEXNET_FILE, LINEAR_FILE, load_lpips
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, from_timestamp, to_timestamp
from swam_pipeline.live import PREDICTED_FRAME_PERIOD_NS as LIVE_PERIOD_NS
from swam_pipeline.frames import segment_poses, true_path
from swam_pipeline.messages import decode_image, depth_array
from swam_pipeline.metrics import psnr, ssim
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.proto.swam.metrics_pb2 import Metric, QueryMetrics
from swam_pipeline.scoring import add_sequential_times, QueryScore, machine_description, zero_shot_summary, plot_figures, report_markdown, scores_document
from swam_pipeline.tensors import from_tensor

NAME = "score"
HELP = "score every method's plans with the NWM protocol (ATE, RPE, success@tau, PSNR/SSIM): 06_scores.mcap, scores.json, report.md"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--run-dir", type=pathlib.Path, help="a pipeline run folder")
    target.add_argument("--recording", type=pathlib.Path, help="a `swam live` recording: its plans against the recorded /robot/pose")
    parser.add_argument("--out", type=pathlib.Path, help="with --recording: where scores.json and report.md go (default: <recording>_scores/)")
    parser.add_argument("--ckpt", type=pathlib.Path, help="checkpoint folder (default: <run-dir>/ckpt)")
    parser.add_argument("--no-frames", action="store_true", help="skip decoding SWAM's predicted frames (no PSNR/SSIM)")
    parser.add_argument("--lpips-weights", type=pathlib.Path,
                        help=f"folder with {ALEXNET_FILE} and {LINEAR_FILE} (LPIPS AlexNet v0.1); without it LPIPS is null")
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    if args.recording:
        return _score_recording(args.recording, args.out or args.recording.with_name(f"{args.recording.stem}_scores"))
    run_dir = args.run_dir
    checkpoint = args.ckpt or run_dir / CHECKPOINT
    # Runs of the joint model: the run's own and each ablation variant's (their frames are scored too).
    model_runs = [folder for folder in (run_dir, *sorted((run_dir / ABLATION).glob("*"))) if (folder / PLAN).is_file()]
    plan_files = [folder / PLAN for folder in model_runs] + ([run_dir / BASELINES] if (run_dir / BASELINES).is_file() else [])
    if not plan_files:
        raise InputError(run_dir, f"nothing to score: no {PLAN} (swam refine) or {BASELINES} (swam baselines)")
    config = {"frames": not args.no_frames, "ckpt": str(checkpoint.resolve()), "lpips": str(args.lpips_weights.resolve()) if args.lpips_weights else None}
    zero_shot = run_dir / ZERO_SHOT / SCORES_JSON
    digest = fingerprint(NAME, config, [run_dir / DECODED, *[folder / DENOISED for folder in model_runs], *plan_files, zero_shot])
    output = run_dir / SCORES
    if not args.force and up_to_date(output, digest) and (run_dir / SCORES_JSON).is_file() and (run_dir / REPORT).is_file():
        report(NAME, f"{output} is up to date")
        return 0

    decoded = ChannelReader(run_dir / DECODED)
    episodes = {episode.name: episode for episode in decoded.episodes()}
    truth = {}  # query id -> (true waypoints, log time of its start frame)
    for record in decoded.messages([channels.SEGMENT.topic]):
        query = record.message
        if query.kind == Segment.QUERY:
            episode = episodes[query.episode]
            truth[query.id] = (true_path(segment_poses(decoded, episode, query), episode.metric_waypoint_spacing)[2], record.log_time_ns)
    plans = [r.message for path in plan_files for r in ChannelReader(path).messages([channels.PLAN.topic])]
    for plan in plans:
        plan.method = plan.method or "swam"
    missing = sorted({p.id for p in plans} - set(truth))
    if missing:
        raise InputError(plan_files[0], f"plans for queries the decoded run does not have: {', '.join(missing[:3])}")

    lpips, lpips_note = load_lpips(args.lpips_weights)
    image_metrics, strip, true_frames = {}, None, {}  # (method, query id, seed) -> frame metrics
    if not args.no_frames:
        for folder in model_runs:
            if (folder / DENOISED).is_file():
                method = next(ChannelReader(folder / PLAN).messages([channels.PLAN.topic])).message.method or "swam"
                metrics, folder_strip = _frame_metrics(run_dir, folder / DENOISED, checkpoint if folder == run_dir else folder / CHECKPOINT, decoded, lpips, method, true_frames)
                image_metrics.update({(method, *key): value for key, value in metrics.items()})
                strip = strip if folder != run_dir else folder_strip
    scores = [QueryScore(p.id, p.method, int(p.seed), np.array([[w.x, w.y] for w in p.waypoints_units]), truth[p.id][0],
                         float(p.planning_latency_s), image=image_metrics.get((p.method, p.id, int(p.seed)), {})) for p in plans]
    frame_methods = {method for method, _, _ in image_metrics}

    nwm = (ChannelReader(run_dir / BASELINES).metadata(NWM_METADATA) if (run_dir / BASELINES).is_file() else None) or {}
    run_info = {**_run_info(run_dir, checkpoint, list(episodes.values()), len(truth), nwm), "lpips_note": lpips_note}
    document = scores_document(scores, run_info)
    if "sequential_seconds_per_candidate" in nwm:
        add_sequential_times(document, float(nwm["sequential_seconds_per_candidate"]), int(nwm["sequential_queries"]))
    if zero_shot.is_file():
        document["zero_shot"] = zero_shot_summary(json.loads(zero_shot.read_text()))
    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for s in scores:
            values = {"ate": s.ate, "rpe": s.rpe, "final_distance": s.final_distance, "time_s": s.time_s, **s.image}
            metrics = [Metric(name=k, value=float(v), available=True) for k, v in values.items()]
            metrics += [Metric(name=k, available=False) for k in ("lpips", "depth_lpips") if s.method in frame_methods and k not in values]
            time_ns = truth[s.id][1]
            writer.write(channels.QUERY_METRICS, QueryMetrics(timestamp=to_timestamp(time_ns), query_id=s.id, method=s.method, seed=s.seed, metrics=metrics), time_ns)
        _write_report(run_dir, document, strip)
    report(NAME, f"wrote {output}, {run_dir / SCORES_JSON} and {run_dir / REPORT}: {_ate_table(document)}")
    return 0


def _write_report(folder: pathlib.Path, document: dict, strip: dict | None) -> None:
    with atomic_folder(folder / "report") as figures_folder:
        figures = {caption: f"report/{name}" for caption, name in plot_figures(document, strip, figures_folder).items()}
    atomic_write_text(folder / SCORES_JSON, json.dumps(document, indent=1))
    atomic_write_text(folder / REPORT, report_markdown(document, figures))


def _ate_table(document: dict) -> str:
    return ", ".join(f"{name} ATE {m['ate']:.2f}" for name, m in sorted(document["methods"].items(), key=lambda item: item[1]["ate"]))


def _score_recording(recording: pathlib.Path, out: pathlib.Path) -> int:
    """A live session's plans against the path the robot then drove (/robot/pose at the 8 next 4 Hz stamps)."""
    reader = ChannelReader(recording)
    poses = {from_timestamp(r.message.timestamp): r.message.pose for r in reader.messages([channels.ROBOT_POSE.topic])}
    plans = [r.message for r in reader.messages([channels.PLAN.topic])]
    if not plans or not poses:
        raise InputError(recording, f"scoring a recording needs /plan and /robot/pose messages ({len(plans)} plans, {len(poses)} poses)")
    scores, unscored = [], 0
    for plan in plans:
        source = from_timestamp(plan.source_stamp)
        stamps = [source + k * LIVE_PERIOD_NS for k in range(len(plan.waypoints_units) + 1)]
        if not all(stamp in poses for stamp in stamps):
            unscored += 1  # the robot's path after this frame was not recorded (the end of the session)
            continue
        truth = true_path([poses[stamp] for stamp in stamps], plan.actions.metric_waypoint_spacing)[2]
        scores.append(QueryScore(plan.id, plan.method or "swam", int(plan.seed), np.array([[w.x, w.y] for w in plan.waypoints_units]), truth,
                                 float(plan.planning_latency_s)))
    if not scores:
        raise InputError(recording, f"none of the {len(plans)} plans has the 8 recorded poses after its frame")
    stats = reader.metadata("swam.live") or {}
    info = {"dataset": f"live recording {recording.name}", "queries": len(scores), "unscored_plans": unscored, "machine": machine_description(),
            "live": ", ".join(f"{k} {v}" for k, v in stats.items()), "lpips_note": "no frames are scored for a recording"}
    out.mkdir(parents=True, exist_ok=True)
    document = scores_document(scores, info)
    _write_report(out, document, None)
    report(NAME, f"wrote {out / SCORES_JSON} and {out / REPORT}: {len(scores)} plans scored ({unscored} without the path that followed); {_ate_table(document)}")
    return 0


def _frame_metrics(run_dir: pathlib.Path, denoised: pathlib.Path, checkpoint: pathlib.Path, decoded: ChannelReader, lpips, method: str, true_frames: dict):
    """(query id, seed) -> PSNR/SSIM (and LPIPS with its weights) of SWAM's decoded frames, RGB and depth, against the true
    ones; and a strip for the report."""
    planner = Planner.from_pretrained(checkpoint)
    latents = load_segments(ChannelReader(run_dir / LATENTS), kind=Segment.QUERY)
    row_of = {segment_id: row for row, segment_id in enumerate(latents.ids)}
    depth = ChannelReader(run_dir / DEPTH) if (run_dir / DEPTH).is_file() else None
    samples = [r.message for r in ChannelReader(denoised).messages([channels.DENOISED.topic])]
    results, strip = {}, None  # true_frames: per (query, channel), shared by the seeds of a query and by the model runs

    def truth(reader, channel, segment_id, stamps):
        if (segment_id, channel.topic) not in true_frames:
            true_frames[segment_id, channel.topic] = fit_to_size(_frames(reader, channel, stamps), planner.image_size)
        return true_frames[segment_id, channel.topic]

    for sample in tqdm(samples, desc=f"score: {method} frames", unit="sample"):
        stamps = [from_timestamp(s) for s in sample.frame_stamps]
        start = latents.batch(torch.tensor([row_of[sample.segment.id]]))
        tensor = lambda t: torch.from_numpy(from_tensor(t).copy())[None]  # noqa: E731
        pred_rgb, pred_depth = planner.decode_frames(tensor(sample.rgb), tensor(sample.depth) if sample.depth.data else None, start["start_rgb"], start["start_depth"])
        true_rgb = truth(decoded, channels.CAMERA_IMAGE, sample.segment.id, stamps)
        metrics = {"psnr": float(np.mean([psnr(p, t, 255.0) for p, t in zip(pred_rgb, true_rgb)])),
                   "ssim": float(np.mean([ssim(p, t, 255.0) for p, t in zip(pred_rgb, true_rgb)]))}
        if lpips is not None:
            metrics["lpips"] = float(np.mean(lpips.rgb_distance(pred_rgb, true_rgb)))
        true_depth = None
        if pred_depth is not None and depth is not None:
            true_depth = truth(depth, channels.DEPTH_IMAGE, sample.segment.id, stamps)
            metrics["depth_psnr"] = float(np.mean([psnr(p, t, 2.0) for p, t in zip(pred_depth, true_depth)]))
            metrics["depth_ssim"] = float(np.mean([ssim(p, t, 2.0) for p, t in zip(pred_depth, true_depth)]))
            if lpips is not None:
                metrics["depth_lpips"] = float(np.mean(lpips.depth_distance(pred_depth, true_depth)))
        results[(sample.segment.id, int(sample.seed))] = metrics
        if strip is None:
            strip = {"id": sample.segment.id, "true_rgb": true_rgb, "pred_rgb": pred_rgb, "true_depth": true_depth, "pred_depth": pred_depth}
    return results, strip


def _frames(reader: ChannelReader, channel, stamps: list[int]) -> np.ndarray:
    """The channel's frames at `stamps`, read in one pass over their time range."""
    by_time = {r.log_time_ns: r.message for r in reader.messages([channel.topic], stamps[0], stamps[-1])}
    missing = [t for t in stamps if t not in by_time]
    if missing:
        raise InputError(reader.paths[0], f"no {channel.topic} message at {missing[0]} ns (a predicted frame's true counterpart)")
    decode = (lambda message: decode_image(message.data)) if channel is channels.CAMERA_IMAGE else depth_array
    return np.stack([decode(by_time[t]) for t in stamps])


def _run_info(run_dir: pathlib.Path, checkpoint: pathlib.Path, episodes: list, queries: int, nwm: dict) -> dict:
    info = {"dataset": episodes[0].dataset if episodes else "?", "queries": queries, "machine": machine_description()}
    train_config = checkpoint / "train_config.json"
    if train_config.is_file():
        train = json.loads(train_config.read_text())
        info["preset"] = train.get("preset")
        info["swam_training"] = f"{train.get('steps')} steps of batch {train.get('batch_size')} (lr {train.get('learning_rate')})"
    for train_report in sorted((run_dir / BASELINE_MODELS).glob("*/train_report.json")):
        trained = json.loads(train_report.read_text())
        info[f"{train_report.parent.name}_training"] = f"{trained['steps']} steps of batch {trained['batch_size']} in {trained['seconds']:.0f} s"
    world_config = run_dir / WORLD_MODEL / "train_config.json"
    if world_config.is_file():
        trained = json.loads(world_config.read_text())
        info["world_model_training"] = f"{trained['steps']} steps of batch {trained['batch_size']} (lr {trained['learning_rate']}), RGB only, SWAM's backbone preset {trained['preset']}"
    if "planner" in nwm:
        info["nwm_nomad"] = nwm["planner"]
    denoised = next(ChannelReader(run_dir / DENOISED).messages([channels.DENOISED.topic]), None) if (run_dir / DENOISED).is_file() else None
    if denoised is not None:
        provenance = ChannelReader(run_dir / DENOISED).metadata(STAGE_METADATA) or {}
        noise_scale = json.loads(provenance.get("config", "{}")).get("noise_scale")
        info["swam_sampler"] = f"{denoised.message.sampler}, {denoised.message.steps} steps" + (f", noise scale {noise_scale}" if noise_scale is not None else "")
    return info
