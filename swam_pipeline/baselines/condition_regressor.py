"""SWAM's condition encoder alone: the `condition_encoder_only` ablation.

The ConditionEncoder SWAM adds beside its transformer (a siamese CNN on the start and goal latents, RGB and depth)
and the head its auxiliary loss trains, regressing the clean standardised actions, trained by that loss alone on the
same latent cache, at the same learning rate and with the same segments a step (SWAM's batch and its extra condition
segments), for its own step count (what the same wall-clock budget bought it, swam_pipeline.budget). What it scores
is what SWAM's joint modelling adds to, or takes from, a direct regressor on its own inputs.
"""

from __future__ import annotations

import copy
import time
from typing import Callable

import numpy as np
import torch
import torch.nn as nn
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_utils import ModelMixin

from swam_pipeline.baselines.training import FitProgress
from swam_pipeline.budget import BudgetedSchedule, ValCurve, counted_step, training_cost
from swam_pipeline.datasets.actions import (
    HORIZON,
    normalized_to_waypoints,
    standardize_actions,
    unstandardize_actions,
)
from swam_pipeline.datasets.splits import spread
from swam_pipeline.metrics import mean_ate
from swam_pipeline.model.data import LatentSegments
from swam_pipeline.model.training import TRAIN_PRESETS, TrainConfig, action_statistics, condition_rows
from swam_pipeline.model.transformer import ConditionEncoder, SWAMTransformer
from swam_pipeline.optim import take_step


class ConditionRegressor(ModelMixin, ConfigMixin):
    r"""
    SWAM's `ConditionEncoder` trained alone as a regressor of the clean actions (the `condition_encoder_only` row).

    Parameters:
        latent_channels (`int`, defaults to 8): channels of each VAE latent.
        use_depth (`bool`, defaults to `True`): read the depth latents of start and goal beside the RGB ones.
        width (`int`, defaults to 32): the encoder's channels (SWAM's `condition_width`).
        out_dim (`int`, defaults to 128): width of the encoder's vector.
        horizon, action_dim (`int`): actions per plan and numbers per action.
        action_mean, action_std (`tuple[float, ...]`): statistics of the NWM-normalised training actions; the
            regressor predicts them standardised.
    """

    @register_to_config
    def __init__(
        self,
        latent_channels: int = 8,
        use_depth: bool = True,
        width: int = 32,
        out_dim: int = 128,
        horizon: int = 8,
        action_dim: int = 2,
        action_mean: tuple[float, ...] = (0.0, 0.0),
        action_std: tuple[float, ...] = (1.0, 1.0),
    ):
        super().__init__()
        self.encoder = ConditionEncoder(latent_channels * (2 if use_depth else 1), width, out_dim)
        self.head = nn.Linear(out_dim, horizon * action_dim)

    @classmethod
    def from_preset(cls, preset: str, latent_channels: int, action_stats: dict) -> "ConditionRegressor":
        """The encoder and head of the preset's SWAM model."""
        shape = SWAMTransformer.load_config_from_preset(preset)
        return cls(
            latent_channels,
            TRAIN_PRESETS[preset].use_depth,
            shape["condition_width"],
            shape["text_embed_dim"],
            shape["horizon"],
            shape["action_dim"],
            tuple(action_stats["action_mean"]),
            tuple(action_stats["action_std"]),
        )

    def forward(self, start_rgb, goal_rgb, start_depth=None, goal_depth=None) -> torch.Tensor:
        """Start and goal latents [B, C, h, w] -> standardised actions [B, horizon, action_dim]."""
        if self.config.use_depth:
            start_rgb, goal_rgb = torch.cat([start_rgb, start_depth], dim=1), torch.cat([goal_rgb, goal_depth], dim=1)
        return self.head(self.encoder(start_rgb, goal_rgb)[:, 0]).view(-1, self.config.horizon, self.config.action_dim)

    def standardize(self, actions: torch.Tensor) -> torch.Tensor:
        return standardize_actions(actions, self.config.action_mean, self.config.action_std)

    def unstandardize(self, standardized: torch.Tensor) -> torch.Tensor:
        return unstandardize_actions(standardized, self.config.action_mean, self.config.action_std)

    @torch.no_grad()
    def plan(self, batch: dict) -> np.ndarray:
        """Waypoints [B, horizon, 2] (waypoint units) for a LatentSegments batch's start and goal latents."""
        self.eval()
        standardized = self(batch["start_rgb"], batch["goal_rgb"], batch.get("start_depth"), batch.get("goal_depth"))
        return normalized_to_waypoints(self.unstandardize(standardized))


def train_condition_regressor(
    data: LatentSegments,
    val: LatentSegments,
    preset: str = "tiny",
    config: TrainConfig | None = None,
    on_step: Callable[[int, float], None] | None = None,
    device: torch.device | str = "cpu",
    progress: FitProgress | None = None,
) -> tuple[ConditionRegressor, dict]:
    """Train the regressor as SWAM trains its encoder: the condition loss alone on batch_size + condition_batch_size
    segments a step, at condition_lr_scale times SWAM's learning rate, SWAM's warm-up and decay, for SWAM's budget;
    the weights of the best val loss are kept. With `progress` (and no wall-clock budget) a training cut short goes
    on from its last check."""
    config = config or TRAIN_PRESETS[preset]
    torch.manual_seed(config.seed)
    model = ConditionRegressor.from_preset(preset, data.latent_shape[0], action_statistics(data)).to(device)
    rows = condition_rows(data, config.condition_goal_steps, HORIZON)
    rule = config.stop_rule
    val_rows = val.lengths[min(val.lengths)]
    if rule.active:
        val_rows = torch.tensor(spread(val_rows.tolist(), rule.check_queries))
    val_batch = val.batch(val_rows, device)
    optimizer = torch.optim.Adam(
        model.parameters(), lr=config.learning_rate * config.condition_lr_scale, eps=config.adam_eps
    )
    per_step = config.batch_size + config.condition_batch_size
    schedule = BudgetedSchedule(
        rule.steps(per_step) if rule.active else config.steps,
        config.budget_s,
        config.warmup_steps,
        config.learning_rate * config.condition_lr_scale,
        0.1,
    )
    generator = torch.Generator().manual_seed(config.seed)
    curve = ValCurve(rule.patience if rule.active else 0, per_step)
    best_state, step, began, loss_value, flops = None, 0, time.perf_counter(), float("nan"), 0
    progress = progress if progress is not None and not config.budget_s else None
    if progress is not None and (resumed := progress.restore(model, optimizer, generator, curve)) is not None:
        step, flops, loss_value, best_state, seconds = resumed
        began -= seconds

    def loss_of(batch: dict) -> torch.Tensor:
        predicted = model(batch["start_rgb"], batch["goal_rgb"], batch["start_depth"], batch["goal_depth"])
        return nn.functional.mse_loss(predicted, model.standardize(batch["actions"]))

    def val_score() -> float:
        """The val ATE under the study's rule, else the val loss."""
        if not rule.active:
            return float(loss_of(val_batch))
        truth = normalized_to_waypoints(val_batch["actions"])
        return mean_ate(model.plan(val_batch), truth)

    model.train()
    while step < schedule.total:
        step_began = time.perf_counter()
        schedule.set_learning_rate(optimizer, step)
        batch = data.condition_ends(rows[torch.randint(len(rows), (per_step,), generator=generator)], device)

        def run_step():
            return take_step(optimizer, loss_of(batch), step, "regression", model.parameters(), config.grad_clip)

        loss_value, flops = counted_step(step, run_step, flops)
        if on_step is not None:
            on_step(step, loss_value)
        schedule.record(step, time.perf_counter() - step_began)
        step += 1
        due = (
            rule.check_due(step, per_step, schedule.total)
            if rule.active
            else step % 100 == 0 or step == schedule.total
        )
        if due:
            model.eval()
            with torch.no_grad():
                current = val_score()
            model.train()
            if curve.add(step, current):
                best_state = copy.deepcopy(model.state_dict())
            if curve.exhausted():
                break
            if progress is not None:
                elapsed = time.perf_counter() - began
                progress.keep(model, optimizer, generator, curve, step, flops, loss_value, best_state, elapsed)
    model.load_state_dict(best_state)
    model.eval()
    summary = curve.summary("val ATE" if rule.active else "val loss")
    return model, {
        **training_cost(step, per_step, time.perf_counter() - began, config.budget_s),
        "examples_seen": step * per_step,
        "flops_per_step": flops,
        "train_flops": flops * step,
        "final_loss": loss_value,
        "stopped_early": curve.exhausted(),
        **summary,
        "best_val_loss": None if rule.active else summary["best_val"],
    }
