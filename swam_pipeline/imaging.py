"""Frame geometry shared by decoding raw logs, caching latents and planning: NWM's 4:3 centre crop and resize."""

from __future__ import annotations

import cv2
import numpy as np

ASPECT = 4.0 / 3.0  # NWM and GNM centre-crop frames to 4:3 before resizing


def centre_crop(frames: np.ndarray, aspect: float = ASPECT, wider_only: bool = False) -> np.ndarray:
    """Frames [N, H, W, ...] centre-cropped to width / height = aspect (with wider_only, only frames wider than
    that)."""
    height, width = frames.shape[1:3]
    crop_width = min(width, int(round(height * aspect)))
    crop_height = height if wider_only else min(height, int(round(width / aspect)))
    top, left = (height - crop_height) // 2, (width - crop_width) // 2
    return frames[:, top : top + crop_height, left : left + crop_width]


def fit_to_size(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Frames [N, H, W, (3)] centre-cropped to at most 4:3 and resized to (height, width)."""
    frames = centre_crop(frames, wider_only=True)
    if frames.shape[1:3] == tuple(size):
        return np.ascontiguousarray(frames)
    interpolation = cv2.INTER_AREA if frames.shape[1] > size[0] else cv2.INTER_LINEAR
    return np.stack([cv2.resize(f, (size[1], size[0]), interpolation=interpolation) for f in frames])
