"""GNM-like direct policy: start and goal images in, the 8 waypoints out, no world model.

A siamese CNN: the start and goal frames go through one encoder that keeps a coarse spatial map,
and a head compares the two maps (both, their difference, their product) and regresses the
waypoints in waypoint units. It is the model of bench/bench_learnability.py.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn as nn
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin

from swam_pipeline.baselines.data import PlanningSet


def _block(cin: int, cout: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class GNMPolicy(ModelMixin, ConfigMixin):
    @register_to_config
    def __init__(self, in_channels: int = 3, widths: tuple[int, ...] = (24, 48, 64, 64), head_width: int = 96, hidden: int = 256,
                 horizon: int = 8, image_size: tuple[int, int] = (64, 64)):
        super().__init__()
        layers, cin = [], in_channels
        for i, width in enumerate(widths):
            layers.append(_block(cin, width, 5 if i == 0 else 3, 2 if i < len(widths) - 1 else 1))
            cin = width
        self.encoder = nn.Sequential(*layers)
        self.head = nn.Sequential(
            _block(4 * cin, head_width, 1, 1), _block(head_width, head_width, 3, 2), nn.AdaptiveAvgPool2d(4), nn.Flatten(),
            nn.Linear(head_width * 16, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 2 * horizon),
        )

    def forward(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Images [B, 3, H, W] in [-1, 1] -> waypoints [B, horizon, 2] in waypoint units."""
        batch = start.shape[0]
        features = self.encoder(torch.cat([start, goal]))
        s, g = features[:batch], features[batch:]
        return self.head(torch.cat([s, g, g - s, s * g], dim=1)).view(batch, self.config.horizon, 2)

    @staticmethod
    def to_input(rgb: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)

    @torch.no_grad()
    def plan(self, start_rgb: np.ndarray, goal_rgb: np.ndarray) -> np.ndarray:
        """Waypoints [B, horizon, 2] for uint8 frames [B, H, W, 3] already at the configured size."""
        self.eval()
        return self(self.to_input(start_rgb), self.to_input(goal_rgb)).double().numpy()


@dataclass(frozen=True)
class GNMTrainConfig:
    steps: int = 600
    batch_size: int = 64
    learning_rate: float = 2e-3
    seed: int = 0


GNM_PRESETS = {
    "micro": (dict(widths=(8, 16, 16, 16), head_width=16, hidden=32, image_size=(32, 32)), GNMTrainConfig(steps=20, batch_size=8)),
    "tiny": (dict(), GNMTrainConfig()),
}


def train_gnm(model: GNMPolicy, data: PlanningSet, config: GNMTrainConfig, on_step: Callable[[int, float], None] | None = None) -> dict:
    """Adam on the mean squared waypoint error, cosine learning-rate decay; returns the final loss and the time taken."""
    if not len(data):
        raise ValueError("no training segments")
    generator = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, config.learning_rate, total_steps=config.steps, pct_start=0.1)
    targets = torch.from_numpy(data.waypoints).float()
    model.train()
    began, loss_value = time.perf_counter(), float("nan")
    for step in range(config.steps):
        rows = torch.randint(len(data), (config.batch_size,), generator=generator).numpy()
        start = model.to_input(data.frames[data.start_rows[rows]])
        goal = model.to_input(data.frames[data.goal_rows[rows]])
        loss = nn.functional.mse_loss(model(start, goal), targets[rows])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        loss_value = float(loss.detach())
        if on_step is not None:
            on_step(step, loss_value)
    model.eval()
    return {"final_loss": loss_value, "seconds": time.perf_counter() - began, "steps": config.steps, "batch_size": config.batch_size}
