"""swam world: render the embedded synthetic world into a dataset folder (NWM/GNM layout)."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import re

from tqdm import tqdm

from stages.arguments import non_negative_int, positive_int
from stages.progress import report
from swam_pipeline.errors import InputError
from swam_pipeline.world.config import CAMERA_RANGES
from swam_pipeline.world.layout import WORLD_PRESETS, is_current, write_world
from swam_pipeline.world.style import load_style, named_styles

NAME = "world"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", choices=sorted(WORLD_PRESETS), default="tiny")
    parser.add_argument(
        "--out",
        type=pathlib.Path,
        default=pathlib.Path("data/synthetic"),
        help="dataset folder to write (default: data/synthetic)",
    )
    parser.add_argument("--seed", type=non_negative_int, help="world seed (default: the preset's)")
    parser.add_argument("--train", type=positive_int, help="training trajectories")
    parser.add_argument("--test", type=positive_int, help="test trajectories")
    parser.add_argument("--frames", type=positive_int, help="frames per trajectory (4 Hz)")
    parser.add_argument("--queries", type=positive_int, help="evaluation queries in navigation_eval.pkl")
    parser.add_argument(
        "--style",
        default="outdoor",
        help=f"a named style ({', '.join(named_styles())}), random:SEED (drawn from documented ranges) or a style "
        "file (docs/datasets.md)",
    )
    parser.add_argument("--size", type=image_size, help="camera image size WxH, e.g. 64x64 or 160x120")
    parser.add_argument("--workers", type=positive_int, help="rendering processes (default: one per core)")
    parser.add_argument(
        "--force", action="store_true", help="re-render even when the folder matches the configuration"
    )


def image_size(text: str) -> tuple[int, int]:
    """--size WxH: (width, height), each side in the camera's range (CAMERA_RANGES)."""
    (low, high, _), (low_h, high_h, _) = CAMERA_RANGES["width"], CAMERA_RANGES["height"]
    match = re.fullmatch(r"(\d+)x(\d+)", text)
    width, height = (int(match.group(1)), int(match.group(2))) if match else (0, 0)
    if not (match and low <= width <= high and low_h <= height <= high_h):
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT, each side {low} to {high} pixels (e.g. 64x64), not {text!r}"
        )
    return width, height


def config_from_args(args: argparse.Namespace):
    config = WORLD_PRESETS[args.preset]
    style = load_style(args.style)
    # the preset sets the dataset's size, the style everything the world looks and drives like
    world = dataclasses.replace(style.world, frames_per_trajectory=config.world.frames_per_trajectory)
    config = dataclasses.replace(config, jpeg_quality=style.jpeg_quality)
    camera = world.camera
    if args.size:
        camera = dataclasses.replace(camera, width=args.size[0], height=args.size[1])
    try:
        world = dataclasses.replace(
            world,
            camera=camera,
            **{k: v for k, v in {"frames_per_trajectory": args.frames}.items() if v is not None},
        )
    except ValueError as error:
        raise InputError(f"--frames {args.frames}", str(error)) from None
    overrides = {
        "seed": args.seed,
        "train_trajectories": args.train,
        "test_trajectories": args.test,
        "queries": args.queries,
    }
    config = dataclasses.replace(config, world=world, **{k: v for k, v in overrides.items() if v is not None})
    if world.frames_per_trajectory <= 8:
        raise InputError(
            f"--frames {world.frames_per_trajectory}", "a trajectory needs more than 8 frames (the planning horizon)"
        )
    if config.train_trajectories < 1 or config.test_trajectories < 1:
        raise InputError("--train/--test", "both splits need at least one trajectory")
    return config


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if not args.force and is_current(args.out, config):
        report(NAME, f"{args.out} is up to date")
        return 0
    total = config.train_trajectories + config.test_trajectories
    with tqdm(total=total * config.world.frames_per_trajectory, desc="world", unit="frame") as progress:
        write_world(args.out, config, workers=args.workers, on_trajectory=progress.update)
    camera = config.world.camera
    report(
        NAME,
        f"wrote {args.out}: {config.train_trajectories} train + {config.test_trajectories} test trajectories of "
        f"{config.world.frames_per_trajectory} frames at {camera.width}x{camera.height}, {config.queries} queries "
        f"(style {config.world.style}, {config.world.waypoint_spacing_m:g} m per waypoint unit; seed {config.seed})",
    )
    return 0
