"""swam refine: 04_denoised.mcap -> 05_plan.mcap, VGAR on the final-layer tokens and the decoded plan.

Per query: /plan (swam.Plan: actions, trajectory in metres and waypoint units, planning time),
/plan/poses and /plan/true_poses (foxglove.PosesInFrame in the query's start frame), /plan/scene
(the two paths as lines), /plan/tf (world -> the start frame), and at the stamp of each frame they
predict: /plan/rgb, /plan/depth and /plan/depth_preview. --horizon H: 04_denoised_h<H>.mcap -> 05_plan_h<H>.mcap.
"""

from __future__ import annotations

import argparse
import functools
import pathlib
import time

import torch
from tqdm import tqdm

from stages.arguments import (
    add_action_source_argument,
    add_device_argument,
    add_horizon_argument,
    add_precision_argument,
    precision_setting,
    add_split_argument,
)
from stages.progress import report
from stages.run_folder import (
    horizon_file,
    CHECKPOINT,
    DECODED,
    DENOISED,
    LATENTS,
    PLAN,
    record_provenance,
    read_run_file,
)
from stages.shards import Shard, ShardedOutput, add_shard_argument
from swam_pipeline import channels
from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.depth import colorize
from swam_pipeline.frames import segment_poses, true_path
from swam_pipeline.mcap_io import ChannelWriter, from_timestamp
from swam_pipeline.messages import (
    compressed_image,
    depth_image,
    encode_jpeg,
    frame_transform,
    path_lines,
    plan_message,
    poses_in_frame,
    yaw_quaternion,
)
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import VGAR_TOKENS, Planner, actions_to_plan_arrays, sampling_defaults
from swam_pipeline.tensors import from_tensor

NAME = "refine"
START_FRAME = "plan_start"
PLANNED, TRUE = (0.2, 0.5, 1.0, 1.0), (0.1, 0.8, 0.2, 1.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True)
    parser.add_argument("--ckpt", type=pathlib.Path, help="checkpoint folder (default: <run-dir>/ckpt)")
    parser.add_argument("--no-frames", action="store_true", help="skip decoding the predicted frames")
    parser.add_argument(
        "--method",
        default="swam",
        help="the name the plans are scored under (an ablation variant's, under <run>/ablation/<name>)",
    )
    add_action_source_argument(parser)
    add_horizon_argument(parser)
    add_split_argument(parser)
    add_device_argument(parser)
    add_precision_argument(parser)
    add_shard_argument(parser)
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    denoised_path = args.run_dir / horizon_file(DENOISED, args.horizon)
    decoded_path = args.run_dir / DECODED
    checkpoint = args.ckpt or args.run_dir / CHECKPOINT
    output = args.run_dir / horizon_file(PLAN, args.horizon)
    config = {
        "ckpt": str(checkpoint.resolve()),
        "frames": not args.no_frames,
        "method": args.method,
        "actions": args.action_source or sampling_defaults(checkpoint)["action_source"],
    }
    if args.horizon != HORIZON:
        config["horizon"] = args.horizon
    if args.split != "test":
        config["split"] = args.split
    precision = precision_setting(args, config)
    shard = Shard.parse(args.shard)
    out = ShardedOutput(shard, output, NAME, config, [denoised_path, decoded_path, checkpoint / "model"], whole={})
    if not args.force and out.whole_up_to_date():
        report(NAME, f"{output} is up to date")
        return 0
    decoded = read_run_file(decoded_path)
    if args.force or not out.part_up_to_date():
        _refine(args, shard, out, decoded, checkpoint, precision)
    out.finish(decoded.episodes() if shard.merges else None)
    return 0


def _refine(args, shard: Shard, out: ShardedOutput, decoded, checkpoint, precision: str) -> None:
    denoised_path = args.run_dir / horizon_file(DENOISED, args.horizon)
    output, config, digest = out.path, out.config, out.digest
    denoised = read_run_file(denoised_path)
    episodes = {episode.name: episode for episode in decoded.episodes()}
    # streamed twice (its samples hold every token of every query): once for what the seeds and shares are
    owns = lambda sample: shard.owns(episodes[sample.segment.episode].index)  # noqa: E731
    seeds, total = set(), 0
    for record in denoised.messages([channels.DENOISED.topic]):
        seeds.add(record.message.seed)
        total += owns(record.message)
    first_seed = min(seeds, default=0)
    samples = (r.message for r in denoised.messages([channels.DENOISED.topic]) if owns(r.message))
    queries = load_segments(read_run_file(args.run_dir / LATENTS), args.split, args.horizon)
    query_row = {segment_id: row for row, segment_id in enumerate(queries.ids)}
    device = shard.device(args.device)
    planner = Planner.from_pretrained(
        checkpoint, device=device, action_source=config["actions"], horizon=args.horizon, precision=precision
    )
    to_model = functools.partial(_to_model, device=device)
    written = 0
    with tqdm(samples, total=total, desc="refine", unit="sample") as bar, ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for sample in bar:
            written += 1
            segment, time_ns = sample.segment, from_timestamp(sample.timestamp)
            began = time.perf_counter()
            actions = planner.refine(
                to_model(sample.actions), to_model(sample.action_tokens), to_model(sample.visual_tokens)
            )
            vgar_seconds = time.perf_counter() - began
            deltas, waypoints, metres = actions_to_plan_arrays(actions, sample.metric_waypoint_spacing)
            position, yaw, true_units = true_path(
                segment_poses(decoded, episodes[segment.episode], segment), sample.metric_waypoint_spacing
            )
            start_x, start_y, start_yaw = position[0, 0], position[0, 1], yaw[0]
            breakdown = {part.name: part.seconds for part in sample.time_breakdown} or {
                "denoise": sample.denoise_seconds
            }
            breakdown["vgar"] = vgar_seconds
            if not planner.uses_vgar:
                breakdown.pop(VGAR_TOKENS, None)  # the diffusion's actions: no forward pass for VGAR's tokens
            plan = plan_message(
                time_ns,
                segment.id,
                from_timestamp(sample.timestamp),
                sample.seed,
                actions,
                waypoints,
                metres,
                sample.metric_waypoint_spacing,
                sum(breakdown.values()),
                method=args.method,
                time_breakdown=breakdown,
            )
            writer.write(channels.PLAN, plan, time_ns)
            writer.write(
                channels.PLAN_TF,
                frame_transform(
                    time_ns, channels.WORLD_FRAME, START_FRAME, (start_x, start_y, 0.0), yaw_quaternion(start_yaw)
                ),
                time_ns,
            )
            writer.write(channels.PLAN_POSES, poses_in_frame(time_ns, START_FRAME, metres), time_ns)
            writer.write(
                channels.PLAN_TRUE_POSES,
                poses_in_frame(time_ns, START_FRAME, true_units * sample.metric_waypoint_spacing),
                time_ns,
            )
            writer.write(
                channels.PLAN_SCENE,
                path_lines(
                    time_ns,
                    START_FRAME,
                    segment.id,
                    [(metres, PLANNED), (true_units * sample.metric_waypoint_spacing, TRUE)],
                ),
                time_ns,
            )
            if (
                not args.no_frames and sample.seed == first_seed
            ):  # one set of frames per query to look at; score decodes every seed
                _write_frames(writer, planner, sample, queries, query_row[segment.id], to_model)
    report(NAME, f"wrote {output}: {written} plans{'' if args.no_frames else ' with decoded RGB-D frames'}")


def _to_model(tensor, device: str) -> torch.Tensor:
    """A stored swam.Tensor as a batch of one on `device`."""
    return torch.from_numpy(from_tensor(tensor).copy())[None].to(device)


def _write_frames(writer, planner: Planner, sample, queries, row: int, to_model) -> None:
    depth_latents = to_model(sample.depth) if sample.depth.data else None
    start = queries.batch(torch.tensor([row]))
    rgb, depth = planner.decode_frames(to_model(sample.rgb), depth_latents, start["start_rgb"], start["start_depth"])
    for i, stamp in enumerate(sample.frame_stamps):
        frame_ns = from_timestamp(stamp)
        writer.write(
            channels.PLAN_RGB,
            compressed_image(frame_ns, channels.CAMERA_FRAME, encode_jpeg(rgb[i], 90), "jpeg"),
            frame_ns,
        )
        if depth is not None:
            writer.write(channels.PLAN_DEPTH, depth_image(frame_ns, channels.CAMERA_FRAME, depth[i]), frame_ns)
            writer.write(
                channels.PLAN_DEPTH_PREVIEW,
                compressed_image(frame_ns, channels.CAMERA_FRAME, encode_jpeg(colorize(depth[i]), 90), "jpeg"),
                frame_ns,
            )
