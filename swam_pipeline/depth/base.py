"""Depth backends and the one normalisation every backend's output goes through.

Backends disagree on what they return: the dataset ships metric depth, Depth Anything V2 returns
relative inverse depth (affine-invariant disparity), Depth Anything 3 relative depth. The model
sees one representation whatever the backend: per-frame normalised inverse depth,

    inv = 1 / depth   (0 where nothing was hit), or the backend's disparity as it is
    u = clip((inv - p2) / (p98 - p2), 0, 1)      p2, p98: the frame's 2nd / 98th percentiles
    d = 2 * sqrt(u) - 1

so near surfaces are +1 and the far field and sky -1, on the same [-1, 1] scale as RGB pixels for
the VAE. Percentiles rather than min/max keep a few outlier pixels from setting the scale. The
square root matters: with a camera 0.5 m above the ground, the ground at the bottom of the image
is ~10x nearer than obstacles a few metres ahead, and plain inverse depth squeezes everything
the planner must see into the bottom tenth of the range.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

METRIC_DEPTH = "metric_depth"
RELATIVE_DEPTH = "relative_depth"
RELATIVE_INVERSE_DEPTH = "relative_inverse_depth"
LOW_PERCENTILE, HIGH_PERCENTILE = 2.0, 98.0
# Stated in each depth file and its fingerprint, so files made with another normalisation are redone.
NORMALIZATION = "sqrt of per-frame inverse depth scaled by its 2nd-98th percentiles, to [-1, 1]"


def inverse_depth(depth: np.ndarray) -> np.ndarray:
    """1 / depth with 0 for no return (inf) and for non-positive or non-finite values."""
    depth = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    inverse = np.zeros_like(depth)
    np.divide(1.0, depth, out=inverse, where=valid)
    return inverse


def normalize_inverse_depth(inverse: np.ndarray) -> np.ndarray:
    """Per-frame [N, H, W] (or [H, W]) inverse depth -> [-1, 1] (see the module docstring)."""
    inverse = np.asarray(inverse, dtype=np.float32)
    frames = inverse.reshape(-1, *inverse.shape[-2:])
    low, high = np.percentile(frames.reshape(len(frames), -1), [LOW_PERCENTILE, HIGH_PERCENTILE], axis=1)
    scale = np.maximum(high - low, 1e-6)[:, None, None]
    unit = np.clip((frames - low[:, None, None]) / scale, 0.0, 1.0)
    return (2.0 * np.sqrt(unit) - 1.0).astype(np.float32).reshape(inverse.shape)


def to_model_depth(output: np.ndarray, kind: str) -> np.ndarray:
    """A backend's raw output of the given kind -> the normalised inverse depth the model sees."""
    if kind in (METRIC_DEPTH, RELATIVE_DEPTH):
        return normalize_inverse_depth(inverse_depth(output))
    if kind == RELATIVE_INVERSE_DEPTH:
        return normalize_inverse_depth(np.nan_to_num(output, nan=0.0, posinf=0.0, neginf=0.0))
    raise ValueError(f"unknown depth kind {kind!r}")


class DepthBackend:
    """Estimates depth for a batch of frames. Subclasses set `name` and `kind` and implement `predict`."""

    name: str = ""
    kind: str = ""
    # True when the backend reads the depth the dataset ships instead of looking at the images.
    uses_shipped_depth: bool = False

    def predict(self, rgb: np.ndarray, shipped: np.ndarray | None = None) -> np.ndarray:
        """Raw output [N, H, W] float32 for RGB uint8 [N, H, W, 3], at the frames' own size."""
        raise NotImplementedError

    def estimate(self, rgb: np.ndarray, shipped: np.ndarray | None = None) -> np.ndarray:
        """Normalised inverse depth [N, H, W] in [-1, 1]."""
        return to_model_depth(self.predict(rgb, shipped), self.kind)


BACKENDS: dict[str, Callable[..., DepthBackend]] = {}


def register_backend(cls: type[DepthBackend]) -> type[DepthBackend]:
    BACKENDS[cls.name] = cls
    return cls
