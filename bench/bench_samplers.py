"""Accuracy per second of the samplers on a trained run: which default should `swam denoise` use?

    python bench/bench_samplers.py --run-dir runs/synthetic [--limit 100]

For each sampler and step count, plans every evaluation query of the run's latent cache with the
run's checkpoint (as `swam denoise` + `swam refine` do with sampling seed 0, without decoding frames) and prints the
ATE against the true 8 waypoints (waypoint units, no alignment; the mean path's ATE beside it)
and the denoising time per query.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import pathlib
import time

import numpy as np
import torch

from swam_pipeline.datasets.actions import deltas_to_waypoints, unnormalize_deltas
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.metrics import ate
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.sampling import query_seed

SETTINGS = [("ddim", 5), ("ddim", 10), ("ddim", 25), ("dpm++", 5), ("dpm++", 10), ("dpm++", 20), ("ddpm", 100), ("ddpm", 1000)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=pathlib.Path("runs/synthetic"))
    parser.add_argument("--limit", type=int, default=100)
    parser.add_argument("--settings", nargs="*", help="sampler:steps pairs, e.g. ddim:10 dpm++:20")
    args = parser.parse_args()
    settings = [(s.split(":")[0], int(s.split(":")[1])) for s in args.settings] if args.settings else SETTINGS
    latents = ChannelReader(args.run_dir / "03_latents.mcap")
    queries = load_segments(latents, kind=Segment.QUERY)
    train = load_segments(latents, kind=Segment.TRAIN)
    rows = list(range(min(args.limit, len(queries))))
    true = [deltas_to_waypoints(unnormalize_deltas(queries.actions[r].numpy())) for r in rows]
    mean_path = np.mean([deltas_to_waypoints(unnormalize_deltas(a.numpy())) for a in train.actions], axis=0)
    print(f"{len(rows)} queries; mean-path ATE {np.mean([ate(mean_path, t) for t in true]):.3f} waypoint units")
    for sampler, steps in settings:
        planner = Planner.from_pretrained(args.run_dir / "ckpt", sampler=sampler, steps=steps)
        errors, seconds = [], []
        for row, truth in zip(rows, true):
            batch = queries.batch(torch.tensor([row]))
            depth = planner.model.config.use_depth
            began = time.perf_counter()
            denoised = planner.denoise_latents(batch["start_rgb"], batch["goal_rgb"], batch["start_depth"] if depth else None, batch["goal_depth"] if depth else None,
                                               query_seed(0, queries.ids[row]))
            actions = planner.refine(denoised.actions, denoised.action_tokens, denoised.visual_tokens)
            seconds.append(time.perf_counter() - began)
            errors.append(ate(deltas_to_waypoints(unnormalize_deltas(actions)), truth))
        print(f"  {sampler:5s} {steps:4d} steps: ATE {np.mean(errors):.3f}, {np.mean(seconds):.3f} s per query")


if __name__ == "__main__":
    main()
