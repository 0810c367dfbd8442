"""GNM-like direct policy: start and goal images in, the 8 waypoints out, no world model.

A siamese CNN: the start and goal frames go through one encoder that keeps a coarse spatial map,
and a head compares the two maps (both, their difference, their product) and regresses the
waypoints in waypoint units. It is the model of bench/bench_learnability.py. With fusion="early" the
two frames enter the encoder stacked as one image of twice the channels, as GNM's goal encoder takes
them, so they are compared from the first convolution on, at full resolution; with
fusion="correlation" the siamese maps are compared as well by a cost volume (each start feature's
dot product with the goal's at every displacement up to CORRELATION_RADIUS cells, as FlowNet's
correlation layer), which tells the head where each part of the start view went.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import torch.nn as nn
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.training import BaselineTrainConfig, fit
from swam_pipeline.budget import preset_steps
from swam_pipeline.metrics import mean_ate
from swam_pipeline.datasets.actions import GOAL_STEPS


FUSIONS = ("late", "early", "correlation")
CORRELATION_RADIUS = 3
_DISPLACEMENTS = (2 * CORRELATION_RADIUS + 1) ** 2


def correlation(start: torch.Tensor, goal: torch.Tensor, radius: int = CORRELATION_RADIUS) -> torch.Tensor:
    """[B, C, H, W] maps -> [B, (2r + 1)^2, H, W]: the mean over channels of start(x) * goal(x + d) for every
    displacement d in [-r, r]^2 (zero beyond the map's edge)."""
    height, width = start.shape[-2:]
    padded = nn.functional.pad(goal, (radius, radius, radius, radius))
    return torch.stack(
        [
            (start * padded[..., dy : dy + height, dx : dx + width]).mean(dim=1)
            for dy in range(2 * radius + 1)
            for dx in range(2 * radius + 1)
        ],
        dim=1,
    )


def _block(cin: int, cout: int, kernel: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, kernel // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class GNMPolicy(ModelMixin, ConfigMixin):
    r"""
    GNM's siamese regressor (Shah et al. 2023, reduced): a CNN encodes start and goal images alike, their features are
    compared as [s, g, g - s, s * g] and a head regresses the waypoints.

    Parameters:
        in_channels (`int`, defaults to 3): image channels. widths (`tuple[int, ...]`): channels of the encoder's
        convolution blocks (all but the last halve the resolution). head_width (`int`, defaults to 96): channels of the
        comparison head. hidden (`int`, defaults to 256): width of the head's last hidden layer (NoMaD's context
        vector). horizon (`int`, defaults to 8): waypoints per plan. image_size (`tuple[int, int]`): (height, width)
        the frames are fitted to. fusion (`str`, defaults to "late"): "late" encodes each frame alone and compares
        the maps; "early" encodes the two frames stacked channel-wise; "correlation" compares the late maps by a cost
        volume too.
    """

    @register_to_config
    def __init__(
        self,
        in_channels: int = 3,
        widths: tuple[int, ...] = (24, 48, 64, 64),
        head_width: int = 96,
        hidden: int = 256,
        horizon: int = 8,
        image_size: tuple[int, int] = (64, 64),
        fusion: str = "late",
    ):
        super().__init__()
        if fusion not in FUSIONS:
            raise ValueError(f"fusion {fusion!r}: expected one of {', '.join(FUSIONS)}")
        layers, cin = [], in_channels * (2 if fusion == "early" else 1)
        for i, width in enumerate(widths):
            layers.append(_block(cin, width, 5 if i == 0 else 3, 2 if i < len(widths) - 1 else 1))
            cin = width
        self.encoder = nn.Sequential(*layers)
        # early: the one map; late: [s, g, g - s, s * g]; correlation: those and the cost volume
        compared = cin if fusion == "early" else 4 * cin + (_DISPLACEMENTS if fusion == "correlation" else 0)
        self.head = nn.Sequential(
            _block(compared, head_width, 1, 1),
            _block(head_width, head_width, 3, 2),
            nn.AdaptiveAvgPool2d(4),
            nn.Flatten(),
            nn.Linear(head_width * 16, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, 2 * horizon),
        )

    def forward(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Images [B, 3, H, W] in [-1, 1] -> waypoints [B, horizon, 2] in waypoint units."""
        batch = start.shape[0]
        if self.config.fusion == "early":
            return self.head(self.encoder(torch.cat([start, goal], dim=1))).view(batch, self.config.horizon, 2)
        features = self.encoder(torch.cat([start, goal]))
        s, g = features[:batch], features[batch:]
        compared = [s, g, g - s, s * g] + ([correlation(s, g)] if self.config.fusion == "correlation" else [])
        return self.head(torch.cat(compared, dim=1)).view(batch, self.config.horizon, 2)

    @staticmethod
    def to_input(rgb: np.ndarray, device: torch.device | str = "cpu") -> torch.Tensor:
        """uint8 frames [B, H, W, 3] -> images [B, 3, H, W] in [-1, 1] on `device`."""
        images = torch.from_numpy(np.ascontiguousarray(rgb)).to(device).permute(0, 3, 1, 2)
        return images.float().div_(127.5).sub_(1.0)

    @torch.no_grad()
    def plan(self, start_rgb: np.ndarray, goal_rgb: np.ndarray) -> np.ndarray:
        """Waypoints [B, horizon, 2] for uint8 frames [B, H, W, 3] already at the configured size."""
        self.eval()
        return self(self.to_input(start_rgb, self.device), self.to_input(goal_rgb, self.device)).double().cpu().numpy()


GNM_PRESETS = {
    "micro": (
        dict(widths=(8, 16, 16, 16), head_width=16, hidden=32, image_size=(32, 32)),
        BaselineTrainConfig(steps=20, batch_size=8, warmup_steps=5, val_every=10),
    ),
    "tiny": (dict(), BaselineTrainConfig(steps=preset_steps("tiny", "gnm", 600), goal_steps=GOAL_STEPS)),
}


def train_gnm(
    model: GNMPolicy,
    data: PlanningSet,
    config: BaselineTrainConfig,
    on_step: Callable[[int, float], None] | None = None,
    val: PlanningSet | None = None,
    on_budget: Callable[[int], None] | None = None,
    progress=None,
) -> dict:
    """AdamW on the mean squared waypoint error; early stop on the val error. Returns what the training cost."""
    device = model.device
    targets = torch.from_numpy(data.waypoints).float().to(device)

    def val_loss(queries: PlanningSet) -> float:
        predicted = model(
            model.to_input(queries.frames[queries.start_rows], device),
            model.to_input(queries.frames[queries.goal_rows], device),
        )
        return float(nn.functional.mse_loss(predicted, torch.from_numpy(queries.waypoints).float().to(device)))

    def val_ate(queries: PlanningSet) -> float:
        return mean_ate(
            model.plan(queries.frames[queries.start_rows], queries.frames[queries.goal_rows]), queries.waypoints
        )

    return fit(
        model,
        data,
        config,
        model.to_input,
        lambda start, goal, rows, generator: nn.functional.mse_loss(model(start, goal), targets[rows]),
        on_step,
        val,
        val_loss,
        on_budget,
        val_ate,
        progress=progress,
    )
