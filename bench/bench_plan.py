"""Planning latency per episode (one query) on CPU, split into denoising, VGAR and VAE decoding, and
SWAM against NWM's two-stage planner (nwm_nomad_xN) timed as `swam denoise` + `swam refine` and
`swam baselines` time them.

    python bench/bench_plan.py [--preset tiny] [--repeats 5]

Latency does not depend on the weights, so the preset's models and VAE are built untrained.
Targets (tiny, 2 cores): at most 0.5 s per episode with the default sampler (DDIM, 5 steps); SWAM at
least 10x faster per episode than nwm_nomad_x16. nwm_nomad is timed both ways: its N rollouts one
after another (as the paper times it: its x2..x16 times grow in proportion to N) and all N in one
batch (what `swam baselines` does, and reports as N times the per-candidate share).
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import resource
import statistics

import numpy as np
import torch

from swam_pipeline.baselines.nomad import NoMaDPolicy
from swam_pipeline.baselines.nwm import CANDIDATE_COUNTS, NWMPlanner
from swam_pipeline.model import SWAMTransformer
from swam_pipeline.model.training import TRAIN_PRESETS, WORLD_MODEL_PRESETS, make_scheduler
from swam_pipeline.planner import Planner
from swam_pipeline.vae import VAE_PRESETS, encode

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
    _compare_with_nwm(args, model, vae, scheduler, start, goal, start_depth, goal_depth)
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


def _compare_with_nwm(args, model, vae, scheduler, start, goal, start_depth, goal_depth) -> None:
    """SWAM's episode (denoise + VGAR from cached latents, as `swam denoise` + `swam refine` time it) against nwm_nomad_xN's
    (N nomad candidates, rolled out from the cached start latent, last frames decoded and ranked)."""
    swam = Planner(model, vae, scheduler, 0.25)
    runs = [swam.plan(start, goal, start_depth, goal_depth, seed=i, decode_frames=False).timings for i in range(args.repeats + 1)][1:]
    swam_seconds = statistics.median(r["denoise"] + r["vgar"] for r in runs)
    world_config = WORLD_MODEL_PRESETS[args.preset]
    world_model = SWAMTransformer(**{**SWAMTransformer.load_config_from_preset(args.preset), **world_config.model_kwargs()})
    world = Planner(world_model, vae, make_scheduler(world_config), 0.25)
    policy = NoMaDPolicy(image_size=start.shape[:2]).eval()
    start_latent = encode(vae, start[None, None])[:, 0]
    print(f"SWAM against nwm_nomad (nomad candidates + world-model rollouts, {world.sampler} {world.num_steps} steps), median of {args.repeats}:")
    print(f"  swam: {swam_seconds:.3f} s per episode (denoise + VGAR)")
    for label, rollout_batch in (("one after another (the paper's timing)", 1), ("in one batch", None)):
        times = {}
        for n in CANDIDATE_COUNTS:
            nwm = NWMPlanner(policy, world, counts=(n,), rollout_batch=rollout_batch)
            times[n] = statistics.median(nwm.plan(start[None], goal[None], start_latent, goal, seed=i).seconds[n] for i in range(args.repeats + 1))
        most = CANDIDATE_COUNTS[-1]
        print(f"  nwm_nomad, rollouts {label}: " + ", ".join(f"x{n} {t:.3f} s" for n, t in times.items())
              + f"; swam {times[most] / swam_seconds:.1f}x faster than x{most}")
    print(f"  (`swam baselines` rolls out {most} in one batch per query and charges xN N/{most} of it: x{most} as above)")

if __name__ == "__main__":
    main()
