"""swam denoise: the checkpoint + the test queries of 01_decoded.mcap -> 04_denoised.mcap.

For every test query (start frame, goal 8 frames later) the planner does what it does on a robot:
it estimates the start and goal depth from the two RGB frames with the checkpoint's depth estimator
(or, for a model trained on the dataset's own depth, the oracle, reads 02_depth.mcap), encodes
both, and runs the reverse process once, from noise to clean RGB latents, depth latents and 8
actions; each part is timed (time_breakdown). 03_latents.mcap gives the queries' frame stamps.
/denoised holds, per query, the latents, the actions, the final-layer tokens X_v and X_a, and the
sampler, step count and seed: the sampling run's seed S; the query's noise comes from a generator
seeded with sampling.query_seed(S, query id), so Planner.plan(..., seed=query_seed(S, id)) gives
the same numbers, and every query draws its own noise.

--horizon 16, 32 or 64 plans the long-horizon test queries (`swam decode --horizons`) with a model trained on several
segment lengths, and writes 04_denoised_h<H>.mcap. --split val plans the val queries instead (make val, in a run folder
of their own).
"""

from __future__ import annotations

import argparse
import pathlib

from tqdm import tqdm

from stages.arguments import (
    add_horizon_argument,
    add_split_argument,
    add_precision_argument,
    precision_setting,
    add_sampling_arguments,
    sampling_settings,
    add_device_argument,
    non_negative_int,
    positive_int,
)
from stages.progress import report
from stages.run_folder import (
    horizon_file,
    CHECKPOINT,
    DECODED,
    DENOISED,
    DEPTH,
    LATENTS,
    record_provenance,
    read_run_file,
)
from stages.shards import Shard, ShardedOutput, add_shard_argument, owned_queries
from swam_pipeline import channels
from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.errors import InputError
from swam_pipeline.frames import frames_at
from swam_pipeline.mcap_io import ChannelWriter, to_timestamp
from swam_pipeline.messages import require_finite, time_parts
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import (
    VGAR_TOKENS,
    Planner,
)
from swam_pipeline.proto.swam.denoised_pb2 import DenoisedSample
from swam_pipeline.sampling import query_seed
from swam_pipeline.tensors import to_tensor

NAME = "denoise"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True)
    parser.add_argument("--ckpt", type=pathlib.Path, help="checkpoint folder (default: <run-dir>/ckpt)")
    add_sampling_arguments(parser)
    add_horizon_argument(parser)
    add_split_argument(parser)
    parser.add_argument("--seed", type=non_negative_int, default=0, help="first sampling seed")
    parser.add_argument(
        "--seeds",
        type=positive_int,
        default=1,
        help="sampling seeds per query, from --seed on (the report averages over them; the paper uses 3)",
    )
    parser.add_argument("--limit", type=positive_int, help="only the first N queries")
    add_device_argument(parser)
    add_precision_argument(parser)
    add_shard_argument(parser)
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    latents_path, decoded_path, depth_path = args.run_dir / LATENTS, args.run_dir / DECODED, args.run_dir / DEPTH
    checkpoint = args.ckpt or args.run_dir / CHECKPOINT
    output = args.run_dir / horizon_file(DENOISED, args.horizon)
    sampling = sampling_settings(args, checkpoint)
    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}", "needs at least one seed")
    seeds = list(range(args.seed, args.seed + args.seeds))
    config = {
        "sampler": sampling["sampler"],
        "steps": sampling["steps"],
        "timestep_spacing": sampling["timestep_spacing"],
        "seeds": seeds,
        "limit": args.limit,
        "ckpt": str(checkpoint.resolve()),
        "noise_scale": sampling["noise_scale"],
        "noise": "per query",
        "conditions": "from the RGB images",
    }
    if sampling["samples"] > 1:  # one sample: the fingerprint of runs from before the option stays as it was
        config |= {"samples": sampling["samples"], "ranking": sampling["ranking"]}
    if args.horizon != HORIZON:
        config["horizon"] = args.horizon
    if args.split != "test":
        config["split"] = args.split
    precision = precision_setting(args, config)
    shard = Shard.parse(args.shard)
    inputs = [latents_path, decoded_path, depth_path, checkpoint / "model", checkpoint / "planner.json"]
    out = ShardedOutput(shard, output, NAME, config, inputs, whole={})
    if not args.force and out.whole_up_to_date():
        report(NAME, f"{output} is up to date")
        return 0
    if args.force or not out.part_up_to_date():
        _denoise(args, shard, out, checkpoint, sampling, precision, seeds)
    out.finish(read_run_file(decoded_path).episodes() if shard.merges else None)
    return 0


def _denoise(args, shard: Shard, out: ShardedOutput, checkpoint, sampling: dict, precision: str, seeds) -> None:
    latents_path, decoded_path, depth_path = args.run_dir / LATENTS, args.run_dir / DECODED, args.run_dir / DEPTH
    output, config, digest = out.path, out.config, out.digest
    planner = Planner.from_pretrained(
        checkpoint, device=shard.device(args.device), horizon=args.horizon, precision=precision, **sampling
    )
    queries = load_segments(read_run_file(latents_path), args.split, args.horizon)
    decoded = read_run_file(decoded_path)
    # A model trained on the dataset's own depth (the oracle) has no estimator: its depth is read, as it was in
    # training.
    oracle_depth = (
        read_run_file(depth_path) if planner.model.config.use_depth and planner.depth_backend is None else None
    )
    rows = owned_queries(shard, decoded, queries.segments, list(range(len(queries)))[: args.limit])
    totals: dict[str, float] = {}
    with (
        tqdm(total=len(rows) * len(seeds), desc=f"denoise ({planner.sampler})", unit="sample") as bar,
        ChannelWriter(output) as writer,
    ):
        record_provenance(writer, NAME, config, digest)
        for row in rows:
            stamps = queries.frame_stamps[row]
            ends = [stamps[0], stamps[-1]]
            start_rgb, goal_rgb = frames_at(decoded, channels.CAMERA_IMAGE, ends)
            depths = frames_at(oracle_depth, channels.DEPTH_IMAGE, ends) if oracle_depth is not None else (None, None)
            for seed in seeds:
                bar.update(1)
                conditions, timings = planner.conditions(start_rgb, goal_rgb, *depths)
                denoised = planner.denoise_latents(
                    conditions.start_rgb,
                    conditions.goal_rgb,
                    conditions.start_depth,
                    conditions.goal_depth,
                    query_seed(seed, queries.ids[row]),
                )
                timings["denoise"] = denoised.seconds
                timings[VGAR_TOKENS] = denoised.token_seconds
                for part, seconds in timings.items():
                    totals[part] = totals.get(part, 0.0) + seconds
                time_ns = queries.start_stamps[row]
                require_finite(
                    f"{output} query {queries.ids[row]} seed {seed}",
                    actions=denoised.actions,
                    rgb_latents=denoised.rgb,
                    depth_latents=denoised.depth,
                )
                sample = DenoisedSample(
                    timestamp=to_timestamp(time_ns),
                    segment=queries.segments[row],
                    sampler=planner.sampler,
                    steps=planner.num_steps,
                    seed=seed,
                    rgb=to_tensor(denoised.rgb[0], "rgb"),
                    actions=to_tensor(denoised.actions[0], "actions"),
                    visual_tokens=to_tensor(denoised.visual_tokens[0], "visual_tokens"),
                    action_tokens=to_tensor(denoised.action_tokens[0], "action_tokens"),
                    denoise_seconds=denoised.seconds,
                    metric_waypoint_spacing=float(queries.spacing[row]),
                    frame_stamps=[to_timestamp(t) for t in stamps[1:]],
                    time_breakdown=time_parts(timings),
                    timestep_spacing=planner.timestep_spacing,
                )
                if denoised.depth is not None:
                    sample.depth.CopyFrom(to_tensor(denoised.depth[0], "depth"))
                writer.write(channels.DENOISED, sample, time_ns)
    count = max(1, len(rows) * len(seeds))
    depth_source = (
        "oracle depth read from 02_depth.mcap"
        if oracle_depth is not None
        else (f"depth estimated by {planner.depth_backend.name}" if planner.depth_backend is not None else "no depth")
    )
    report(
        NAME,
        f"wrote {output}: {len(rows)} {args.split} queries"
        f"{'' if args.horizon == HORIZON else f' of horizon {args.horizon}'} "
        f"x {len(seeds)} seeds with {planner.sampler} ({planner.num_steps} "
        f"steps, {planner.timestep_spacing} spacing), {depth_source}; per sample "
        + ", ".join(f"{k} {v / count:.3f} s" for k, v in totals.items()),
    )
