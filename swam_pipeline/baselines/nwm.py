"""NWM's two-stage planner (nwm_nomad_xN): N candidate paths from the nomad policy, each rolled out by an
action-conditioned world model of SWAM's backbone and size, ranked by how close the last predicted
frame is to the goal image (NWM: LPIPS; without its weights, 1 - SSIM, and the report says so).

The candidate sets are nested: a query's x16 draw holds the x8 draw as its first 8 candidates, and so
on, so one batch of 16 rollouts scores all four settings (the candidates are independent samples,
so the first N of 16 are a draw of N).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from swam_pipeline.baselines.nomad import NoMaDPolicy
from swam_pipeline.datasets.actions import normalize_deltas, waypoints_to_deltas
from swam_pipeline.metrics import ssim
from swam_pipeline.sampling import denoise, make_sampler
from swam_pipeline.vae import decode, temporal_compression, tensor_to_rgb

CANDIDATE_COUNTS = (2, 4, 8, 16)
METHOD_PREFIX = "nwm_nomad_x"


def ssim_distance(frames: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """1 - SSIM of each uint8 frame [K, H, W, 3] against the goal [H, W, 3]."""
    return np.array([1.0 - ssim(frame, goal, 255.0) for frame in frames])


@dataclass
class NWMResult:
    waypoints: dict[int, np.ndarray]  # candidates N -> the chosen [horizon, 2] path, waypoint units
    seconds: dict[int, float]  # N -> planning time: N candidates sampled and rolled out, ranked
    distances: np.ndarray  # [max N] of every candidate


class NWMPlanner:
    def __init__(self, policy: NoMaDPolicy, world_model, distance: Callable[[np.ndarray, np.ndarray], np.ndarray] = ssim_distance,
                 counts: tuple[int, ...] = CANDIDATE_COUNTS, rollout_batch: int | None = None):
        """world_model: a Planner holding a `swam train --world-model` checkpoint (its model, VAE and sampler).
        rollout_batch: candidates rolled out together; None: all at once, 1: one after another, as the paper times them."""
        if temporal_compression(world_model.vae) != 1:
            raise ValueError("nwm_nomad decodes the last latent frame alone: it needs a VAE without temporal compression")
        self.policy, self.world, self.distance, self.counts = policy, world_model, distance, tuple(sorted(counts))
        self.rollout_batch = rollout_batch

    @torch.no_grad()
    def rollout_last_frames(self, start_latent: torch.Tensor, waypoints: np.ndarray, seed: int) -> np.ndarray:
        """The world model's last predicted frame [K, H, W, 3] uint8 for each candidate path [K, horizon, 2]."""
        actions = torch.from_numpy(normalize_deltas(waypoints_to_deltas(waypoints))).float()
        world = self.world
        scheduler = make_sampler(world.sampler, world.training_scheduler, world.steps)
        generator = torch.Generator().manual_seed(int(seed))
        frames = []
        for chunk in torch.split(actions, self.rollout_batch or len(actions)):
            start = start_latent.expand(len(chunk), -1, -1, -1).to(world.device)
            out = denoise(world.model, scheduler, start, None, None, None, world.latent_frames, chunk.shape[1], generator, given_actions=chunk)
            frames.append(tensor_to_rgb(decode(world.vae, out.rgb[:, -1:]))[:, 0])
        return np.concatenate(frames)

    def plan(self, start_rgb: np.ndarray, goal_rgb: np.ndarray, start_latent: torch.Tensor, goal_image: np.ndarray, seed: int) -> NWMResult:
        """start_rgb, goal_rgb [1, H, W, 3] at the policy's size; start_latent [1, C, h, w]; goal_image at the world model's size."""
        count = self.counts[-1]
        began = time.perf_counter()
        candidates = self.policy.plan(np.repeat(start_rgb, count, axis=0), np.repeat(goal_rgb, count, axis=0), seed=seed)
        distances = self.distance(self.rollout_last_frames(start_latent, candidates, seed), goal_image)
        # With rollout_batch None all candidates go through in one batch and N candidates are charged N times the
        # per-candidate share, less than N rollouts one after another take (as the paper times them: its x2..x16
        # times grow in proportion to N; bench/bench_plan.py measures both).
        per_candidate = (time.perf_counter() - began) / count
        choice = {n: candidates[int(np.argmin(distances[:n]))] for n in self.counts}
        return NWMResult(choice, {n: n * per_candidate for n in self.counts}, distances)
