"""Planning latency per episode (one query) on CPU, from the two RGB images to the actions, in parts: depth
estimation, encoding, denoising, VGAR (and decoding the predicted frames, apart); and SWAM against NWM's
two-stage planner (nwm_nomad_xN) timed the same way (sampling, encoding, rollouts, ranking).

    python bench/bench_plan.py [--preset tiny] [--repeats 5]

Latency does not depend on the weights, so the preset's models, VAE and depth network are built
untrained. Targets (tiny, 2 cores): at most 0.5 s per episode with the default sampler; SWAM at least
10x faster per episode than nwm_nomad_x16, and a distilled student (1 or 2 steps, timed here as the same network
sampled in that many steps) at least 30x. nwm_nomad is timed both ways: its N rollouts one after
another (as the paper times it, and `swam baselines` charges them) and all N in one batch.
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
from swam_pipeline.depth.learned import LearnedDepth
from swam_pipeline.depth.mono import DEPTH_FIT_PRESETS, MonoDepthNet
from swam_pipeline.model import SWAMTransformer
from swam_pipeline.model.training import TRAIN_PRESETS, WORLD_MODEL_PRESETS, make_scheduler
from swam_pipeline.planner import Planner
from swam_pipeline.vae import VAE_PRESETS

SETTINGS = [
    ("ddim", 5, "leading"),
    ("ddim", 5, "trailing"),
    ("ddim", 10, "trailing"),
    ("ddim", 25, "trailing"),
    ("dpm++", 10, "trailing"),
    ("ddpm", 100, "trailing"),
    ("ddpm", 1000, "leading"),
]


def _untrained_depth(preset: str, device: str = "cpu") -> LearnedDepth:
    """The learned depth backend with an untrained network of the preset's shape (latency does not depend on
    weights)."""
    import tempfile

    config = DEPTH_FIT_PRESETS[preset]
    with tempfile.TemporaryDirectory() as folder:
        MonoDepthNet(widths=config.widths, image_size=config.image_size).save_pretrained(folder)
        return LearnedDepth(folder, device)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="tiny", choices=["micro", "tiny"])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset(args.preset))
    vae = VAE_PRESETS[args.preset].build()
    scheduler = make_scheduler(TRAIN_PRESETS[args.preset])
    size = VAE_PRESETS[args.preset].sample_size
    rng = np.random.default_rng(0)
    start, goal = (rng.integers(0, 255, (*size, 3), dtype=np.uint8) for _ in range(2))
    depth = _untrained_depth(args.preset, args.device)
    print(
        f"planning latency, {args.preset} preset ({sum(p.numel() for p in model.parameters()) / 1e6:.2f}M-parameter "
        f"model, {size[1]}x{size[0]} frames), "
        f"torch threads {torch.get_num_threads()}, median of {args.repeats}:"
    )
    for sampler, steps, spacing in SETTINGS:
        planner = Planner(
            model,
            vae,
            scheduler,
            0.25,
            sampler=sampler,
            steps=steps,
            timestep_spacing=spacing,
            depth_backend=depth,
            device=args.device,
        )
        planner.plan(start, goal)
        runs = [planner.plan(start, goal, seed=i).timings for i in range(args.repeats if steps < 500 else 1)]
        median = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
        print(
            f"  {sampler:5s} {steps:4d} steps ({spacing}): total {median['total']:.3f} s = depth "
            f"{median['depth']:.3f} + encode {median['encode']:.3f} "
            f"+ denoise {median['denoise']:.3f} + VGAR {median['vgar'] * 1000:.1f} ms; decoding the frames "
            f"{median['decode']:.3f} s more"
        )
    _compare_with_nwm(args, model, vae, scheduler, start, goal, depth)
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


def _compare_with_nwm(args, model, vae, scheduler, start, goal, depth) -> None:
    """SWAM's episode against nwm_nomad_xN's (N nomad candidates, the start frame encoded, N rollouts, the last
    frames decoded and ranked), each from the two RGB images, as the stages time them."""
    swam_seconds = {}
    for steps in (5, 2, 1):  # the planner's default, and a distilled student's (`swam distill`: the same network)
        swam = Planner(model, vae, scheduler, 0.25, depth_backend=depth, steps=steps, device=args.device)
        runs = [swam.plan(start, goal, seed=i, decode_frames=False).timings for i in range(args.repeats + 1)][1:]
        swam_seconds[steps] = statistics.median(r["total"] for r in runs)
    world_config = WORLD_MODEL_PRESETS[args.preset]
    world_model = SWAMTransformer(
        **{**SWAMTransformer.load_config_from_preset(args.preset), **world_config.model_kwargs()}
    )
    world = Planner(world_model, vae, make_scheduler(world_config), 0.25, device=args.device)
    policy = NoMaDPolicy(image_size=start.shape[:2]).eval().to(args.device)
    print(
        f"SWAM against nwm_nomad (nomad candidates + world-model rollouts, {world.sampler} {world.num_steps} steps), "
        f"median of {args.repeats}:"
    )
    for steps, seconds in swam_seconds.items():
        print(f"  swam, DDIM {steps} step(s): {seconds:.3f} s per episode (depth, encode, denoise, VGAR)")
    for label, rollout_batch in (("one after another (the paper's timing)", 1), ("in one batch", None)):
        times = {}
        for n in CANDIDATE_COUNTS:
            nwm = NWMPlanner(policy, world, counts=(n,), rollout_batch=rollout_batch)
            times[n] = statistics.median(
                sum(nwm.plan(start[None], goal[None], start, goal, seed=i).time_breakdown[n].values())
                for i in range(args.repeats + 1)
            )
        most = CANDIDATE_COUNTS[-1]
        print(
            f"  nwm_nomad, rollouts {label}: "
            + ", ".join(f"x{n} {t:.3f} s" for n, t in times.items())
            + f"; swam against x{most}: "
            + ", ".join(
                f"{steps} step(s) {times[most] / seconds:.1f}x faster" for steps, seconds in swam_seconds.items()
            )
        )


if __name__ == "__main__":
    main()
