"""Preparing frames for the VAE and turning segments into the model's training targets."""

from __future__ import annotations

import numpy as np
import torch

from swam_pipeline.datasets.actions import (
    HORIZON,
    normalize_deltas,
    segment_waypoints,
    to_local,
    waypoints_to_deltas,
)
from swam_pipeline.frames import EpisodeFrames
from swam_pipeline.vae import encode


def encode_frames(vae, frames: np.ndarray, batch_size: int) -> torch.Tensor:
    """Each frame [N, H, W, (3)] encoded alone as a one-frame clip -> [N, C, h, w]."""
    latents = [encode(vae, frames[i : i + batch_size, None])[:, 0] for i in range(0, len(frames), batch_size)]
    return torch.cat(latents)


def segment_actions(
    frames: EpisodeFrames, start_index: int, spacing: float, horizon: int = HORIZON
) -> tuple[np.ndarray, np.ndarray]:
    """(normalised deltas [horizon, 2], goal position [2] in waypoint units, in the start frame)."""
    rows = [frames.index_of(start_index + i) for i in range(horizon + 1)]
    waypoints = segment_waypoints(frames.position[rows], frames.yaw[rows], 0, horizon, spacing)
    return normalize_deltas(waypoints_to_deltas(waypoints)), waypoints[-1]


def rescaled_goal_actions(
    frames: EpisodeFrames, start_index: int, spacing: float, goal_steps: tuple[int, ...]
) -> dict[int, np.ndarray]:
    """{steps: the normalised deltas [HORIZON, 2] of the path from frame `start_index` to the frame `steps` later at
    HORIZON equal steps of time (rescaled_waypoints)} for each of `goal_steps` whose frames are all there (none
    missing between, none past the episode's end). One pass for all of them: the path is linear between frames in
    the start frame's coordinates as in the world's, so the start frame's path is interpolated once per goal."""
    rows = []
    for offset in range(max(goal_steps, default=0) + 1):
        try:
            rows.append(frames.index_of(start_index + offset))
        except KeyError:
            break
    reach = len(rows) - 1
    usable = [steps for steps in goal_steps if 0 < steps <= reach]
    if not usable:
        return {}
    position = frames.position[rows]
    local = to_local(position, position[0], float(frames.yaw[rows[0]])) / spacing
    times = np.array(usable)[:, None] * np.arange(1, HORIZON + 1) / HORIZON  # [goals, HORIZON]
    lower = np.floor(times).astype(np.int64)
    upper, fraction = np.minimum(lower + 1, reach), (times - lower)[..., None]
    paths = local[lower] * (1.0 - fraction) + local[upper] * fraction
    return {steps: normalize_deltas(waypoints_to_deltas(path)) for steps, path in zip(usable, paths)}
