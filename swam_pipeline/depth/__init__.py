"""Pseudo-depth labelling: backends that estimate depth, and the normalisation the model sees."""

from __future__ import annotations

import numpy as np
import cv2

from swam_pipeline.depth import dataset, depth_anything_3, depth_anything_v2, learned  # noqa: F401  (they register themselves)
from swam_pipeline.depth.base import (
    BACKENDS,
    NORMALIZATION,
    DepthBackend,
    inverse_depth,
    normalize_inverse_depth,
    to_model_depth,
)
from swam_pipeline.errors import InputError


def load_backend(name: str, weights=None, device: str = "cpu") -> DepthBackend:
    if name not in BACKENDS:
        raise InputError(f"--backend {name}", f"unknown depth backend; choose one of {', '.join(sorted(BACKENDS))}")
    return BACKENDS[name](weights, device=device)


# OpenCV's inferno colour map as an RGB table [256, 3]: indexing it is what applyColorMap and the BGR-to-RGB
# conversion compute, in a fifth of their time (a tenth of the depth stage's went to them).
INFERNO_RGB = np.ascontiguousarray(
    cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_INFERNO)[:, 0, ::-1]
)


def colorize(normalized: np.ndarray) -> np.ndarray:
    """Normalised inverse depth [H, W] in [-1, 1] -> an RGB preview (near: bright)."""
    return INFERNO_RGB[np.clip((normalized + 1.0) * 127.5, 0, 255).astype(np.uint8)]


__all__ = [
    "BACKENDS",
    "NORMALIZATION",
    "DepthBackend",
    "load_backend",
    "colorize",
    "inverse_depth",
    "normalize_inverse_depth",
    "to_model_depth",
]
