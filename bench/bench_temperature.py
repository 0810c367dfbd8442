"""Planning ATE against the sampling temperature (the initial noise's scale, `swam denoise --noise-scale`).

    python bench/bench_temperature.py --run-dir runs/synthetic [--split train] [--count 100] [--scales 0,0.25,0.5,0.75,1]

Scores a trained checkpoint's plans (after VGAR) on `count` evenly spaced segments of the latent cache, in
waypoint units, with the NWM protocol's ATE. `--split train` picks the temperature without touching the test
queries (the synthetic world has no validation split; one epoch or so of tiny training leaves the training
segments nearly as unseen as new ones); `--split query` shows what that choice does on the test queries.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import pathlib
import statistics

import numpy as np
import torch

from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.metrics import ate
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner, actions_to_plan_arrays
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.sampling import query_seed


def waypoints(actions: np.ndarray) -> np.ndarray:
    """Normalised deltas -> waypoints in waypoint units."""
    return actions_to_plan_arrays(actions, 1.0)[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=pathlib.Path("runs/synthetic"))
    parser.add_argument("--ckpt", type=pathlib.Path, help="default: <run-dir>/ckpt")
    parser.add_argument("--split", choices=["train", "query"], default="train")
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--scales", default="0,0.25,0.5,0.75,1")
    args = parser.parse_args()
    kind = Segment.TRAIN if args.split == "train" else Segment.QUERY
    segments = load_segments(ChannelReader(args.run_dir / "03_latents.mcap"), kind=kind)
    candidates = segments.lengths[min(segments.lengths)].numpy()  # the planning horizon's segments (9 frames)
    rows = candidates[np.unique(np.linspace(0, len(candidates) - 1, min(args.count, len(candidates))).round().astype(int))]
    batch = segments.batch(torch.as_tensor(rows))
    truth = [waypoints(a.numpy()) for a in batch["actions"]]
    print(f"{len(rows)} {args.split} segments of {args.run_dir / '03_latents.mcap'}, {args.seeds} seed(s), ATE in waypoint units")
    planner = Planner.from_pretrained(args.ckpt or args.run_dir / "ckpt")
    for scale in [float(s) for s in args.scales.split(",")]:
        planner.noise_scale = scale
        per_seed = []
        for seed in range(args.seeds):
            errors = []
            for i, row in enumerate(rows):
                one = {k: v[i : i + 1] for k, v in batch.items() if k in ("start_rgb", "goal_rgb", "start_depth", "goal_depth")}
                denoised = planner.denoise_latents(one["start_rgb"], one["goal_rgb"], one["start_depth"], one["goal_depth"], query_seed(seed, segments.ids[row]))
                errors.append(ate(waypoints(planner.refine(denoised.actions, denoised.action_tokens, denoised.visual_tokens)), truth[i]))
            per_seed.append(statistics.mean(errors))
        print(f"noise scale {scale:4.2f}: ATE {statistics.mean(per_seed):.3f}" + (f" (seeds: {', '.join(f'{x:.3f}' for x in per_seed)})" if args.seeds > 1 else ""), flush=True)


if __name__ == "__main__":
    main()
