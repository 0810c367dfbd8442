"""Preparing frames for the VAE and turning segments into the model's training targets."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from swam_pipeline.datasets.actions import HORIZON, normalize_deltas, segment_waypoints, waypoints_to_deltas
from swam_pipeline.frames import EpisodeFrames
from swam_pipeline.vae import encode

MAX_ASPECT = 4.0 / 3.0  # NWM centre-crops wider frames to 4:3 before resizing


def fit_to_size(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Frames [N, H, W, (3)] centre-cropped to at most 4:3 and resized to (height, width)."""
    height, width = frames.shape[1:3]
    crop = min(width, int(round(height * MAX_ASPECT)))
    if crop < width:
        left = (width - crop) // 2
        frames = frames[:, :, left : left + crop]
    if frames.shape[1:3] == tuple(size):
        return np.ascontiguousarray(frames)
    interpolation = cv2.INTER_AREA if frames.shape[1] > size[0] else cv2.INTER_LINEAR
    return np.stack([cv2.resize(f, (size[1], size[0]), interpolation=interpolation) for f in frames])


def encode_frames(vae, frames: np.ndarray, batch_size: int) -> torch.Tensor:
    """Each frame [N, H, W, (3)] encoded alone as a one-frame clip -> [N, C, h, w]."""
    latents = [encode(vae, frames[i : i + batch_size, None])[:, 0] for i in range(0, len(frames), batch_size)]
    return torch.cat(latents)


def segment_actions(frames: EpisodeFrames, start_index: int, spacing: float, horizon: int = HORIZON) -> tuple[np.ndarray, np.ndarray]:
    """(normalised deltas [horizon, 2], goal position [2] in waypoint units, in the start frame)."""
    rows = [frames.index_of(start_index + i) for i in range(horizon + 1)]
    waypoints = segment_waypoints(frames.position[rows], frames.yaw[rows], 0, horizon, spacing)
    return normalize_deltas(waypoints_to_deltas(waypoints)), waypoints[-1]
