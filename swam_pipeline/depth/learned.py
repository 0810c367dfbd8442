"""The `learned` depth backend: a MonoDepthNet of `swam fit-depth`, which sees the RGB frame only."""

from __future__ import annotations

import pathlib

import numpy as np

from swam_pipeline.depth.base import RELATIVE_INVERSE_DEPTH, DepthBackend, register_backend
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.stamps import check_stamped


@register_backend
class LearnedDepth(DepthBackend):
    name = "learned"
    kind = (
        RELATIVE_INVERSE_DEPTH  # metric inverse depth; the normalisation is affine-invariant, as for Depth Anything V2
    )

    def __init__(self, weights: str | pathlib.Path | None, device: str = "cpu"):
        folder = pathlib.Path(weights) if weights else None
        if folder is None or not (folder / "config.json").is_file():
            raise MissingResourceError(
                f"learned depth: no model at {folder or '(none given)'}: train one with `swam fit-depth --run-dir "
                f"RUN` "
                "(it writes RUN/depth_model) and pass that folder with --weights"
            )
        from swam_pipeline.depth.mono import MonoDepthNet  # here: listing the backends must not load torch

        try:
            check_stamped(folder)
            self.model = MonoDepthNet.from_pretrained(folder).to(device).eval()
        except (OSError, ValueError, RuntimeError) as error:
            raise InputError(
                folder, f"not a MonoDepthNet folder ({type(error).__name__}: {str(error).splitlines()[0][:200]})"
            ) from None

    def predict(self, rgb: np.ndarray, shipped: np.ndarray | None = None) -> np.ndarray:
        return self.model.predict_inverse_depth(rgb)
