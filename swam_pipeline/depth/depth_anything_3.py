"""Depth Anything 3 (the paper's labeller), through the depth-anything-3 package, from a local folder."""

from __future__ import annotations

import pathlib

import cv2
import numpy as np

from swam_pipeline.depth.base import RELATIVE_DEPTH, DepthBackend, register_backend
from swam_pipeline.errors import MissingResourceError

WEIGHTS_HELP = (
    "a Depth Anything 3 model folder (config.json + model.safetensors), e.g. DA3-SMALL or DA3-BASE (Apache-2.0)"
)


@register_backend
class DepthAnything3(DepthBackend):
    name = "depth-anything-3"
    kind = RELATIVE_DEPTH

    def __init__(self, weights: str | pathlib.Path | None, device: str = "cpu", process_res: int = 504):
        folder = pathlib.Path(weights) if weights else None
        if folder is None or not (folder / "config.json").is_file():
            raise MissingResourceError(
                f"{self.name}: no weights at {folder or '(none given)'}: download {WEIGHTS_HELP} and pass its folder "
                f"with --weights DIR"
            )
        try:
            from depth_anything_3.api import DepthAnything3 as Model
        except ImportError:
            raise MissingResourceError(
                f"{self.name}: the depth-anything-3 package is not installed: `.venv/bin/pip install depth-anything-3`"
            ) from None
        self.model = Model.from_pretrained(str(folder)).to(device).eval()
        self.process_res = process_res

    def predict(self, rgb: np.ndarray, shipped: np.ndarray | None = None) -> np.ndarray:
        prediction = self.model.inference(list(rgb), process_res=self.process_res)
        height, width = rgb.shape[1:3]
        return np.stack(
            [
                cv2.resize(np.asarray(d, np.float32), (width, height), interpolation=cv2.INTER_CUBIC)
                for d in prediction.depth
            ]
        )
