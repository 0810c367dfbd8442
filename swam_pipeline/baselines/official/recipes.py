"""The released models' training recipes, as visualnav-transformer's train/config/{gnm,vint,nomad}.yaml state them,
and NoMaD's trained by its recipe on a run's data with the baselines' loop (`train_released_nomad`).

    model, report = train_released_nomad(training, RELEASED_RECIPES["nomad"], steps=None)   # the recipe's epochs
    torch.save(model.state_dict(), "nomad.pth")      # the released layout: --official-weights reads it back

NoMaD's loss is its train_utils.train_nomad's: the goal masked with probability goal_mask_prob, the distance head's
squared error (its formula: the batch's mean error times the share of unmasked goals over that share plus 1e-2) and
the noise's squared error of 10-step DDPM over the normalised deltas, weighted alpha and 1 - alpha. Where it differs:
the optimiser is the loop's AdamW (NoMaD's AdamW at the recipe's learning rate, with torch's default weight decay,
0.01), the warm-up linear over the recipe's warm-up epochs and the cosine decay to 1 % (NoMaD's GradualWarmupScheduler
then CosineAnnealingLR to 0), no EMA of the weights (NoMaD evaluates an EMA of power 0.75), no negative mining, and the
goals are the run's training segments' (8 frames ahead and the --goal-steps rescaled ones), every one within the
action range. GNM's and ViNT's recipes are listed, not trained: their labels hold each waypoint's heading, which the
planning sets do not carry.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import DDPMScheduler

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.official.planners import context_rows, to_model_input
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
    goal_mask_prob: float = 0.0
    weight_decay: float = 0.01  # torch's AdamW default, which the reference does not change


RELEASED_RECIPES = {
    "gnm": ReleasedRecipe(400, 30, 7e-4, "adam", None, 0, 0.5, weight_decay=0.0),
    "vint": ReleasedRecipe(256, 100, 5e-4, "adamw", "cosine", 4, 0.5),
    "nomad": ReleasedRecipe(256, 100, 1e-4, "adamw", "cosine", 4, 1e-4, goal_mask_prob=0.5),
}
TRAINABLE_RECIPES = ("nomad",)
# The rows of a released architecture trained here by its recipe: <model>_recipe; its folder holds <model>.pth, saved
# as the released file is.
RECIPE_SUFFIX = "_recipe"


def nomad_noise_scheduler(model: NoMaD) -> DDPMScheduler:
    """NoMaD's training and sampling schedule (nomad.yaml: 10 steps, squaredcos_cap_v2, clipped samples)."""
    return DDPMScheduler(
        num_train_timesteps=model.config.num_diffusion_iters,
        beta_schedule="squaredcos_cap_v2",
        clip_sample=True,
        prediction_type="epsilon",
    )


def context_input(data: PlanningSet, rows: np.ndarray, context_size: int) -> torch.Tensor:
    """The context frames of each segment in `rows`, stacked as the released models take them [B, 3 (C + 1), H, W]."""
    return torch.cat([to_model_input(np.asarray(data.frames[context_rows(data, int(r), context_size)])) for r in rows])


def nomad_loss(model: NoMaD, scheduler: DDPMScheduler, recipe: ReleasedRecipe, data: PlanningSet):
    """batch_loss(start, goal, rows, generator) for `fit`: NoMaD's training loss on the segments at `rows`."""
    context_size = model.config.context_size

    def batch_loss(_start, _goal, rows: np.ndarray, generator: torch.Generator) -> torch.Tensor:
        device = next(model.parameters()).device
        context = context_input(data, rows, context_size).to(device)
        count = len(rows)
        goal = to_model_input(np.asarray(data.frames[data.goal_rows[rows]])).view(count, 3, *context.shape[2:])
        goal = goal.to(device)
        goal_mask = (torch.rand((count,), generator=generator) < recipe.goal_mask_prob).long().to(device)
        encoding = model.vision_encoder(context, goal, goal_mask)
        distance = torch.from_numpy((data.goal_rows[rows] - data.start_rows[rows]).astype(np.float32)).to(device)
        dist_loss = F.mse_loss(model.dist_pred_net(encoding).squeeze(-1), distance)
        unmasked = 1 - goal_mask.float()
        dist_loss = (dist_loss * unmasked).mean() / (1e-2 + unmasked.mean())
        actions = normalize_deltas(waypoints_to_deltas(np.asarray(data.waypoints[rows], np.float64)))
        actions = torch.from_numpy(actions.astype(np.float32)).to(device)
        noise = torch.randn(actions.shape, generator=generator).to(device)
        steps = torch.randint(0, scheduler.config.num_train_timesteps, (count,), generator=generator).to(device)
        predicted = model.noise_pred_net(scheduler.add_noise(actions, noise, steps), steps, global_cond=encoding)
        action_mask = torch.ones(count, device=device)  # every goal is within NoMaD's action range
        diffusion_loss = (F.mse_loss(predicted, noise, reduction="none").mean(dim=(1, 2)) * action_mask).mean()
        diffusion_loss = diffusion_loss / (action_mask.mean() + 1e-2)
        return recipe.alpha * dist_loss + (1 - recipe.alpha) * diffusion_loss

    return batch_loss


def recipe_steps(recipe: ReleasedRecipe, segments: int) -> int:
    """The recipe's epochs over `segments` training segments, in steps of its batch."""
    return max(1, recipe.epochs * math.ceil(segments / recipe.batch_size))


def train_released_nomad(
    data: PlanningSet,
    recipe: ReleasedRecipe = RELEASED_RECIPES["nomad"],
    steps: int | None = None,
    batch_size: int | None = None,
    seed: int = 0,
    device: torch.device | str = "cpu",
    on_step=None,
) -> tuple[NoMaD, dict]:
    """NoMaD at its released architecture trained by its recipe on `data` (segments at 96x96 with their episodes'
    first rows, load_planning_set); `steps` and `batch_size` in place of the recipe's epochs and batch for a trial.
    Returns the model in eval mode and what the training cost."""
    torch.manual_seed(seed)
    model = NoMaD().to(device)
    batch = batch_size or recipe.batch_size
    total = steps or recipe_steps(recipe, len(data))
    per_epoch = max(1, math.ceil(len(data) / batch))
    config = BaselineTrainConfig(
        steps=total,
        batch_size=batch,
        learning_rate=recipe.learning_rate,
        seed=seed,
        warmup_steps=min(recipe.warmup_epochs * per_epoch, total // 2),
        val_every=0,
    )
    scheduler = nomad_noise_scheduler(model)
    identity = lambda frames: torch.zeros(len(frames))  # noqa: E731  (the loss reads each segment's context itself)
    result = fit(
        model,
        data,
        config,
        identity,
        nomad_loss(model, scheduler, recipe, data),
        on_step=on_step,
        weight_decay=recipe.weight_decay,
    )
    recipe_note = {"recipe": RECIPE_SOURCE.format("nomad"), **dataclasses.asdict(recipe)}
    return model.eval(), {**result, "batch_size": batch, "released_recipe": recipe_note}
