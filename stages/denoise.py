"""swam denoise: the checkpoint + 03_latents.mcap's queries -> 04_denoised.mcap.

For every evaluation query (start frame, goal 8 frames later) the reverse process runs once, from
noise to clean RGB latents, depth latents and 8 actions, conditioned on the start and goal latents.
/denoised holds, per query, the latents, the actions, the final-layer tokens X_v and X_a, and the
sampler, step count and seed: the sampling run's seed S; the query's noise comes from a generator
seeded with sampling.query_seed(S, query id), so Planner.plan(..., seed=query_seed(S, id)) gives
the same numbers, and every query draws its own noise.
"""

from __future__ import annotations

import argparse
import pathlib

import torch
from tqdm import tqdm

from stages._common import CHECKPOINT, DENOISED, LATENTS, fingerprint, record_provenance, report, up_to_date
from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, to_timestamp
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import DEFAULT_NOISE_SCALE, DEFAULT_SAMPLER, DEFAULT_STEPS, Planner
from swam_pipeline.proto.swam.denoised_pb2 import DenoisedSample
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.sampling import SAMPLERS, query_seed
from swam_pipeline.tensors import to_tensor

NAME = "denoise"
HELP = "run SWAM's reverse process once per evaluation query: RGB-D latents and actions in one pass"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True)
    parser.add_argument("--ckpt", type=pathlib.Path, help="checkpoint folder (default: <run-dir>/ckpt)")
    parser.add_argument("--sampler", choices=SAMPLERS, default=DEFAULT_SAMPLER)
    parser.add_argument("--steps", type=int, help=f"sampling steps (default: {DEFAULT_STEPS}; ddpm: all training steps)")
    parser.add_argument("--seed", type=int, default=0, help="first sampling seed")
    parser.add_argument("--seeds", type=int, default=1, help="sampling seeds per query, from --seed on (the report averages over them; the paper uses 3)")
    parser.add_argument("--noise-scale", type=float, default=DEFAULT_NOISE_SCALE,
                        help=f"scale of the initial noise (sampling temperature; default {DEFAULT_NOISE_SCALE}, chosen on training segments): "
                             "1 samples the model (the paper); below 1 trades diversity for accuracy")
    parser.add_argument("--limit", type=int, help="only the first N queries")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    latents_path = args.run_dir / LATENTS
    checkpoint = args.ckpt or args.run_dir / CHECKPOINT
    output = args.run_dir / DENOISED
    steps = args.steps if args.steps is not None else (None if args.sampler == "ddpm" else DEFAULT_STEPS)
    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}", "needs at least one seed")
    seeds = list(range(args.seed, args.seed + args.seeds))
    config = {"sampler": args.sampler, "steps": steps, "seeds": seeds, "limit": args.limit, "ckpt": str(checkpoint.resolve()), "noise_scale": args.noise_scale,
              "noise": "per query"}
    digest = fingerprint(NAME, config, [latents_path, checkpoint / "model", checkpoint / "planner.json"])
    if not args.force and up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    planner = Planner.from_pretrained(checkpoint, sampler=args.sampler, steps=steps, device=args.device, noise_scale=args.noise_scale)
    queries = load_segments(ChannelReader(latents_path), kind=Segment.QUERY)
    rows = list(range(len(queries)))[: args.limit]
    total_seconds = 0.0
    with tqdm(total=len(rows) * len(seeds), desc=f"denoise ({args.sampler})", unit="sample") as bar, ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for row, seed in ((row, seed) for row in rows for seed in seeds):
            bar.update(1)
            batch = {k: v.to(args.device) for k, v in queries.batch(torch.tensor([row])).items()}
            use_depth = planner.model.config.use_depth
            denoised = planner.denoise_latents(batch["start_rgb"], batch["goal_rgb"], batch["start_depth"] if use_depth else None,
                                               batch["goal_depth"] if use_depth else None, query_seed(seed, queries.ids[row]))
            total_seconds += denoised.seconds
            time_ns = queries.start_stamps[row]
            sample = DenoisedSample(
                timestamp=to_timestamp(time_ns), segment=queries.segments[row], sampler=args.sampler, steps=planner.num_steps, seed=seed,
                rgb=to_tensor(denoised.rgb[0], "rgb"), actions=to_tensor(denoised.actions[0], "actions"),
                visual_tokens=to_tensor(denoised.visual_tokens[0], "visual_tokens"), action_tokens=to_tensor(denoised.action_tokens[0], "action_tokens"),
                denoise_seconds=denoised.seconds, metric_waypoint_spacing=float(queries.spacing[row]),
                frame_stamps=[to_timestamp(t) for t in queries.frame_stamps[row][1:]],
            )
            if denoised.depth is not None:
                sample.depth.CopyFrom(to_tensor(denoised.depth[0], "depth"))
            writer.write(channels.DENOISED, sample, time_ns)
    report(NAME, f"wrote {output}: {len(rows)} queries x {len(seeds)} seeds with {args.sampler} ({planner.num_steps} steps); "
                 f"{total_seconds / max(1, len(rows) * len(seeds)):.3f} s per sample")
    return 0

