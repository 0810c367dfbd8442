"""NWM's planners over an action-conditioned world model of SWAM's backbone and size (`swam train --world-model`).

- nwm_nomad_xN, the SWAM paper's NWM+NoMaD: N candidate paths from the nomad policy, each rolled out by
  the world model, ranked by how close the last predicted frame is to the goal image (NWM: LPIPS; without
  its weights, 1 - SSIM, and the report says so). The candidate sets are nested: a query's x16 draw holds
  the x8 draw as its first 8 candidates, and so on, so one set of 16 rollouts scores all four settings
  (the candidates are independent samples, so the first N of 16 are a draw of N).
- nwm_cem, NWM's own planner (its planning_eval.py): the cross-entropy method over straight-line paths,
  one normalised delta repeated over the horizon, drawn around a prior fitted on the training paths;
  each iteration rolls every sample out, keeps the top k by the same image distance and refits the
  mean and std to them; the plan is the final mean, as NWM's is. NWM draws 120 samples and keeps 5 in
  one iteration at 250 diffusion steps on a GPU; here CEM_SETTINGS, scaled to what 2 cores afford.

Every planner times itself in parts (time_breakdown): encoding the start frame for the world model,
sampling candidates, the rollouts with the decoding of their last frames, and ranking.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from swam_pipeline.baselines.nomad import NoMaDPolicy
from swam_pipeline.datasets.actions import (
    HORIZON,
    deltas_to_waypoints,
    normalize_deltas,
    unnormalize_deltas,
    waypoints_to_deltas,
)
from swam_pipeline.metrics import ate, ssim
from swam_pipeline.sampling import denoise, make_sampler
from swam_pipeline.vae import decode, temporal_compression, tensor_to_rgb

CANDIDATE_COUNTS = (2, 4, 8, 16)
# NoMaD's temperatures for the candidates the val queries choose among (at 0 the candidates would coincide), and how
# many val queries choose.
CANDIDATE_TEMPERATURES = (0.25, 0.5, 1.0)
CANDIDATE_CHOICE_QUERIES = 30
METHOD_PREFIX = "nwm_nomad_x"
CEM_METHOD = "nwm_cem"
# A choice rule that changed keeps the previous rule's row beside the new one, so the tables show what the change
# moved: until 2026-12-23 the candidates were sampled at temperature 1.0, not chosen on val. Planned with one sampling
# seed (it is a record, not a method) whenever the temperature used is another.
PREVIOUS_CANDIDATE_TEMPERATURE = 1.0
PREVIOUS_RULE_METHOD = f"{METHOD_PREFIX}16_previous_rule"
# Previous-rule row -> (the row it stands beside, the rule it was planned by).
PREVIOUS_RULES = {
    PREVIOUS_RULE_METHOD: (
        f"{METHOD_PREFIX}16",
        f"candidates at temperature {PREVIOUS_CANDIDATE_TEMPERATURE:.1f}, the rule before it was chosen on val "
        "(2026-12-23); one sampling seed",
    )
}


@dataclass(frozen=True)
class CEMSettings:
    samples: int = 16  # per iteration (NWM: 120)
    top_k: int = 4  # kept to refit the distribution (NWM: 5)
    iterations: int = 2  # (NWM: 1)
    prior_scale: float = 1.0  # the prior's std is the training paths' std times this (NWM: var_scale per dataset)


CEM_SETTINGS = CEMSettings()


def ssim_distance(frames: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """1 - SSIM of each uint8 frame [K, H, W, 3] against the goal [H, W, 3]."""
    return np.array([1.0 - ssim(frame, goal, 255.0) for frame in frames])


@dataclass
class Rollouts:
    last_frames: np.ndarray | torch.Tensor  # [K, H, W, 3] uint8 (the released CDiT: [K, 3, H, W] in [-1, 1])
    latents: torch.Tensor  # [K, F, C, h, w] the predicted frames' latents
    seconds: float  # denoising and decoding the last frames of all K


@dataclass
class NWMResult:
    waypoints: dict[int, np.ndarray]  # candidates N -> the chosen [horizon, 2] path, waypoint units
    latents: dict[int, torch.Tensor]  # N -> the world model's predicted latents [F, C, h, w] of the chosen path
    time_breakdown: dict[int, dict[str, float]]  # N -> seconds of each part for N candidates
    distances: np.ndarray  # [max N] of every candidate
    seconds_per_rollout: float = 0.0  # this query's rollout time per candidate (batched unless rollout_batch is 1)


class WorldModelRollouts:
    """Rolls candidate action sequences out with a world-model Planner (its model, VAE and sampler)."""

    def __init__(self, world_model, rollout_batch: int | None = None):
        if temporal_compression(world_model.vae) != 1:
            raise ValueError(
                "the NWM planners decode the last latent frame alone: they need a VAE without temporal compression"
            )
        self.world, self.rollout_batch = world_model, rollout_batch

    def encode(self, start_image: np.ndarray) -> torch.Tensor:
        """The start frame [H, W, 3] uint8 -> its latent [1, C, h, w], as the world model conditions on it."""
        return self.world.encode_observation(start_image, None)[0]

    @torch.no_grad()
    def __call__(self, start_latent: torch.Tensor, actions: torch.Tensor, seed: int) -> Rollouts:
        """Roll out normalised action sequences [K, horizon, 2] from the start latent [1, C, h, w]."""
        began = time.perf_counter()
        world = self.world
        scheduler = make_sampler(world.sampler, world.training_scheduler, world.steps, world.timestep_spacing)
        generator = torch.Generator().manual_seed(int(seed))
        frames, latents = [], []
        for chunk in torch.split(actions.float(), self.rollout_batch or len(actions)):
            start = start_latent.expand(len(chunk), -1, -1, -1).to(world.device)
            out = denoise(
                world.model,
                scheduler,
                start,
                None,
                None,
                None,
                world.latent_frames,
                chunk.shape[1],
                generator,
                given_actions=chunk,
            )
            frames.append(tensor_to_rgb(decode(world.vae, out.rgb[:, -1:]))[:, 0])
            latents.append(out.rgb.cpu())
        return Rollouts(np.concatenate(frames), torch.cat(latents), time.perf_counter() - began)


def _actions(waypoints: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(normalize_deltas(waypoints_to_deltas(waypoints))).float()


class NWMPlanner:
    """nwm_nomad_xN: nomad's candidates ranked by their rollouts' last frames."""

    def __init__(
        self,
        policy: NoMaDPolicy,
        world_model,
        distance: Callable[[np.ndarray, np.ndarray], np.ndarray] = ssim_distance,
        counts: tuple[int, ...] = CANDIDATE_COUNTS,
        rollout_batch: int | None = None,
        temperature: float = 1.0,
        rollouts=None,
    ):
        """world_model: a Planner holding a `swam train --world-model` checkpoint. rollout_batch: candidates rolled
        out together; None: all at once, 1: one after another, as the paper times them. temperature: nomad's, for
        the candidates. rollouts: another world model's (encode(start_image), (start, deltas, seed) -> Rollouts) in
        place of world_model's, as the released CDiT's (official.world.ReleasedRollouts)."""
        self.rollouts = rollouts if rollouts is not None else WorldModelRollouts(world_model, rollout_batch)
        self.policy, self.distance, self.counts, self.temperature = (
            policy,
            distance,
            tuple(sorted(counts)),
            temperature,
        )

    def plan(
        self, start_rgb: np.ndarray, goal_rgb: np.ndarray, start_image: np.ndarray, goal_image: np.ndarray, seed: int
    ) -> NWMResult:
        """start_rgb, goal_rgb [1, H, W, 3] at the policy's size; start_image and goal_image [H, W, 3] at the world
        model's."""
        count = self.counts[-1]
        began = time.perf_counter()
        candidates = self.policy.plan(
            np.repeat(start_rgb, count, axis=0),
            np.repeat(goal_rgb, count, axis=0),
            seed=seed,
            temperature=self.temperature,
        )
        sampled = time.perf_counter()
        start_latent = self.rollouts.encode(start_image)
        encoded = time.perf_counter()
        rolled = self.rollouts(start_latent, _actions(candidates), seed)
        ranked_at = time.perf_counter()
        distances = self.distance(rolled.last_frames, goal_image)
        rank_seconds = time.perf_counter() - ranked_at
        per_rollout = rolled.seconds / count
        choice = {n: int(np.argmin(distances[:n])) for n in self.counts}
        breakdown = {
            n: {
                "sample": sampled - began,
                "encode": encoded - sampled,
                "rollouts": n * per_rollout,
                "rank": rank_seconds * n / count,
            }
            for n in self.counts
        }
        return NWMResult(
            {n: candidates[i] for n, i in choice.items()},
            {n: rolled.latents[i] for n, i in choice.items()},
            breakdown,
            distances,
            per_rollout,
        )


def choose_candidate_temperature(
    planner: NWMPlanner,
    inputs: Callable[[int], tuple],
    truths: np.ndarray,
    queries: int = CANDIDATE_CHOICE_QUERIES,
    temperatures: tuple[float, ...] = CANDIDATE_TEMPERATURES,
) -> tuple[float, dict[float, float]]:
    """NWM+NoMaD's candidate temperature, set on `planner`: the lowest mean ATE of its plans with the most candidates
    on the first `queries` val queries (inputs(row): NWMPlanner.plan's four images; truths [Q, horizon, 2]), sampling
    seed 0; and the ATE of each temperature."""
    rows, most = range(min(queries, len(truths))), planner.counts[-1]
    scores = {}
    for temperature in temperatures:
        planner.temperature = temperature
        scores[temperature] = float(
            np.mean([ate(planner.plan(*inputs(row), 0).waypoints[most], truths[row]) for row in rows])
        )
    planner.temperature = min(scores, key=scores.get)
    return planner.temperature, scores


def straight_line_prior(training_waypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the training paths' mean normalised delta: the prior NWM's CEM draws its straight lines from."""
    mean_deltas = normalize_deltas(waypoints_to_deltas(np.asarray(training_waypoints, np.float64))).mean(axis=1)
    return mean_deltas.mean(axis=0), np.maximum(mean_deltas.std(axis=0), 1e-3)


@dataclass
class CEMResult:
    waypoints: np.ndarray  # [horizon, 2] the final mean path, waypoint units
    latents: torch.Tensor  # [F, C, h, w] the best-ranked rollout of the last iteration
    time_breakdown: dict[str, float] = field(default_factory=dict)
    rollouts: int = 0


class CEMPlanner:
    """nwm_cem: NWM's cross-entropy method over straight-line paths."""

    def __init__(
        self,
        world_model,
        prior_mean: np.ndarray,
        prior_std: np.ndarray,
        distance: Callable[[np.ndarray, np.ndarray], np.ndarray] = ssim_distance,
        settings: CEMSettings = CEM_SETTINGS,
        rollout_batch: int | None = None,
        horizon: int = HORIZON,
    ):
        self.rollouts = WorldModelRollouts(world_model, rollout_batch)
        self.prior_mean, self.prior_std = (
            np.asarray(prior_mean, np.float64),
            np.asarray(prior_std, np.float64) * settings.prior_scale,
        )
        self.distance, self.settings, self.horizon = distance, settings, horizon

    def lines(self, deltas: np.ndarray) -> np.ndarray:
        """Normalised deltas [K, 2] -> straight paths [K, horizon, 2] of waypoints in waypoint units."""
        repeated = np.repeat(np.clip(deltas, -1.0, 1.0)[:, None], self.horizon, axis=1)
        return deltas_to_waypoints(unnormalize_deltas(repeated))

    def plan(self, start_image: np.ndarray, goal_image: np.ndarray, seed: int) -> CEMResult:
        settings = self.settings
        rng = np.random.default_rng(seed)
        began = time.perf_counter()
        start_latent = self.rollouts.encode(start_image)
        parts = {"encode": time.perf_counter() - began, "sample": 0.0, "rollouts": 0.0, "rank": 0.0}
        mean, std, best_latent = self.prior_mean.copy(), self.prior_std.copy(), None
        for iteration in range(settings.iterations):
            drawn = time.perf_counter()
            deltas = mean + std * rng.standard_normal((settings.samples, len(mean)))
            paths = self.lines(deltas)
            parts["sample"] += time.perf_counter() - drawn
            rolled = self.rollouts(start_latent, _actions(paths), int(seed) * 1000 + iteration)
            parts["rollouts"] += rolled.seconds
            ranked = time.perf_counter()
            order = np.argsort(self.distance(rolled.last_frames, goal_image))
            top = np.clip(deltas[order[: settings.top_k]], -1.0, 1.0)
            mean, std = top.mean(axis=0), np.maximum(top.std(axis=0), 1e-3)
            best_latent = rolled.latents[order[0]]
            parts["rank"] += time.perf_counter() - ranked
        return CEMResult(self.lines(mean[None])[0], best_latent, parts, settings.samples * settings.iterations)
