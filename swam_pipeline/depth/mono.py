"""MonoDepthNet, a small monocular depth network of our own trained on a dataset's true depth, and its fitting:
the estimated depth of the default pipeline, where the paper uses Depth Anything 3 (whose weights cannot be had here).

`MonoDepthNet` sees one RGB frame and predicts metric inverse depth (1/m; 0 for sky and beyond the fog)
with a four-level U-Net of about 0.4M parameters. `swam fit-depth` trains it on the training split's
frames and true depth (L1 on inverse depth, which weighs the near obstacles a planner must see) and
saves a `from_pretrained` folder; `swam depth --backend learned --weights DIR` then labels every frame
with it, training targets and test conditions alike, and the Planner uses it for start and goal
depth. It never reads the dataset's depth at inference.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn as nn
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin

from swam_pipeline.budget import BudgetedSchedule, preset_steps, training_cost
from swam_pipeline.depth.base import inverse_depth, normalize_inverse_depth
from swam_pipeline.errors import InputError
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.optim import take_step

MAX_INVERSE_DEPTH = 10.0  # 1/m: nothing nearer than 10 cm


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.GroupNorm(4, cout), nn.SiLU())


class MonoDepthNet(ModelMixin, ConfigMixin):
    @register_to_config
    def __init__(self, widths: tuple[int, ...] = (16, 32, 64, 96), image_size: tuple[int, int] = (64, 64)):
        super().__init__()
        self.down = nn.ModuleList()
        cin = 3
        for i, width in enumerate(widths):
            self.down.append(nn.Sequential(_conv(cin, width, 2), _conv(width, width)))
            cin = width
        self.up = nn.ModuleList()
        for width in reversed(widths[:-1]):
            self.up.append(nn.Sequential(_conv(cin + width, width), _conv(width, width)))
            cin = width
        self.out = nn.Conv2d(cin, 1, 1)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        """RGB [B, 3, H, W] in [-1, 1] -> metric inverse depth [B, H, W] in [0, MAX_INVERSE_DEPTH]."""
        skips, h = [], rgb
        for block in self.down:
            h = block(h)
            skips.append(h)
        for block, skip in zip(self.up, reversed(skips[:-1])):
            h = block(
                torch.cat(
                    [nn.functional.interpolate(h, size=skip.shape[-2:], mode="bilinear", align_corners=False), skip],
                    dim=1,
                )
            )
        # The first level already halves the resolution (the cost is in the full-size convolutions); upsampled back.
        h = nn.functional.interpolate(self.out(h), size=rgb.shape[-2:], mode="bilinear", align_corners=False)
        return MAX_INVERSE_DEPTH * torch.sigmoid(h[:, 0] - 3.0)

    @staticmethod
    def to_input(rgb: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)

    @torch.no_grad()
    def predict_inverse_depth(self, rgb: np.ndarray, batch_size: int = 64) -> np.ndarray:
        """Metric inverse depth [N, H, W] for uint8 frames [N, H, W, 3] of any size (resized to the network's and
        back)."""
        self.eval()
        device = next(self.parameters()).device
        size = tuple(self.config.image_size)
        out = []
        for i in range(0, len(rgb), batch_size):
            chunk = rgb[i : i + batch_size]
            predicted = self(self.to_input(fit_to_size(chunk, size)).to(device))
            if predicted.shape[-2:] != chunk.shape[1:3]:
                predicted = nn.functional.interpolate(
                    predicted[:, None], size=chunk.shape[1:3], mode="bilinear", align_corners=False
                )[:, 0]
            out.append(predicted.float().cpu().numpy())
        return np.concatenate(out)


@dataclass(frozen=True)
class DepthFitConfig:
    widths: tuple[int, ...] = (16, 32, 64, 96)
    image_size: tuple[int, int] = (64, 64)
    budget_s: float = 0.0  # wall-clock seconds (swam_pipeline.budget); 0: `steps` steps
    steps: int = 2000
    batch_size: int = 32
    learning_rate: float = 2e-3
    warmup_steps: int = 30
    val_every: int = 100
    val_frames: int = 512  # val frames the weights are chosen on
    seed: int = 0


DEPTH_FIT_PRESETS = {
    "micro": DepthFitConfig(
        widths=(8, 16), image_size=(32, 32), budget_s=0.0, steps=10, batch_size=8, warmup_steps=2, val_every=5
    ),
    "tiny": DepthFitConfig(steps=preset_steps("tiny", "depth", 2000)),
}


@dataclass
class DepthAccuracy:
    """The field's usual terms on metric depth (pixels with a finite true depth), and the error on what the model
    sees."""

    abs_rel: float  # mean |d_hat - d| / d
    delta1: float  # share of pixels with max(d_hat / d, d / d_hat) < 1.25
    normalized_mae: float  # mean |n_hat - n| of the normalised inverse depth in [-1, 1]
    frames: int

    def as_dict(self) -> dict:
        return {
            "abs_rel": round(self.abs_rel, 4),
            "delta1": round(self.delta1, 4),
            "normalized_inverse_depth_mae": round(self.normalized_mae, 4),
            "frames": self.frames,
        }


def _accuracy_terms(predicted_inverse: np.ndarray, true_depth: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per pixel: |d_hat - d| / d and whether max(d_hat / d, d / d_hat) < 1.25 (pixels with a finite true depth),
    and |n_hat - n| (every pixel)."""
    valid = np.isfinite(true_depth) & (true_depth > 0)
    truth = true_depth[valid]
    estimate = 1.0 / np.maximum(predicted_inverse[valid], 1.0 / 1000.0)
    ratio = np.maximum(estimate / truth, truth / estimate)
    normalized_error = np.abs(
        normalize_inverse_depth(predicted_inverse) - normalize_inverse_depth(inverse_depth(true_depth))
    )
    return np.abs(estimate - truth) / truth, ratio < 1.25, normalized_error


def depth_accuracy(predicted_inverse: np.ndarray, true_depth: np.ndarray) -> DepthAccuracy:
    """Accuracy of predicted metric inverse depth [N, H, W] against true metric depth [N, H, W] (inf: no return)."""
    relative, within, normalized_error = _accuracy_terms(predicted_inverse, true_depth)
    if not len(relative):
        raise ValueError("no pixel has a finite true depth")
    return DepthAccuracy(
        float(np.mean(relative)), float(np.mean(within)), float(normalized_error.mean()), len(true_depth)
    )


class DepthAccuracySum:
    """depth_accuracy over frames given a few at a time (an episode's): sums, not the frames, are kept."""

    def __init__(self):
        self.relative = self.within = self.normalized_error = 0.0
        self.valid = self.pixels = self.frames = 0

    def add(self, predicted_inverse: np.ndarray, true_depth: np.ndarray) -> None:
        relative, within, normalized_error = _accuracy_terms(predicted_inverse, true_depth)
        self.relative += float(relative.sum(dtype=np.float64))
        self.within += float(within.sum(dtype=np.float64))
        self.normalized_error += float(normalized_error.sum(dtype=np.float64))
        self.valid, self.pixels, self.frames = (
            self.valid + len(relative),
            self.pixels + normalized_error.size,
            self.frames + len(true_depth),
        )

    def result(self) -> DepthAccuracy:
        if not self.valid:
            raise ValueError("no pixel has a finite true depth")
        return DepthAccuracy(
            self.relative / self.valid, self.within / self.valid, self.normalized_error / self.pixels, self.frames
        )


def fit_depth(
    config: DepthFitConfig,
    rgb: np.ndarray,
    depth: np.ndarray,
    val_rgb: np.ndarray,
    val_depth: np.ndarray,
    on_step: Callable[[int, float], None] | None = None,
) -> tuple[MonoDepthNet, dict]:
    """Train a MonoDepthNet on frames [N, H, W, 3] uint8 and their true metric depth [N, H, W]; the weights with the
    best val accuracy (AbsRel) are kept. Returns the model and what the fit cost and reached on val."""
    if not len(rgb) or not len(val_rgb):
        raise InputError(
            "fit-depth", f"needs training and val frames with true depth ({len(rgb)} and {len(val_rgb)} found)"
        )
    torch.manual_seed(config.seed)
    model = MonoDepthNet(widths=config.widths, image_size=config.image_size)
    size = tuple(config.image_size)
    inputs = model.to_input(fit_to_size(rgb, size))
    targets = torch.from_numpy(np.clip(inverse_depth(fit_to_size(depth, size)), 0.0, MAX_INVERSE_DEPTH))
    val_small_rgb, val_small_depth = fit_to_size(val_rgb, size), fit_to_size(val_depth, size)
    # Choosing the weights on a spread subset keeps the evaluations cheap; the report's val figure uses every frame.
    pick = np.unique(
        np.linspace(0, len(val_small_rgb) - 1, min(len(val_small_rgb), config.val_frames)).round().astype(int)
    )
    generator = torch.Generator().manual_seed(config.seed)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=1e-4)
    schedule = BudgetedSchedule(config.steps, config.budget_s, config.warmup_steps, config.learning_rate, 0.01)
    best, best_state, step, loss_value = None, None, 0, float("nan")
    began = time.perf_counter()
    model.train()
    while step < schedule.total:
        step_began = time.perf_counter()
        schedule.set_learning_rate(optimizer, step)
        rows = torch.randint(len(inputs), (config.batch_size,), generator=generator)
        batch = inputs[rows]
        flip = torch.rand(len(rows), generator=generator) < 0.5  # a mirrored view is as likely a scene
        batch, target = (
            torch.where(flip[:, None, None, None], batch.flip(-1), batch),
            torch.where(flip[:, None, None], targets[rows].flip(-1), targets[rows]),
        )
        loss = nn.functional.l1_loss(model(batch), target)
        loss_value = take_step(optimizer, loss, step, "l1")
        if on_step is not None:
            on_step(step, loss_value)
        schedule.record(step, time.perf_counter() - step_began)
        step += 1
        if step % config.val_every == 0 or step == schedule.total:
            accuracy = depth_accuracy(model.predict_inverse_depth(val_small_rgb[pick]), val_small_depth[pick])
            model.train()
            if best is None or accuracy.abs_rel < best.abs_rel:
                best, best_state = accuracy, copy.deepcopy(model.state_dict())
    model.load_state_dict(best_state)
    model.eval()
    best = depth_accuracy(model.predict_inverse_depth(val_small_rgb), val_small_depth)
    return model, {
        **training_cost(step, config.batch_size, time.perf_counter() - began, config.budget_s),
        "final_loss": loss_value,
        "val": best.as_dict(),
        "parameters": sum(p.numel() for p in model.parameters()),
    }
