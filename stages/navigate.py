"""swam navigate: closed-loop navigation in the embedded world -> 07_navigate.mcap, navigate.json.

Each method drives the robot of a fixed, seeded episode set (swam_pipeline.navigation) drawn from the
run's test scenes (`--split val` for choosing): at the data's rate the robot renders its camera
frame, the method plans from it and the goal image, and the robot drives the plan's first waypoint.
SWAM estimates depth from the frame with its checkpoint's own estimator, never the renderer's.
Methods: swam (the run's checkpoint), gnm and nomad (the run's trained baselines), mean_path (the
floor) and oracle (the ceiling: it knows the robot's pose and follows the route; labelled oracle).

07_navigate.mcap: each method's episodes one after another on the timeline: the robot's frames on
/camera/image and poses on /robot/pose, /navigate/goal at each episode's first step, each step's
plan on /navigate/plan, the obstacles, route and driven path on /navigate/scene and the outcome on
/navigate/outcome. navigate.json: the configuration, each method's summary (overall and per goal
band: success, SPL, final distance, collisions with bootstrap 95 % intervals; steps, planning time
per step) and every episode's outcome.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import re

import torch
from tqdm import tqdm

from stages.arguments import (
    add_device_argument,
    add_precision_argument,
    precision_setting,
    method_list,
    non_negative_int,
    positive_float,
    positive_int,
)
from stages.progress import report
from stages.run_folder import (
    BASELINE_MODELS,
    CHECKPOINT,
    DECODED,
    NAVIGATE,
    NAVIGATE_JSON,
    WORLD_MODEL,
    fingerprint,
    record_provenance,
    tagged,
    up_to_date,
)
from swam_pipeline.atomic import atomic_write_text
from swam_pipeline.mcap_io import ChannelWriter
from swam_pipeline.navigation import (
    EPISODE_GAP_NS,
    TrainedFolders,
    episode_record,
    load_episode_set,
    navigation_document,
    record_episode,
    trained_policies,
    NavigationConfig,
    RouteOracle,
    episode_world,
    path_figure,
    run_episode,
    summarize,
)

NAME = "navigate"
METHODS = ("oracle", "mean_path", "gnm", "nomad", "swam", "nwm_nomad_x16", "nwm_cem", "condition_encoder_only")
DEFAULT_METHODS = ("oracle", "mean_path", "gnm", "nomad", "swam")  # the world model's: a second a step


# The farthest goal a band may set, in frames of the drive: beyond it an episode's world is too long to render.
MAX_BAND = 256


def band_list(text: str) -> tuple[int, ...]:
    """--bands: comma-separated frame counts from 1 to MAX_BAND."""
    try:
        bands = tuple(int(b) for b in text.split(",") if b.strip())
    except ValueError:
        bands = ()
    if not bands or min(bands) < 1 or max(bands) > MAX_BAND:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated frame counts from 1 to {MAX_BAND} (e.g. 8,16,32), not {text!r}"
        )
    return bands


def output_tag(text: str) -> str:
    """--tag: lower-case letters, digits and underscores."""
    if not re.fullmatch(r"[a-z0-9_]{1,40}", text):
        raise argparse.ArgumentTypeError(f"{text!r}: expected up to 40 lower-case letters, digits or underscores")
    return text


def add_episode_arguments(parser: argparse.ArgumentParser, recording: str) -> None:
    """The episode set and the loop's rules, which `swam navigate` and `swam sim` share."""
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="a trained run (ckpt/, baselines/)")
    parser.add_argument(
        "--data-dir",
        type=pathlib.Path,
        action="append",
        required=True,
        help="the embedded world the run was decoded from (world.json); repeat it for a run decoded from several "
        "(make pipeline MIX=...): each world's test scenes are driven with its own spacing",
    )
    parser.add_argument("--split", choices=["test", "val"], default="test", help="scenes to draw episodes from")
    parser.add_argument(
        "--bands", type=band_list, default=(8, 16, 32), help="goal distances, frames of the robot's drive (8,16,32)"
    )
    parser.add_argument("--episodes-per-band", type=positive_int, default=34)
    parser.add_argument("--success-radius", type=positive_float, default=1.0, help="waypoint units")
    parser.add_argument("--step-limit-factor", type=positive_float, default=3.0, help="x the band")
    parser.add_argument("--allow-contact", action="store_true", help="touching an obstacle does not end an episode")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="the episode set's seed")
    parser.add_argument("--no-frames", action="store_true", help=f"leave the camera frames out of {recording}")
    parser.add_argument(
        "--tag",
        type=output_tag,
        help=f"write {tagged(recording, 'TAG')} and its JSON beside the untagged ones (a second episode set or "
        "method list; the report shows each)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_episode_arguments(parser, NAVIGATE)
    parser.add_argument(
        "--methods", default=",".join(DEFAULT_METHODS), help=f"comma-separated, of {', '.join(METHODS)}"
    )
    parser.add_argument("--execute-waypoints", type=positive_int, default=1, help="plan waypoints driven per plan")
    add_device_argument(parser)
    add_precision_argument(parser)
    parser.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--force", action="store_true")


def navigation_config(args: argparse.Namespace) -> NavigationConfig:
    return NavigationConfig(
        bands=args.bands,
        episodes_per_band=args.episodes_per_band,
        success_radius_units=args.success_radius,
        step_limit_factor=args.step_limit_factor,
        execute_waypoints=getattr(args, "execute_waypoints", 1),
        allow_contact=args.allow_contact,
        seed=args.seed,
    )


def report_summary(stage: str, method: str, summary: dict, episodes: int) -> None:
    overall = summary["all"]
    report(
        stage,
        f"{method}: success {overall['success']['mean']:.2f}, SPL {overall['spl']['mean']:.2f}, "
        f"collisions {overall['collisions']['mean']:.2f} over {episodes} episodes",
    )


def run(args: argparse.Namespace) -> int:
    methods = method_list(args.methods, METHODS)
    config = navigation_config(args)
    mixed = len(args.data_dir) > 1
    episode_sets = [load_episode_set(args.run_dir / DECODED, d, args.split, config, mixed) for d in args.data_dir]
    inputs = list(dict.fromkeys(path for episode_set in episode_sets for path in episode_set.inputs))
    inputs += [args.run_dir / CHECKPOINT / "model"] if {"swam", "condition_encoder_only"} & set(methods) else []
    inputs += [
        args.run_dir / BASELINE_MODELS / m
        for m in methods
        if m in ("gnm", "nomad", "mean_path", "condition_encoder_only")
    ]
    inputs += [args.run_dir / BASELINE_MODELS / "nomad"] if "nwm_nomad_x16" in methods else []
    inputs += [args.run_dir / BASELINE_MODELS / "nwm_cem"] if "nwm_cem" in methods else []
    inputs += [args.run_dir / WORLD_MODEL / "model"] if {"nwm_nomad_x16", "nwm_cem"} & set(methods) else []
    settings = {
        "methods": methods,
        "split": args.split,
        "navigation": dataclasses.asdict(config),
        "frames": not args.no_frames,
    }
    precision = precision_setting(args, settings)
    digest = fingerprint(NAME, settings, inputs)
    output, summary_path = args.run_dir / tagged(NAVIGATE, args.tag), args.run_dir / tagged(NAVIGATE_JSON, args.tag)
    if not args.force and up_to_date(output, digest) and summary_path.is_file():
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    first = episode_sets[0]
    folders = TrainedFolders(args.run_dir / CHECKPOINT, args.run_dir / BASELINE_MODELS, args.run_dir / WORLD_MODEL)
    policies = trained_policies(methods, folders, first.spacing, args.device, precision)
    results, records, driven = {}, [], {}
    time_ns = EPISODE_GAP_NS  # the timeline starts one gap after zero (a zero stamp reads as unset)
    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, settings, digest)
        for method, policy in policies.items():
            outcomes = driven[method] = []
            for episode_set in episode_sets:
                spacing, scenes = episode_set.spacing, episode_set.scenes
                world = episode_world(episode_set.world, config)
                drive = RouteOracle(spacing) if method == "oracle" else policy  # the oracle drives in metres
                for episode in tqdm(episode_set.episodes, desc=f"navigate: {method}", unit="episode", leave=False):
                    outcome = run_episode(episode, drive, world, config, spacing, scenes[episode.scene_seed])
                    outcomes.append(outcome)
                    time_ns = record_episode(
                        writer,
                        method,
                        args.split,
                        outcome,
                        scenes[episode.scene_seed],
                        world,
                        spacing,
                        time_ns,
                        not args.no_frames,
                    )
                    records.append(episode_record(method, outcome))
            results[method] = summarize(outcomes, seed=args.seed)
            report_summary(NAME, method, results[method], len(outcomes))
    spacings = [episode_set.spacing for episode_set in episode_sets]
    document = navigation_document(args.split, spacings[0] if not mixed else spacings, settings, results, records)
    # The figure draws the first world's episodes over its scene map.
    first_ids = {episode.id for episode in first.episodes}
    shown = {method: [o for o in outcomes if o.episode.id in first_ids] for method, outcomes in driven.items()}
    document["figure"] = path_figure(shown, first.scenes, config.success_radius_units * first.spacing)
    atomic_write_text(summary_path, json.dumps(document, indent=2))
    report(NAME, f"wrote {output} and {summary_path}")
    return 0
