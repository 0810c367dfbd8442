"""VAE fitting and latent-caching throughput on the default synthetic world.

    python bench/bench_vae.py [--preset tiny] [--train 300] [--test 20] [--steps N]

Renders the world in memory (not timed), fits the preset's VAE exactly as `swam fit-vae` does,
and prints the fitting time, the held-out PSNR (RGB and depth apart), and the encoding
throughput of `swam latents` (one-frame clips, RGB and depth).
Targets (tiny, 64x64, 2 cores): fit in <= 8 minutes, held-out RGB PSNR >= 26 dB.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import dataclasses
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch

from swam_pipeline.depth import inverse_depth, normalize_inverse_depth
from swam_pipeline.latents import encode_frames
from swam_pipeline.vae import VAE_PRESETS, fit_vae
from swam_pipeline.world import WorldConfig, generate_trajectory
from swam_pipeline.world.layout import WorldDatasetConfig, trajectory_seed


def _episode(seed: int):
    _, rgb, depth = generate_trajectory(seed, WorldConfig())
    return rgb, normalize_inverse_depth(inverse_depth(depth))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="tiny", choices=sorted(VAE_PRESETS))
    parser.add_argument("--train", type=int, default=300)
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--steps", type=int)
    parser.add_argument("--blocks", help="block_out_channels, e.g. 8,16,32 (three levels: 4x spatial compression)")
    parser.add_argument("--latent-channels", type=int)
    parser.add_argument("--lr", type=float)
    parser.add_argument("--depth-fraction", type=float)
    parser.add_argument("--batch-size", type=int)
    args = parser.parse_args()
    overrides = {
        "steps": args.steps,
        "latent_channels": args.latent_channels,
        "learning_rate": args.lr,
        "depth_fraction": args.depth_fraction,
        "batch_size": args.batch_size,
        "block_out_channels": tuple(int(v) for v in args.blocks.split(",")) if args.blocks else None,
    }
    config = dataclasses.replace(VAE_PRESETS[args.preset], **{k: v for k, v in overrides.items() if v is not None})
    with ProcessPoolExecutor(2) as pool:
        world = WorldDatasetConfig(train_trajectories=args.train, test_trajectories=args.test)
        train = list(pool.map(_episode, [trajectory_seed(world, i) for i in range(args.train)]))
        test = list(pool.map(_episode, [trajectory_seed(world, args.train + i) for i in range(args.test)]))
    held = np.linspace(0, args.test * 40 - 1, config.held_out_frames).astype(int)
    held_rgb = np.concatenate([t[0] for t in test])[held]
    held_depth = np.concatenate([t[1] for t in test])[held]
    start = time.perf_counter()
    vae, report = fit_vae(config, [t[0] for t in train], [t[1] for t in train], held_rgb, held_depth)
    print(
        f"fit {args.preset}: {report.steps} steps of {config.batch_size} clips in {time.perf_counter() - start:.0f} s "
        f"({report.seconds / report.steps:.2f} s/step); held-out PSNR RGB {report.rgb_psnr_db:.2f} dB, depth "
        f"{report.depth_psnr_db:.2f} dB "
        f"({len(held_rgb)} frames); torch threads {torch.get_num_threads()}"
    )
    frames = np.concatenate([t[0] for t in test])
    start = time.perf_counter()
    encode_frames(vae, frames, 64)
    rate = len(frames) / (time.perf_counter() - start)
    print(
        f"encode {args.preset}: {rate:.0f} frames/s (one-frame clips, batches of 64); a run encodes every frame twice "
        f"(RGB and depth)"
    )


if __name__ == "__main__":
    main()
