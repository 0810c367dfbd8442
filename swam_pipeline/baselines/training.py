"""The training loop the trained baselines share: seeded batches of segments, AdamW, warm-up and cosine decay,
a step count or a wall-clock budget (swam_pipeline.budget) and early stopping on the val loss."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.budget import BudgetedSchedule, training_cost
from swam_pipeline.optim import take_step


@dataclass(frozen=True)
class BaselineTrainConfig:
    r"""
    How a baseline (GNM, NoMaD, the condition regressor) trains: AdamW, warm-up and cosine decay.

    Parameters:
        steps (`int`, defaults to 600): training steps, unless `budget_s` sets them.
        batch_size (`int`, defaults to 64): segments per step.
        learning_rate (`float`, defaults to 2e-3): the peak learning rate.
        seed (`int`, defaults to 0): batches, noise and initial weights.
        budget_s (`float`, defaults to 0.0): wall-clock seconds of training; when positive, `steps` follows from the
            time of the first steps (`swam_pipeline.budget`).
        warmup_steps (`int`, defaults to 30): linear warm-up steps.
        val_every (`int`, defaults to 50): steps between val losses; the weights of the best are kept (0: no val
            loss).
        patience (`int`, defaults to 0): stop once the val loss has not improved for this many measurements (0:
            never, the whole budget is spent; stopping early left GNM's learning rate high at a quarter of its
            budget, docs/results.md).
        goal_steps (`tuple[int, ...]`, defaults to ()): besides each training segment's own goal, 8 frames ahead, goals
            this many frames ahead, each with the path to it at 8 equal steps (`load_planning_set`): with one goal
            distance the start image alone tells how far the robot goes, and a planner need not read the goal.
    """

    steps: int = 600
    batch_size: int = 64
    learning_rate: float = 2e-3
    seed: int = 0
    budget_s: float = 0.0
    warmup_steps: int = 30
    val_every: int = 50
    patience: int = 0
    goal_steps: tuple[int, ...] = ()


def fit(
    model: torch.nn.Module,
    data: PlanningSet,
    config: BaselineTrainConfig,
    to_input: Callable[[np.ndarray], torch.Tensor],
    batch_loss: Callable[[torch.Tensor, torch.Tensor, np.ndarray, torch.Generator], torch.Tensor],
    on_step: Callable[[int, float], None] | None = None,
    val: PlanningSet | None = None,
    val_loss: Callable[[PlanningSet], float] | None = None,
    on_budget: Callable[[int], None] | None = None,
) -> dict:
    """Minimise batch_loss(start, goal, rows, generator) over random batches of `data` (start and goal on the model's
    device); with `val` and `val_loss`,
    keep the weights of the best val loss (and stop early after `patience` evaluations without improvement, when it
    is set). Returns what the training cost (steps, samples, seconds, the step whose weights were kept, whether it
    stopped early)."""
    if not len(data):
        raise ValueError("no training segments")
    generator = torch.Generator().manual_seed(config.seed)  # on the CPU: the same batches and noise on every device
    device = next(model.parameters()).device
    torch.manual_seed(config.seed)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=1e-4)
    schedule = BudgetedSchedule(config.steps, config.budget_s, config.warmup_steps, config.learning_rate, 0.01)
    checking = val is not None and val_loss is not None and config.val_every > 0 and len(val) > 0
    best, best_state, since_best, history = float("inf"), None, 0, []
    model.train()
    began, loss_value, step = time.perf_counter(), float("nan"), 0
    while step < schedule.total:
        step_began = time.perf_counter()
        schedule.set_learning_rate(optimizer, step)
        rows = torch.randint(len(data), (config.batch_size,), generator=generator).numpy()
        start = to_input(data.frames[data.start_rows[rows]]).to(device)
        goal = to_input(data.frames[data.goal_rows[rows]]).to(device)
        loss = batch_loss(start, goal, rows, generator)
        loss_value = take_step(optimizer, loss, step)
        if on_step is not None:
            on_step(step, loss_value)
        if (steps := schedule.record(step, time.perf_counter() - step_began)) is not None and on_budget is not None:
            on_budget(steps)
        step += 1
        if checking and (step % config.val_every == 0 or step == schedule.total):
            model.eval()
            with torch.no_grad():
                current = float(val_loss(val))
            model.train()
            history.append((step, current))
            if current < best:
                best, best_state, since_best = current, copy.deepcopy(model.state_dict()), 0
            else:
                since_best += 1
                if config.patience and since_best >= config.patience:
                    break
    stopped_early = step < schedule.total
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    best_step = min(history, key=lambda item: item[1])[0] if history else step
    return {
        **training_cost(step, config.batch_size, time.perf_counter() - began, config.budget_s),
        "final_loss": loss_value,
        "planned_steps": schedule.total,
        "stopped_early": stopped_early,
        "kept_step": best_step,
        "best_val_loss": best if history else None,
    }
