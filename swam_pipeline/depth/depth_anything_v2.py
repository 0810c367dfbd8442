"""Depth Anything V2 through Hugging Face transformers, loaded from a local folder."""

from __future__ import annotations

import pathlib

import numpy as np

from swam_pipeline.depth.base import RELATIVE_INVERSE_DEPTH, DepthBackend, register_backend
from swam_pipeline.errors import MissingResourceError

WEIGHTS_HELP = (
    "Depth Anything V2 in Hugging Face transformers layout (config.json, model.safetensors, "
    "preprocessor_config.json), "
    "e.g. the files of depth-anything/Depth-Anything-V2-Small-hf (Apache-2.0)"
)


@register_backend
class DepthAnythingV2(DepthBackend):
    name = "depth-anything-v2"
    kind = RELATIVE_INVERSE_DEPTH

    def __init__(self, weights: str | pathlib.Path | None, device: str = "cpu"):
        folder = pathlib.Path(weights) if weights else None
        if folder is None or not (folder / "config.json").is_file():
            raise MissingResourceError(
                f"{self.name}: no weights at {folder or '(none given)'}: download {WEIGHTS_HELP} and pass its folder "
                f"with --weights DIR"
            )
        from transformers import AutoImageProcessor, DepthAnythingForDepthEstimation

        self.processor = AutoImageProcessor.from_pretrained(folder)
        self.model = DepthAnythingForDepthEstimation.from_pretrained(folder).to(device).eval()
        self.device = device

    def predict(self, rgb: np.ndarray, shipped: np.ndarray | None = None) -> np.ndarray:
        import torch  # here, not at import: listing the backends must not load torch

        inputs = self.processor(images=list(rgb), return_tensors="pt").to(self.device)
        with torch.no_grad():
            predicted = self.model(**inputs).predicted_depth  # [N, h, w] at the processor's resolution
            resized = torch.nn.functional.interpolate(
                predicted[:, None], size=rgb.shape[1:3], mode="bicubic", align_corners=False
            )
        return resized[:, 0].float().cpu().numpy()
