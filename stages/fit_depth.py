"""swam fit-depth: train the library's monocular depth network on the training split's true depth ->
<run>/depth_model/.

The folder loads with MonoDepthNet.from_pretrained and is what `swam depth --backend learned --weights
<run>/depth_model` labels every frame with; fit_report.json beside the weights holds the fitting cost
and its accuracy on val frames (AbsRel and delta < 1.25 on metric depth). The weights kept are those
with the best val AbsRel. The test split is not read.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

import numpy as np
import torch
from tqdm import tqdm

from stages.arguments import (
    add_budget_argument,
    add_max_val_episodes_argument,
    budget_seconds,
    max_val_setting,
    non_negative_int,
    positive_int,
)
from swam_pipeline.datasets.splits import spread
from stages.progress import report, step_progress
from stages.run_folder import DECODED, DEPTH_MODEL, fingerprint, folder_up_to_date, stamp_folder, read_run_file
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.depth.dataset import NO_SHIPPED_DEPTH
from swam_pipeline.depth.mono import DEPTH_FIT_PRESETS, fit_depth
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.frames import read_true_depth_frames

NAME = "fit-depth"
FIT_REPORT = "fit_report.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--run-dir",
        type=pathlib.Path,
        required=True,
        help="run folder holding 01_decoded.mcap (with the dataset's depth)",
    )
    parser.add_argument("--preset", choices=sorted(DEPTH_FIT_PRESETS), default="tiny")
    add_budget_argument(parser, "none: the preset's step count, swam_pipeline.budget.PRESET_STEPS")
    parser.add_argument("--max-episodes", type=positive_int, default=300, help="training episodes held in memory")
    add_max_val_episodes_argument(parser)
    parser.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    config = DEPTH_FIT_PRESETS[args.preset]
    if (budget := budget_seconds(args)) is not None:
        config = dataclasses.replace(config, budget_s=budget)
    decoded_path, output = args.run_dir / DECODED, args.run_dir / DEPTH_MODEL
    settings = {"preset": args.preset, "config": dataclasses.asdict(config), "max_episodes": args.max_episodes}
    max_val_setting(args, settings)
    digest = fingerprint(NAME, settings, [decoded_path])
    if not args.force and folder_up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    decoded = read_run_file(decoded_path)
    episodes = decoded.episodes()
    lacking = [e.name for e in episodes if not e.has_depth]
    if lacking:
        raise InputError(
            decoded_path, f"episode {lacking[0]}: {NO_SHIPPED_DEPTH}; fit-depth learns from the dataset's own depth"
        )
    train = [e for e in episodes if e.split == "train"]
    val = [e for e in episodes if e.split == "val"]
    if not train or not val:
        raise InputError(
            decoded_path,
            f"fit-depth needs episodes in the train and the val split ({len(train)} and {len(val)} found)",
        )
    chosen = spread(train, args.max_episodes)
    rgb, depth = _load(decoded, chosen, "training")
    val_rgb, val_depth = _load(decoded, spread(val, args.max_val_episodes), "val")
    with tqdm(desc="fit-depth", unit="step") as bar:
        model, summary = fit_depth(config, rgb, depth, val_rgb, val_depth, step_progress(bar, 20))
    with atomic_folder(output, "depth model") as staging:
        model.save_pretrained(staging)
        (staging / FIT_REPORT).write_text(
            json.dumps(
                {"preset": args.preset, "training_frames": len(rgb), "val_frames": len(val_rgb), **summary}, indent=2
            )
        )
        stamp_folder(staging, NAME, settings, digest)
    val_accuracy = summary["val"]
    report(
        NAME,
        f"wrote {output}: {summary['steps']} steps of {config.batch_size} in {summary['seconds']:.0f} s on {len(rgb)} "
        f"frames; "
        f"val AbsRel {val_accuracy['abs_rel']:.3f}, delta<1.25 {val_accuracy['delta1']:.3f} ({len(val_rgb)} frames)",
    )
    return 0


def _load(decoded: ChannelReader, episodes, what: str) -> tuple[np.ndarray, np.ndarray]:
    rgb, depth = [], []
    for frames, metric in tqdm(
        read_true_depth_frames(decoded, episodes),
        total=len(episodes),
        desc=f"fit-depth: loading {what} frames",
        unit="episode",
        leave=False,
    ):
        rgb.append(frames)
        depth.append(metric)
    if not rgb:
        raise InputError(decoded.paths[0], f"no {what} frame has both an image and the dataset's depth")
    if len({f.shape[1:] for f in rgb}) > 1:
        raise InputError(decoded.paths[0], "frames of different sizes: fit-depth needs one frame size")
    return np.concatenate(rgb), np.concatenate(depth)
