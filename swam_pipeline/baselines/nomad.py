"""NoMaD-like goal-conditioned diffusion policy over the 8 normalised deltas.

The start and goal frames go through the GNM baseline's siamese encoder to a context vector; a
1D convolutional noise predictor over the 8-step action sequence, FiLM-conditioned on the context
and the diffusion step (NoMaD's ConditionalUnet1D reduced to one level, since the sequence has 8
steps), is trained with the epsilon objective on NoMaD's schedule: 10 diffusion steps,
squaredcos_cap_v2 betas, clipped samples. Sampling runs the 10 DDPM steps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn as nn
from diffusers import DDPMScheduler
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.embeddings import TimestepEmbedding, Timesteps
from diffusers.models.modeling_utils import ModelMixin

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.gnm import GNMPolicy, _block
from swam_pipeline.datasets.actions import deltas_to_waypoints, normalize_deltas, unnormalize_deltas, waypoints_to_deltas

NOMAD_DIFFUSION_STEPS = 10


class _FiLMBlock(nn.Module):
    def __init__(self, channels: int, condition_dim: int):
        super().__init__()
        self.conv1 = nn.Conv1d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv1d(channels, channels, 3, padding=1)
        self.norm1, self.norm2 = nn.GroupNorm(8, channels), nn.GroupNorm(8, channels)
        self.film = nn.Linear(condition_dim, 2 * channels)

    def forward(self, x: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(condition).unsqueeze(-1).chunk(2, dim=1)
        h = nn.functional.mish(self.norm1(self.conv1(x)))
        h = h * (1 + scale) + shift
        return x + nn.functional.mish(self.norm2(self.conv2(h)))


class NoMaDPolicy(ModelMixin, ConfigMixin):
    @register_to_config
    def __init__(self, in_channels: int = 3, widths: tuple[int, ...] = (24, 48, 64, 64), head_width: int = 96, context_dim: int = 256,
                 hidden: int = 128, num_blocks: int = 4, horizon: int = 8, image_size: tuple[int, int] = (64, 64)):
        super().__init__()
        self.observation = GNMPolicy(in_channels, widths, head_width, context_dim, horizon, image_size)
        self.observation.head[-1] = nn.Identity()  # the GNM trunk's last hidden layer is the context
        self.time_proj = Timesteps(64, flip_sin_to_cos=True, downscale_freq_shift=0)
        self.time_embedding = TimestepEmbedding(64, 64)
        self.input = nn.Conv1d(2, hidden, 3, padding=1)
        self.residual_blocks = nn.ModuleList([_FiLMBlock(hidden, context_dim + 64) for _ in range(num_blocks)])
        self.output = nn.Conv1d(hidden, 2, 3, padding=1)
        nn.init.zeros_(self.output.weight)
        nn.init.zeros_(self.output.bias)

    def context(self, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        batch = start.shape[0]
        features = self.observation.encoder(torch.cat([start, goal]))
        s, g = features[:batch], features[batch:]
        return self.observation.head(torch.cat([s, g, g - s, s * g], dim=1))

    def forward(self, noisy_actions: torch.Tensor, timesteps: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """Predicted noise [B, horizon, 2] for noisy normalised deltas [B, horizon, 2]."""
        condition = torch.cat([context, self.time_embedding(self.time_proj(timesteps).to(context.dtype))], dim=1)
        h = self.input(noisy_actions.transpose(1, 2))
        for block in self.residual_blocks:
            h = block(h, condition)
        return self.output(h).transpose(1, 2)

    @staticmethod
    def scheduler() -> DDPMScheduler:
        return DDPMScheduler(num_train_timesteps=NOMAD_DIFFUSION_STEPS, beta_schedule="squaredcos_cap_v2", clip_sample=True, prediction_type="epsilon")

    @torch.no_grad()
    def plan(self, start_rgb: np.ndarray, goal_rgb: np.ndarray, seed: int = 0) -> np.ndarray:
        """Waypoints [B, horizon, 2] (waypoint units) sampled with the 10 DDPM steps from seeded noise."""
        self.eval()
        context = self.context(GNMPolicy.to_input(start_rgb), GNMPolicy.to_input(goal_rgb))
        scheduler = self.scheduler()
        scheduler.set_timesteps(NOMAD_DIFFUSION_STEPS)
        generator = torch.Generator().manual_seed(int(seed))
        actions = torch.randn((len(context), self.config.horizon, 2), generator=generator)
        for t in scheduler.timesteps:
            noise = self(actions, t.expand(len(context)), context)
            actions = scheduler.step(noise, t, actions, generator=generator).prev_sample
        return deltas_to_waypoints(unnormalize_deltas(actions.double().numpy()))


@dataclass(frozen=True)
class NoMaDTrainConfig:
    steps: int = 600
    batch_size: int = 64
    learning_rate: float = 1e-3
    seed: int = 0


NOMAD_PRESETS = {
    "micro": (dict(widths=(8, 16, 16, 16), head_width=16, context_dim=32, hidden=16, num_blocks=2, image_size=(32, 32)), NoMaDTrainConfig(steps=20, batch_size=8)),
    "tiny": (dict(), NoMaDTrainConfig()),
}


def train_nomad(model: NoMaDPolicy, data: PlanningSet, config: NoMaDTrainConfig, on_step: Callable[[int, float], None] | None = None) -> dict:
    """AdamW on the epsilon objective over NoMaD's 10-step schedule, one-cycle learning rate."""
    if not len(data):
        raise ValueError("no training segments")
    generator = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    scheduler = model.scheduler()
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, config.learning_rate, total_steps=config.steps, pct_start=0.1)
    targets = torch.from_numpy(normalize_deltas(waypoints_to_deltas(data.waypoints))).float()
    model.train()
    began, loss_value = time.perf_counter(), float("nan")
    for step in range(config.steps):
        rows = torch.randint(len(data), (config.batch_size,), generator=generator).numpy()
        context = model.context(GNMPolicy.to_input(data.frames[data.start_rows[rows]]), GNMPolicy.to_input(data.frames[data.goal_rows[rows]]))
        clean = targets[rows]
        noise = torch.randn(clean.shape, generator=generator)
        timesteps = torch.randint(0, NOMAD_DIFFUSION_STEPS, (config.batch_size,), generator=generator)
        loss = nn.functional.mse_loss(model(scheduler.add_noise(clean, noise, timesteps), timesteps, context), noise)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        loss_value = float(loss.detach())
        if on_step is not None:
            on_step(step, loss_value)
    model.eval()
    return {"final_loss": loss_value, "seconds": time.perf_counter() - began, "steps": config.steps, "batch_size": config.batch_size}
