"""The released models' training recipes, as visualnav-transformer's train/config/{gnm,vint,nomad}.yaml state them,
and their architectures trained by them on a run's data with the baselines' loop (`train_released`).

    model, report = train_released("nomad", training)     # the recipe's epochs and batch over the segments
    torch.save(model.state_dict(), "nomad.pth")          # the released layout: --official-weights reads it back

The losses are the reference's (train_utils.train and train_nomad). GNM and ViNT: the distance head's squared error
times alpha x 1e-2 and the squared error of the 5 waypoints with each one's heading as (cos, sin) times 1 - alpha.
NoMaD: the goal masked with probability goal_mask_prob, the distance head's squared error (its formula: the batch's
mean error times the share of unmasked goals over that share plus 1e-2) times alpha and the noise's squared error of
its 10-step DDPM over the normalised deltas times 1 - alpha, with an EMA of the weights (power 0.75) as the model
kept. As the reference's, the labels are the next waypoints at the dataset's spacing whatever the goal's distance
(the plain segment's from the same start), the distance is in frames, the action loss counts only goals strictly
inside the recipe's action range, and an epoch is one goal for each start frame. Where this differs: the goals are
the run's training segments' (8 frames ahead and GOAL_STEPS frames ahead), not drawn anew each epoch; the warm-up
and the cosine run per step, not per epoch; no negative mining.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDPMScheduler

from diffusers.training_utils import EMAModel

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.official.planners import (
    RELEASED_POLICIES,
    context_rows,
    nomad_noise_scheduler,
    to_model_input,
)
from swam_pipeline.baselines.official.visualnav import NoMaD
from swam_pipeline.baselines.training import BaselineTrainConfig, fit
from swam_pipeline.datasets.actions import normalize_deltas, waypoints_to_deltas

RECIPE_SOURCE = "visualnav-transformer train/config/{}.yaml"


@dataclasses.dataclass(frozen=True)
class ReleasedRecipe:
    """One released model's training settings, from its config file."""

    batch_size: int
    epochs: int
    learning_rate: float
    optimizer: str
    scheduler: str | None
    warmup_epochs: int
    alpha: float  # the weight of the distance loss (GNM, ViNT: times 1e-2)
    action_range: tuple[int, int]  # goals strictly between these distances (frames) enter the action loss
    goal_mask_prob: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 0.01  # torch's AdamW default, which the reference does not change
    ema_power: float | None = None  # the weights kept: an EMA of this power (diffusers' EMAModel), else the last

    @property
    def final_lr_fraction(self) -> float:
        return 0.0 if self.scheduler == "cosine" else 1.0


RELEASED_RECIPES = {
    # train.py builds Adam with betas (0.9, 0.98) and AdamW with torch's defaults
    "gnm": ReleasedRecipe(400, 30, 7e-4, "adam", None, 0, 0.5, (2, 10), weight_decay=0.0, betas=(0.9, 0.98)),
    "vint": ReleasedRecipe(256, 100, 5e-4, "adamw", "cosine", 4, 0.5, (0, 10)),
    "nomad": ReleasedRecipe(256, 100, 1e-4, "adamw", "cosine", 4, 1e-4, (3, 20), goal_mask_prob=0.5, ema_power=0.75),
}
TRAINABLE_RECIPES = tuple(RELEASED_RECIPES)
# The rows of a released architecture trained here by its recipe: <model>_recipe; its folder holds <model>.pth, saved
# as the released file is.
RECIPE_SUFFIX = "_recipe"


def context_input(data: PlanningSet, rows: np.ndarray, context_size: int) -> torch.Tensor:
    """The context frames of each segment in `rows`, stacked as the released models take them [B, 3 (C + 1), H, W]."""
    return torch.cat([to_model_input(np.asarray(data.frames[context_rows(data, int(r), context_size)])) for r in rows])


def plain_rows(data: PlanningSet) -> np.ndarray:
    """Each segment's row of the plain segment from the same start (its own where it is one, or where that one is
    not in the set): the reference's labels are the next waypoints whatever the goal."""
    plain = {segment_id: row for row, segment_id in enumerate(data.ids) if "@" not in segment_id}
    return np.array([plain.get(i.split("@", 1)[0], row) for row, i in enumerate(data.ids)], np.int64)


def model_inputs(model, data: PlanningSet, rows: np.ndarray, recipe: ReleasedRecipe):
    """(contexts [B, 3 (C + 1), H, W], goals [B, 3, H, W], distances in frames [B], the action mask [B]) of the
    segments at `rows`, on the model's device."""
    device = next(model.parameters()).device
    context = context_input(data, rows, model.config.context_size)
    goal = to_model_input(np.asarray(data.frames[data.goal_rows[rows]])).view(len(rows), 3, *context.shape[2:])
    frames_apart = data.goal_rows[rows] - data.start_rows[rows]
    low, high = recipe.action_range
    mask = torch.from_numpy(((frames_apart > low) & (frames_apart < high)).astype(np.float32))
    distance = torch.from_numpy(frames_apart.astype(np.float32))
    return context.to(device), goal.to(device), distance.to(device), mask.to(device)


def masked_mean(unreduced: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The reference's action_reduce: per-example means, weighted by the mask, over the mask's mean plus 1e-2."""
    return (unreduced.flatten(1).mean(dim=1) * mask).mean() / (mask.mean() + 1e-2)


def visualnav_loss(model, recipe: ReleasedRecipe, data: PlanningSet):
    """batch_loss(start, goal, rows, generator) for `fit`: GNM's and ViNT's training loss on the segments at `rows`."""
    if data.headings is None:
        raise ValueError("GNM and ViNT learn each waypoint's heading: the planning set has none (load_planning_set)")
    horizon, labels = model.config.len_traj_pred, plain_rows(data)

    def batch_loss(_start, _goal, rows: np.ndarray, generator: torch.Generator) -> torch.Tensor:
        context, goal, distance, action_mask = model_inputs(model, data, rows, recipe)
        heading, waypoints = data.headings[labels[rows], :horizon], data.waypoints[labels[rows], :horizon]
        label = np.concatenate([waypoints, np.cos(heading)[..., None], np.sin(heading)[..., None]], -1)
        label = torch.from_numpy(label.astype(np.float32)).to(context.device)
        dist_pred, action_pred = model(context, goal)
        dist_loss = F.mse_loss(dist_pred.squeeze(-1), distance)
        action_loss = masked_mean(F.mse_loss(action_pred, label, reduction="none"), action_mask)
        return recipe.alpha * 1e-2 * dist_loss + (1 - recipe.alpha) * action_loss

    return batch_loss


def nomad_loss(model: NoMaD, scheduler: DDPMScheduler, recipe: ReleasedRecipe, data: PlanningSet):
    """batch_loss(start, goal, rows, generator) for `fit`: NoMaD's training loss on the segments at `rows`."""
    labels = plain_rows(data)

    def batch_loss(_start, _goal, rows: np.ndarray, generator: torch.Generator) -> torch.Tensor:
        context, goal, distance, action_mask = model_inputs(model, data, rows, recipe)
        device, count = context.device, len(rows)
        goal_mask = (torch.rand((count,), generator=generator) < recipe.goal_mask_prob).long().to(device)
        encoding = model.vision_encoder(context, goal, goal_mask)
        dist_loss = F.mse_loss(model.dist_pred_net(encoding).squeeze(-1), distance)
        unmasked = 1 - goal_mask.float()
        dist_loss = (dist_loss * unmasked).mean() / (1e-2 + unmasked.mean())
        actions = normalize_deltas(waypoints_to_deltas(np.asarray(data.waypoints[labels[rows]], np.float64)))
        actions = torch.from_numpy(actions.astype(np.float32)).to(device)
        noise = torch.randn(actions.shape, generator=generator).to(device)
        steps = torch.randint(0, scheduler.config.num_train_timesteps, (count,), generator=generator).to(device)
        predicted = model.noise_pred_net(scheduler.add_noise(actions, noise, steps), steps, global_cond=encoding)
        diffusion_loss = masked_mean(F.mse_loss(predicted, noise, reduction="none"), action_mask)
        return recipe.alpha * dist_loss + (1 - recipe.alpha) * diffusion_loss

    return batch_loss


def recipe_steps(recipe: ReleasedRecipe, starts: int, batch_size: int | None = None) -> int:
    """The recipe's epochs of one goal for each of `starts` start frames, in steps of its batch."""
    return max(1, recipe.epochs * math.ceil(starts / (batch_size or recipe.batch_size)))


def train_released(
    name: str,
    data: PlanningSet,
    recipe: ReleasedRecipe | None = None,
    steps: int | None = None,
    batch_size: int | None = None,
    seed: int = 0,
    device: torch.device | str = "cpu",
    on_step=None,
) -> tuple[torch.nn.Module, dict]:
    """The released architecture `name` ("gnm", "vint", "nomad") trained by its recipe on `data` (segments at the
    model's input size with their episodes' first rows and headings, load_planning_set); `steps` and `batch_size` in
    place of the recipe's epochs and batch for a trial. Returns the model in eval mode and what the training cost."""
    recipe = recipe or RELEASED_RECIPES[name]
    torch.manual_seed(seed)
    model = RELEASED_POLICIES[name].build().to(device)
    batch = batch_size or recipe.batch_size
    starts = len(np.unique(plain_rows(data)))
    total = steps or recipe_steps(recipe, starts, batch)
    per_epoch = max(1, math.ceil(starts / batch))
    config = BaselineTrainConfig(
        steps=total,
        batch_size=batch,
        learning_rate=recipe.learning_rate,
        seed=seed,
        warmup_steps=min(recipe.warmup_epochs * per_epoch, total // 2),
        val_every=0,
    )
    if name == "nomad":
        loss = nomad_loss(model, nomad_noise_scheduler(model), recipe, data)
    else:
        loss = visualnav_loss(model, recipe, data)
    ema = EMAModel(model.parameters(), use_ema_warmup=True, power=recipe.ema_power) if recipe.ema_power else None

    def stepped(step: int, value: float) -> None:
        if ema is not None:
            ema.step(model.parameters())
        if on_step is not None:
            on_step(step, value)

    result = fit(
        model,
        data,
        config,
        None,  # the loss reads each segment's context frames itself
        loss,
        on_step=stepped,
        weight_decay=recipe.weight_decay,
        final_lr_fraction=recipe.final_lr_fraction,
        betas=recipe.betas,
    )
    if ema is not None:
        ema.copy_to(model.parameters())
    recipe_note = {"recipe": RECIPE_SOURCE.format(name), **dataclasses.asdict(recipe)}
    return model.eval(), {**result, "batch_size": batch, "released_recipe": recipe_note}
