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

import numpy as np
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
    read_run_file,
    record_provenance,
    tagged,
    up_to_date,
)
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_write_text
from swam_pipeline.errors import InputError
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.mcap_io import ChannelWriter, to_timestamp
from swam_pipeline.messages import compressed_image, encode_jpeg, pose_in_frame, poses_in_frame, world_scene
from swam_pipeline.navigation import (
    ConstantPolicy,
    Episode,
    NavigationConfig,
    Outcome,
    RouteOracle,
    episode_world,
    make_episodes,
    path_figure,
    run_episode,
    summarize,
    to_world,
)
from swam_pipeline.proto.swam.navigation_pb2 import NavigationOutcome
from swam_pipeline.world import WorldConfig, make_scene
from swam_pipeline.world.layout import read_manifest, scene_seeds

NAME = "navigate"
METHODS = ("oracle", "mean_path", "gnm", "nomad", "swam", "nwm_nomad_x16", "nwm_cem")
DEFAULT_METHODS = ("oracle", "mean_path", "gnm", "nomad", "swam")  # nwm_nomad_x16: 16 rollouts a step, an hour
EPISODE_GAP_NS = 1_000_000_000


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


@dataclasses.dataclass
class EpisodeSet:
    """The episodes of a run's split, their scenes and the world they are driven in."""

    episodes: list[Episode]
    scenes: dict
    world: WorldConfig  # the dataset's world (episode_world lengthens its drives where the bands need it)
    spacing: float
    inputs: list[pathlib.Path]  # the files the set follows from (for fingerprints)


def load_episode_set(
    run_dir: pathlib.Path, data_dir: pathlib.Path, split: str, config: NavigationConfig, mixed: bool = False
) -> EpisodeSet:
    """The episodes of one world; `mixed`: the run was decoded from several worlds, and this one's are its scenes
    (trajectories named after its style), with ids prefixed by the style."""
    dataset = read_manifest(data_dir)
    decoded_path = run_dir / DECODED
    decoded = read_run_file(decoded_path)
    names = _split_scenes(decoded, split)
    if mixed:
        names = [name for name in names if name.rpartition("_")[0] == dataset.world.style]
    if not names:
        raise InputError(
            decoded_path, f"no {split} episodes of the {dataset.world.style} world to draw navigation scenes from"
        )
    spacing = next(float(e.metric_waypoint_spacing) for e in decoded.episodes() if not mixed or e.name in set(names))
    label = f"{dataset.world.style}-{split}" if mixed else split
    episodes = make_episodes(scene_seeds(dataset, names), dataset.world, config, label)
    world = episode_world(dataset.world, config)
    scenes = {seed: make_scene(seed, world) for seed in sorted({e.scene_seed for e in episodes})}
    return EpisodeSet(episodes, scenes, dataset.world, spacing, [decoded_path, data_dir / "world.json"])


def episode_record(method: str, outcome: Outcome) -> dict:
    """One episode's line of navigate.json (and sim.json)."""
    episode = outcome.episode
    return {
        "method": method,
        "episode": episode.id,
        "band": episode.band,
        "scene_seed": episode.scene_seed,
        "success": outcome.success,
        "collided": outcome.collided,
        "steps": outcome.steps,
        "spl": outcome.spl,
        "final_distance_m": outcome.final_distance_m,
        "driven_m": outcome.driven_m,
        "route_length_m": episode.route_length_m,
        "rejected_plans": outcome.rejected_plans,
    }


def report_summary(stage: str, method: str, summary: dict, episodes: int) -> None:
    overall = summary["all"]
    report(
        stage,
        f"{method}: success {overall['success']['mean']:.2f}, SPL {overall['spl']['mean']:.2f}, "
        f"collisions {overall['collisions']['mean']:.2f} over {episodes} episodes",
    )


def navigation_document(
    split: str, spacing: float | list[float], settings: dict, results: dict, records: list[dict]
) -> dict:
    return {
        "format": 1,
        "split": split,
        "metric_waypoint_spacing": spacing,
        "config": settings,
        "oracle_note": "oracle knows the robot's pose and follows the route: a ceiling, not a method",
        "methods": results,
        "episodes": records,
    }


def _policies(
    methods: list[str], run_dir: pathlib.Path, spacing: float, device: str = "cpu", precision: str = "auto"
) -> dict:
    """Each method's policy: (camera frame, goal image) -> 8 waypoints in waypoint units (the oracle also gets the
    pose)."""
    policies = {}
    for method in methods:
        if method == "oracle":
            policies[method] = RouteOracle(spacing)
        elif method == "mean_path":
            from swam_pipeline.baselines.pretrained import load_mean_path

            policies[method] = ConstantPolicy(load_mean_path(run_dir / BASELINE_MODELS))
        elif method in ("gnm", "nomad"):
            policies[method] = _baseline_policy(method, run_dir / BASELINE_MODELS, device)
        elif method == "swam":
            policies[method] = _swam_policy(run_dir / CHECKPOINT, device, precision)
        elif method == "nwm_nomad_x16":
            policies[method] = _nwm_policy(run_dir, device)
        elif method == "nwm_cem":
            policies[method] = _cem_policy(run_dir, device)
    return policies


class _Counter:
    """Seeds one plan after another, so that a stochastic policy's episodes are reproducible."""

    def __init__(self):
        self.calls = 0

    def next(self) -> int:
        self.calls += 1
        return self.calls


def _baseline_policy(method: str, models: pathlib.Path, device: str = "cpu"):
    from swam_pipeline.baselines.pretrained import load_baseline
    from swam_pipeline.baselines import GNMPolicy, NoMaDPolicy

    model = load_baseline(GNMPolicy if method == "gnm" else NoMaDPolicy, models / method, device)
    size = tuple(model.config.image_size) if method == "gnm" else tuple(model.observation.config.image_size)
    counter = _Counter()

    def plan(frame: np.ndarray, goal: np.ndarray) -> np.ndarray:
        start, target = fit_to_size(frame[None], size), fit_to_size(goal[None], size)
        if method == "nomad":
            return model.plan(start, target, seed=counter.next())[0]
        return model.plan(start, target)[0]

    return plan


def _nwm_policy(run_dir: pathlib.Path, device: str = "cpu"):
    """nomad's 16 candidates (NoMaD's own temperature, as `swam baselines` ranks them) ranked by the run's world
    model: each candidate rolled out from the frame, the one whose last frame is nearest the goal (1 - SSIM)."""
    from swam_pipeline.baselines.pretrained import load_baseline, load_world_model
    from swam_pipeline.baselines import NoMaDPolicy
    from swam_pipeline.baselines.nwm import NWMPlanner, ssim_distance

    nomad = load_baseline(NoMaDPolicy, run_dir / BASELINE_MODELS / "nomad", device)
    world = load_world_model(run_dir / WORLD_MODEL, device)
    planner = NWMPlanner(nomad, world, ssim_distance, counts=(16,), temperature=1.0)
    size = tuple(nomad.observation.config.image_size)
    counter = _Counter()

    def plan(frame: np.ndarray, goal: np.ndarray) -> np.ndarray:
        result = planner.plan(
            fit_to_size(frame[None], size),
            fit_to_size(goal[None], size),
            fit_to_size(frame[None], world.image_size)[0],
            fit_to_size(goal[None], world.image_size)[0],
            counter.next(),
        )
        return result.waypoints[16]

    return plan


def _cem_policy(run_dir: pathlib.Path, device: str = "cpu"):
    """NWM's cross-entropy method over straight lines around the training paths' prior (the prior `swam baselines`
    fitted), rolled out by the run's world model from the frame and scored against the goal (1 - SSIM)."""
    from swam_pipeline.baselines.pretrained import load_cem_prior, load_world_model
    from swam_pipeline.baselines.nwm import CEMPlanner, ssim_distance

    world = load_world_model(run_dir / WORLD_MODEL, device)
    planner = CEMPlanner(world, *load_cem_prior(run_dir / BASELINE_MODELS), ssim_distance)
    counter = _Counter()
    size = world.image_size
    return lambda frame, goal: (
        planner.plan(fit_to_size(frame[None], size)[0], fit_to_size(goal[None], size)[0], counter.next()).waypoints
    )


def _swam_policy(checkpoint: pathlib.Path, device: str = "cpu", precision: str = "auto"):
    from swam_pipeline.planner import Planner

    planner = Planner.from_pretrained(checkpoint, device=device, precision=precision)
    counter = _Counter()
    return lambda frame, goal: planner.plan(frame, goal, seed=counter.next(), decode_frames=False).waypoints_units


def _outcome_message(time_ns: int, method: str, split: str, outcome: Outcome) -> NavigationOutcome:
    episode = outcome.episode
    return NavigationOutcome(
        timestamp=to_timestamp(time_ns),
        method=method,
        episode=episode.id,
        split=split,
        band=episode.band,
        scene_seed=episode.scene_seed,
        success=outcome.success,
        collided=outcome.collided,
        steps=outcome.steps,
        spl=outcome.spl,
        final_distance_m=outcome.final_distance_m,
        driven_m=outcome.driven_m,
        route_length_m=episode.route_length_m,
        planning_s_per_step=float(np.mean(outcome.planning_seconds)) if outcome.planning_seconds else 0.0,
    )


def record_episode(
    writer, method: str, split: str, outcome: Outcome, scene, world, spacing: float, began_ns: int, frames: bool
) -> int:
    """Write one episode from `began_ns`; returns the time after its last step."""
    dt_ns = int(1e9 / world.rate_hz)
    episode = outcome.episode
    goal = compressed_image(began_ns, method, encode_jpeg(outcome.goal_rgb), "jpeg")
    writer.write(channels.NAVIGATION_GOAL, goal, began_ns)
    for step, pose in enumerate(outcome.path):
        time_ns = began_ns + step * dt_ns
        writer.write(channels.ROBOT_POSE, pose_in_frame(time_ns, channels.WORLD_FRAME, *pose), time_ns)
    if frames:  # the frames the robot saw, at the steps it saw them
        for step, frame in zip(outcome.frame_steps, outcome.frames):
            time_ns = began_ns + step * dt_ns
            writer.write(channels.CAMERA_IMAGE, compressed_image(time_ns, method, encode_jpeg(frame), "jpeg"), time_ns)
    for step, plan in zip(outcome.plan_steps, outcome.plans):  # each plan from the pose of the frame it was made from
        world_points = to_world(plan * spacing, outcome.path[min(step, len(outcome.path) - 1)])
        time_ns = began_ns + int(step) * dt_ns
        writer.write(channels.NAVIGATION_PLAN, poses_in_frame(time_ns, channels.WORLD_FRAME, world_points), time_ns)
    end_ns = began_ns + max(len(outcome.path) - 1, 0) * dt_ns
    lines = [(episode.route, (0.2, 0.8, 0.3, 1.0)), (outcome.path[:, :2], (0.2, 0.4, 1.0, 1.0))]
    update = world_scene(
        end_ns,
        channels.WORLD_FRAME,
        f"{method}/{episode.id}",
        (scene.circ_c, scene.circ_r),
        (scene.seg_a, scene.seg_b),
        lines,
    )
    writer.write(channels.NAVIGATION_SCENE, update, end_ns)
    writer.write(channels.NAVIGATION_OUTCOME, _outcome_message(end_ns, method, split, outcome), end_ns)
    return end_ns + EPISODE_GAP_NS


def _split_scenes(decoded, split: str) -> list[str]:
    """Names of the episodes (scenes) of `split`: the test episodes, or those holding the val queries."""
    if split == "test":
        names = [r.message.name for r in decoded.messages([channels.EPISODE.topic]) if r.message.split == "test"]
    else:
        names = sorted(
            {r.message.episode for r in decoded.messages([channels.SEGMENT.topic]) if r.message.split == "val"}
        )
    return names


def run(args: argparse.Namespace) -> int:
    methods = method_list(args.methods, METHODS)
    config = navigation_config(args)
    mixed = len(args.data_dir) > 1
    episode_sets = [load_episode_set(args.run_dir, d, args.split, config, mixed) for d in args.data_dir]
    inputs = list(dict.fromkeys(path for episode_set in episode_sets for path in episode_set.inputs))
    inputs += [args.run_dir / CHECKPOINT / "model"] if "swam" in methods else []
    inputs += [args.run_dir / BASELINE_MODELS / m for m in methods if m in ("gnm", "nomad", "mean_path")]
    inputs += (
        [args.run_dir / BASELINE_MODELS / "nomad", args.run_dir / WORLD_MODEL / "model"]
        if "nwm_nomad_x16" in methods
        else []
    )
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
    policies = _policies(methods, args.run_dir, first.spacing, args.device, precision)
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
