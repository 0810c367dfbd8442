"""Planning latency per episode (one query) on CPU, split into denoising, VGAR and VAE decoding.

    python bench/bench_plan.py [--preset tiny] [--repeats 5]

Latency does not depend on the weights, so the preset's model and VAE are built untrained.
Target (tiny, 2 cores): at most 0.5 s per episode with the default sampler (DDIM, 5 steps).
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import resource
import statistics

import numpy as np
import torch

from swam_pipeline.model import SWAMTransformer
from swam_pipeline.model.training import TRAIN_PRESETS, make_scheduler
from swam_pipeline.planner import Planner
from swam_pipeline.vae import VAE_PRESETS

SETTINGS = [("ddim", 5), ("ddim", 10), ("ddim", 25), ("dpm++", 10), ("dpm++", 20), ("ddpm", 100), ("ddpm", 1000)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="tiny", choices=["micro", "tiny"])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset(args.preset))
    vae = VAE_PRESETS[args.preset].build()
    scheduler = make_scheduler(TRAIN_PRESETS[args.preset])
    size = VAE_PRESETS[args.preset].sample_size
    rng = np.random.default_rng(0)
    start, goal = (rng.integers(0, 255, (*size, 3), dtype=np.uint8) for _ in range(2))
    start_depth, goal_depth = (rng.uniform(-1, 1, size).astype(np.float32) for _ in range(2))
    print(f"planning latency, {args.preset} preset ({sum(p.numel() for p in model.parameters()) / 1e6:.2f}M-parameter model, {size[1]}x{size[0]} frames), "
          f"torch threads {torch.get_num_threads()}, median of {args.repeats}:")
    for sampler, steps in SETTINGS:
        planner = Planner(model, vae, scheduler, 0.25, sampler=sampler, steps=steps)
        planner.plan(start, goal, start_depth, goal_depth)
        runs = [planner.plan(start, goal, start_depth, goal_depth, seed=i).timings for i in range(args.repeats if steps < 500 else 1)]
        median = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
        print(f"  {sampler:5s} {steps:4d} steps: total {median['total']:.3f} s = encode {median['encode']:.3f} + denoise {median['denoise']:.3f} "
              f"+ VGAR {median['vgar'] * 1000:.1f} ms + decode {median['decode']:.3f}")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
