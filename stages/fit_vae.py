"""swam fit-vae: fit the preset's CogVideoX VAE on the run's RGB frames and depth maps -> <run>/vae/.

The folder loads with AutoencoderKLCogVideoX.from_pretrained; fit_report.json beside the weights
holds the held-out PSNR (RGB and depth apart) and the fitting time. Held-out frames, and the latent
statistics the scaling factor comes from, are the val split's: the test split is read by scoring alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

import numpy as np
import torch
from tqdm import tqdm

from stages.arguments import add_max_val_episodes_argument, max_val_setting, non_negative_int, positive_int
from swam_pipeline.datasets.splits import spread
from stages.progress import report, step_progress
from stages.run_folder import DECODED, DEPTH, VAE, fingerprint, folder_up_to_date, stamp_folder, read_run_file
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.budget import training_cost
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.frames import read_episode_frames
from swam_pipeline.vae import VAE_PRESETS, fit_vae

NAME = "fit-vae"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap and 02_depth.mcap"
    )
    parser.add_argument("--preset", choices=sorted(VAE_PRESETS), default="tiny")
    parser.add_argument("--steps", type=positive_int, help="optimisation steps (default: the preset's)")
    parser.add_argument(
        "--temporal-compression", type=int, choices=[1, 4], help="1 (a latent per frame) or 4 (CogVideoX's)"
    )
    parser.add_argument(
        "--max-episodes", type=positive_int, default=400, help="training episodes held in memory for fitting"
    )
    add_max_val_episodes_argument(parser)
    parser.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    config = VAE_PRESETS[args.preset]
    overrides = {"steps": args.steps, "temporal_compression_ratio": args.temporal_compression}
    config = dataclasses.replace(config, **{k: v for k, v in overrides.items() if v is not None})
    if config.temporal_compression_ratio == 4 and config.clip_frames % 8 != 1:
        config = dataclasses.replace(config, clip_frames=9)
    decoded_path, depth_path, output = args.run_dir / DECODED, args.run_dir / DEPTH, args.run_dir / VAE
    settings = {"preset": args.preset, "config": dataclasses.asdict(config), "max_episodes": args.max_episodes}
    max_val_setting(args, settings)
    digest = fingerprint(NAME, settings, [decoded_path, depth_path])
    if not args.force and folder_up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)

    decoded, depth = read_run_file(decoded_path), read_run_file(depth_path)
    episodes = decoded.episodes()
    train = [e for e in episodes if e.split == "train"]
    val = [e for e in episodes if e.split == "val"]
    if not train or not val:
        raise InputError(
            decoded_path,
            f"fitting needs episodes in both the train and the val split ({len(train)} and {len(val)} found)",
        )
    chosen = spread(train, args.max_episodes)
    rgb, depth_maps = [], []
    for frames in tqdm(
        read_episode_frames(decoded, depth, chosen),
        total=len(chosen),
        desc="fit-vae: loading",
        unit="episode",
        leave=False,
    ):
        rgb.append(frames.rgb)
        depth_maps.append(frames.depth)
    held_rgb, held_depth = _held_out(decoded, depth, spread(val, args.max_val_episodes), config.held_out_frames)

    with tqdm(total=config.steps, desc="fit-vae", unit="step") as bar:
        vae, fit = fit_vae(config, rgb, depth_maps, held_rgb, held_depth, step_progress(bar, 10))
    with atomic_folder(output, "vae") as staging:
        vae.save_pretrained(staging)
        fit_summary = {
            "preset": args.preset,
            **training_cost(fit.steps, config.batch_size, fit.seconds),
            "rgb_psnr_db": round(fit.rgb_psnr_db, 2),
            "depth_psnr_db": round(fit.depth_psnr_db, 2),
            "scaling_factor": fit.scaling_factor,
            "held_out_frames": len(held_rgb),
            "temporal_compression_ratio": config.temporal_compression_ratio,
            "final_loss": fit.losses[-1],
        }
        (staging / "fit_report.json").write_text(json.dumps(fit_summary, indent=2))
        stamp_folder(staging, NAME, settings, digest)
    report(
        NAME,
        f"wrote {output}: {fit.steps} steps in {fit.seconds:.0f} s; held-out PSNR RGB {fit.rgb_psnr_db:.2f} dB, depth "
        f"{fit.depth_psnr_db:.2f} dB "
        f"({len(held_rgb)} val frames)",
    )
    return 0


def _held_out(decoded: ChannelReader, depth: ChannelReader, episodes, count: int) -> tuple[np.ndarray, np.ndarray]:
    """`count` frames spread evenly over the given (val) episodes."""
    rgb, depth_maps = [], []
    for frames in read_episode_frames(decoded, depth, episodes):
        rgb.append(frames.rgb)
        depth_maps.append(frames.depth)
    rgb, depth_maps = np.concatenate(rgb), np.concatenate(depth_maps)
    pick = np.linspace(0, len(rgb) - 1, min(count, len(rgb))).round().astype(int)
    return rgb[pick], depth_maps[pick]
