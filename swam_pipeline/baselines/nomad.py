"""NoMaD-like goal-conditioned diffusion policy over the 8 deltas.

The start and goal frames go through the GNM baseline's siamese encoder to a context vector; a
1D convolutional noise predictor over the 8-step action sequence, FiLM-conditioned on the context
and the diffusion step (NoMaD's ConditionalUnet1D reduced to one level, since the sequence has 8
steps), is trained on NoMaD's schedule: 10 diffusion steps, squaredcos_cap_v2 betas.

Two things make it as strong as SWAM's own action diffusion, with which it shares them: it diffuses
the NWM-normalised deltas standardised by the training set's mean and std (NWM's normalisation
leaves them with a std near 0.06, and against unit noise the loss then barely rewards reading the
images), and it samples at a temperature: ancestral sampling over all 10 steps (DDIM with eta 1,
which is DDPM's posterior step) with the initial and every step's noise scaled by it, chosen on
the val queries (`swam baselines` does so by default). Samples are clipped to the normalised range
[-1, 1], as NoMaD clips, and so is every step's estimate of the clean sample. The objective is v-prediction, as
SWAM's: with NoMaD's epsilon objective and this schedule (alpha_bar 2.4e-5 at the last step) an estimate of the
clean sample multiplies the noise-prediction error by 200 at the first sampling step; NoMaD clipped it to [-1, 1]
where the deltas have a std of 0.06 (measured: unclipped epsilon sampling scored ATE 2.6 on val, worse than the
mean path's 1.5).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
import torch.nn as nn
from diffusers import DDIMScheduler, DDPMScheduler
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.embeddings import TimestepEmbedding, Timesteps
from diffusers.models.modeling_utils import ModelMixin

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.gnm import GNMPolicy
from swam_pipeline.baselines.training import BaselineTrainConfig, fit
from swam_pipeline.budget import preset_steps
from swam_pipeline.metrics import mean_ate
from swam_pipeline.datasets.actions import (
    deltas_to_waypoints,
    normalize_deltas,
    standardize_actions,
    unnormalize_deltas,
    unstandardize_actions,
    waypoints_to_deltas,
)

NOMAD_DIFFUSION_STEPS = 10
# Sampling temperatures `swam baselines` tries on the val queries.
TEMPERATURES = (0.0, 0.25, 0.5, 0.75, 1.0)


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
    r"""
    A NoMaD-like goal-conditioned diffusion policy: GNM's trunk gives a context vector, a 1D convolutional denoiser
    over the waypoint deltas is FiLM-conditioned on the context and the timestep.

    Parameters:
        in_channels, widths, head_width, horizon, image_size, fusion: the GNM trunk's (`GNMPolicy`).
        context_dim (`int`, defaults to 256): width of the context vector (the trunk's last hidden layer).
        hidden (`int`, defaults to 128): channels of the denoiser's residual blocks.
        num_blocks (`int`, defaults to 4): FiLM residual blocks.
        action_mean, action_std (`tuple[float, ...]`): statistics of the NWM-normalised training deltas; the policy
            diffuses them standardised.
        temperature (`float`, defaults to 1.0): scale of the initial and every step's sampling noise (chosen on val).
        prediction_type (`str`, defaults to `"v_prediction"`): the diffusion target, `"epsilon"` or `"v_prediction"`.
    """

    @register_to_config
    def __init__(
        self,
        in_channels: int = 3,
        widths: tuple[int, ...] = (24, 48, 64, 64),
        head_width: int = 96,
        context_dim: int = 256,
        hidden: int = 128,
        num_blocks: int = 4,
        horizon: int = 8,
        image_size: tuple[int, int] = (64, 64),
        action_mean: tuple[float, ...] = (0.0, 0.0),
        action_std: tuple[float, ...] = (1.0, 1.0),
        temperature: float = 1.0,
        prediction_type: str = "v_prediction",
        fusion: str = "late",
    ):
        super().__init__()
        self.observation = GNMPolicy(in_channels, widths, head_width, context_dim, horizon, image_size, fusion)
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
        """The diffusion target (noise or velocity, config.prediction_type) [B, horizon, 2] for noisy standardised
        deltas [B, horizon, 2]."""
        condition = torch.cat([context, self.time_embedding(self.time_proj(timesteps).to(context.dtype))], dim=1)
        h = self.input(noisy_actions.transpose(1, 2))
        for block in self.residual_blocks:
            h = block(h, condition)
        return self.output(h).transpose(1, 2)

    def standardize(self, actions: torch.Tensor) -> torch.Tensor:
        return standardize_actions(actions, self.config.action_mean, self.config.action_std)

    def unstandardize(self, standardized: torch.Tensor) -> torch.Tensor:
        return unstandardize_actions(standardized, self.config.action_mean, self.config.action_std)

    def scheduler(self) -> DDPMScheduler:
        """NoMaD's 10-step squaredcos schedule; v-prediction, and x0 clipped to the standardised actions' range."""
        return DDPMScheduler(
            num_train_timesteps=NOMAD_DIFFUSION_STEPS,
            beta_schedule="squaredcos_cap_v2",
            prediction_type=self.config.prediction_type,
            clip_sample=True,
            clip_sample_range=self.clip_range,
        )

    @property
    def clip_range(self) -> float:
        """The largest standardised value a normalised action in [-1, 1] can take (NoMaD clips to [-1, 1] before
        standardising)."""
        mean, std = np.asarray(self.config.action_mean), np.asarray(self.config.action_std)
        return float(np.max(np.maximum(np.abs(1.0 - mean), np.abs(-1.0 - mean)) / std))

    @torch.no_grad()
    def plan(
        self, start_rgb: np.ndarray, goal_rgb: np.ndarray, seed: int = 0, temperature: float | None = None
    ) -> np.ndarray:
        """Waypoints [B, horizon, 2] (waypoint units) sampled over the 10 steps from seeded noise at `temperature`
        (default: the configured one, which `swam baselines` chooses on val)."""
        self.eval()
        temperature = self.config.temperature if temperature is None else float(temperature)
        device = self.device
        context = self.context(GNMPolicy.to_input(start_rgb, device), GNMPolicy.to_input(goal_rgb, device))
        scheduler = DDIMScheduler.from_config(self.scheduler().config, set_alpha_to_one=True)
        scheduler.set_timesteps(NOMAD_DIFFUSION_STEPS)
        generator = torch.Generator().manual_seed(int(seed))  # on the CPU: the same samples on every device
        shape = (len(context), self.config.horizon, 2)
        draw = lambda: (torch.randn(shape, generator=generator) * temperature).to(device)  # noqa: E731
        actions = draw()
        for t in scheduler.timesteps:
            noise = self(actions, t.expand(len(context)).to(device), context)
            actions = scheduler.step(noise, t, actions, eta=1.0, variance_noise=draw()).prev_sample
        normalized = self.unstandardize(actions).clamp(-1.0, 1.0)
        return deltas_to_waypoints(unnormalize_deltas(normalized.double().cpu().numpy()))


NOMAD_PRESETS = {
    "micro": (
        dict(widths=(8, 16, 16, 16), head_width=16, context_dim=32, hidden=16, num_blocks=2, image_size=(32, 32)),
        BaselineTrainConfig(steps=20, batch_size=8, learning_rate=1e-3, warmup_steps=5, val_every=10),
    ),
    "tiny": (dict(), BaselineTrainConfig(learning_rate=1e-3, steps=preset_steps("tiny", "nomad", 600))),
}


def train_nomad(
    model: NoMaDPolicy,
    data: PlanningSet,
    config: BaselineTrainConfig,
    on_step: Callable[[int, float], None] | None = None,
    val: PlanningSet | None = None,
    on_budget: Callable[[int], None] | None = None,
    progress=None,
) -> dict:
    """AdamW on the epsilon objective over NoMaD's 10-step schedule, on standardised deltas (the training set's
    statistics go into the model's config); early stop on the val loss at every step of the schedule."""
    normalized = torch.from_numpy(normalize_deltas(waypoints_to_deltas(data.waypoints))).float()
    flat = normalized.reshape(-1, normalized.shape[-1])
    model.register_to_config(
        action_mean=tuple(flat.mean(0).tolist()), action_std=tuple(flat.std(0).clamp_min(1e-3).tolist())
    )
    scheduler = model.scheduler()
    device = model.device
    targets = model.standardize(normalized.to(device))

    def loss(clean, noise, timesteps, context):
        target = (
            scheduler.get_velocity(clean, noise, timesteps)
            if scheduler.config.prediction_type == "v_prediction"
            else noise
        )
        return nn.functional.mse_loss(model(scheduler.add_noise(clean, noise, timesteps), timesteps, context), target)

    def batch_loss(start, goal, rows, generator):
        clean = targets[rows]
        noise = torch.randn(clean.shape, generator=generator).to(device)
        timesteps = torch.randint(0, NOMAD_DIFFUSION_STEPS, (len(rows),), generator=generator).to(device)
        return loss(clean, noise, timesteps, model.context(start, goal))

    def val_loss(queries: PlanningSet) -> float:
        """The diffusion loss at every step of the schedule, with the same noise at every evaluation."""
        normalized = torch.from_numpy(normalize_deltas(waypoints_to_deltas(queries.waypoints))).float()
        clean = model.standardize(normalized.to(device))
        context = model.context(
            GNMPolicy.to_input(queries.frames[queries.start_rows], device),
            GNMPolicy.to_input(queries.frames[queries.goal_rows], device),
        )
        noise = torch.randn((NOMAD_DIFFUSION_STEPS, *clean.shape), generator=torch.Generator().manual_seed(0))
        noise = noise.to(device)
        steps = [torch.full((len(clean),), t, device=device) for t in range(NOMAD_DIFFUSION_STEPS)]
        return float(
            torch.stack([loss(clean, noise[t], steps[t], context) for t in range(NOMAD_DIFFUSION_STEPS)]).mean()
        )

    def val_ate(queries: PlanningSet) -> float:
        """At sampling seed 0 and the configured temperature (the one chosen on val comes after training)."""
        planned = model.plan(queries.frames[queries.start_rows], queries.frames[queries.goal_rows], seed=0)
        return mean_ate(planned, queries.waypoints)

    hooks = dict(on_step=on_step, val=val, val_loss=val_loss, on_budget=on_budget, val_ate=val_ate, progress=progress)
    return fit(model, data, config, GNMPolicy.to_input, batch_loss, **hooks)
