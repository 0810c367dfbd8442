"""Preparing frames for the VAE and turning segments into the model's training targets."""

from __future__ import annotations

import numpy as np
import torch

from swam_pipeline.datasets.actions import (
    HORIZON,
    normalize_deltas,
    rescaled_waypoints,
    segment_waypoints,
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


def rescaled_goal_actions(frames: EpisodeFrames, start_index: int, spacing: float, steps: int) -> np.ndarray:
    """The normalised deltas [HORIZON, 2] of the path from frame `start_index` to the frame `steps` later at HORIZON
    equal steps of time (rescaled_waypoints); KeyError when a frame between is missing or past the episode's end."""
    rows = [frames.index_of(start_index + i) for i in range(steps + 1)]
    waypoints = rescaled_waypoints(frames.position[rows], frames.yaw[rows], spacing, HORIZON)
    return normalize_deltas(waypoints_to_deltas(waypoints))
