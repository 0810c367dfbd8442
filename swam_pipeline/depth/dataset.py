"""The depth the dataset ships (the synthetic world's true metric depth)."""

from __future__ import annotations

import numpy as np

from swam_pipeline.depth.base import METRIC_DEPTH, DepthBackend, register_backend
from swam_pipeline.errors import MissingResourceError


NO_SHIPPED_DEPTH = (
    "the dataset ships no depth (no /camera/depth channel in the decoded file): "
    "choose a model backend, --backend depth-anything-3 or depth-anything-v2, with --weights DIR"
)


@register_backend
class DatasetDepth(DepthBackend):
    name = "dataset"
    kind = METRIC_DEPTH
    uses_shipped_depth = True

    def __init__(self, weights=None, device: str = "cpu"):
        pass

    def predict(self, rgb: np.ndarray, shipped: np.ndarray | None = None) -> np.ndarray:
        if shipped is None:
            raise MissingResourceError(NO_SHIPPED_DEPTH)
        return np.asarray(shipped, dtype=np.float32)
