"""The policies closed-loop navigation drives with, loaded from a trained run: each a function (camera frame, goal
image) -> 8 waypoints in waypoint units, its sampling seeded one plan after another so that episodes reproduce."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np

from swam_pipeline.errors import InputError
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.navigation.loop import ConstantPolicy, RouteOracle


@dataclass(frozen=True)
class TrainedFolders:
    """Where a trained run keeps its models: SWAM's checkpoint, the baselines' folders, the world model."""

    checkpoint: pathlib.Path
    baselines: pathlib.Path
    world_model: pathlib.Path


def trained_policies(
    methods: list[str],
    folders: TrainedFolders,
    spacing: float,
    device: str = "cpu",
    precision: str = "auto",
) -> dict:
    """Each method's policy: (camera frame, goal image) -> 8 waypoints in waypoint units (the oracle also gets the
    pose), from the trained run's folders."""
    policies = {}
    for method in methods:
        if method == "oracle":
            policies[method] = RouteOracle(spacing)
        elif method == "mean_path":
            from swam_pipeline.baselines.pretrained import load_mean_path

            policies[method] = ConstantPolicy(load_mean_path(folders.baselines))
        elif method in ("gnm", "nomad"):
            policies[method] = _baseline_policy(method, folders.baselines, device)
        elif method == "swam":
            policies[method] = _swam_policy(folders.checkpoint, device, precision)
        elif method == "nwm_nomad_x16":
            policies[method] = _nwm_policy(folders, device)
        elif method == "nwm_cem":
            policies[method] = _cem_policy(folders, device)
        elif method == "condition_encoder_only":
            policies[method] = _condition_encoder_policy(folders, device, precision)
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

    model = load_baseline(method, models / method, device)
    size = tuple(model.config.image_size) if method == "gnm" else tuple(model.observation.config.image_size)
    counter = _Counter()

    def plan(frame: np.ndarray, goal: np.ndarray) -> np.ndarray:
        start, target = fit_to_size(frame[None], size), fit_to_size(goal[None], size)
        if method == "nomad":
            return model.plan(start, target, seed=counter.next())[0]
        return model.plan(start, target)[0]

    return plan


def _nwm_policy(folders: TrainedFolders, device: str = "cpu"):
    """nomad's 16 candidates at the candidate temperature `swam baselines` chose on val, ranked by the run's world
    model: each candidate rolled out from the frame, the one whose last frame is nearest the goal (1 - SSIM)."""
    from swam_pipeline.baselines.pretrained import load_baseline, load_world_model, read_train_report
    from swam_pipeline.baselines import NoMaDPolicy
    from swam_pipeline.baselines.nwm import NWMPlanner, ssim_distance

    nomad = load_baseline(NoMaDPolicy, folders.baselines / "nomad", device)
    temperature = read_train_report(folders.baselines / "nomad").get("candidate_temperature")
    if temperature is None:
        raise InputError(
            folders.baselines / "nomad",
            "no candidate temperature chosen on val for nwm_nomad: run `swam baselines` with nwm_nomad on this run",
        )
    world = load_world_model(folders.world_model, device)
    planner = NWMPlanner(nomad, world, ssim_distance, counts=(16,), temperature=temperature)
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


def _cem_policy(folders: TrainedFolders, device: str = "cpu"):
    """NWM's cross-entropy method over straight lines around the training paths' prior (the prior `swam baselines`
    fitted), rolled out by the run's world model from the frame and scored against the goal (1 - SSIM)."""
    from swam_pipeline.baselines.pretrained import load_cem_prior, load_world_model
    from swam_pipeline.baselines.nwm import CEMPlanner, ssim_distance

    world = load_world_model(folders.world_model, device)
    planner = CEMPlanner(world, *load_cem_prior(folders.baselines), ssim_distance)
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


def _condition_encoder_policy(folders: TrainedFolders, device: str = "cpu", precision: str = "auto"):
    """SWAM's condition encoder trained alone (the run's condition_encoder_only): start and goal encoded as SWAM's
    planner encodes them (its depth estimator and VAE, the ones the latent cache was made with), then regressed."""
    from swam_pipeline.baselines.condition_regressor import ConditionRegressor
    from swam_pipeline.baselines.pretrained import load_baseline
    from swam_pipeline.planner import Planner

    planner = Planner.from_pretrained(folders.checkpoint, device=device, precision=precision)
    regressor = load_baseline(ConditionRegressor, folders.baselines / "condition_encoder_only", device)

    def plan(frame: np.ndarray, goal: np.ndarray) -> np.ndarray:
        conditions, _ = planner.conditions(frame, goal)
        batch = {
            "start_rgb": conditions.start_rgb,
            "goal_rgb": conditions.goal_rgb,
            "start_depth": conditions.start_depth,
            "goal_depth": conditions.goal_depth,
        }
        return regressor.plan(batch)[0]

    return plan
