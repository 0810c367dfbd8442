"""The training loop the trained baselines share: seeded batches of segments, AdamW, warm-up and cosine decay,
a step count, a wall-clock budget or the study's rule (swam_pipeline.budget) and early stopping on the val score."""

from __future__ import annotations

import copy
import io
import pathlib
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.datasets.splits import spread
from swam_pipeline.budget import BudgetedSchedule, StopRule, ValCurve, counted_step, training_cost
from swam_pipeline.atomic import atomic_write_bytes
from swam_pipeline.optim import take_step


@dataclass(frozen=True)
class FitProgress:
    """Where a baseline's training loop keeps its state at each val check, so that a training cut short (a lost
    machine) goes on from its last check to the weights an uncut one ends with: `path`, a file of its own;
    `fingerprint`, what the state belongs to (the state of other settings, or a damaged file, is left unread and
    replaced)."""

    path: pathlib.Path
    fingerprint: str

    def load(self) -> dict | None:
        try:
            state = torch.load(self.path, map_location="cpu", weights_only=True)
        except (OSError, RuntimeError, EOFError, ValueError):
            return None
        return state if isinstance(state, dict) and state.get("fingerprint") == self.fingerprint else None

    def keep(self, model, optimizer, generator, curve: ValCurve, step: int, flops: int, loss: float, best, seconds):
        """The loop's state after the check at `step` (`best`: the kept weights, or None)."""
        state = {
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "generator": generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "step": step,
            "flops": flops,
            "loss": loss,
            "checks": [list(check) for check in curve.checks],
            "best_state": best,
            "seconds": seconds,
            "fingerprint": self.fingerprint,
        }
        buffer = io.BytesIO()
        torch.save(state, buffer)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.path, buffer.getvalue())

    def restore(self, model, optimizer, generator, curve: ValCurve) -> tuple | None:
        """The kept state put back into the loop's parts; (step, flops, loss, best weights, seconds), or None when
        there is none to go on from."""
        state = self.load()
        if state is None:
            return None
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        curve.checks = [tuple(check) for check in state["checks"]]
        return int(state["step"]), int(state["flops"]), float(state["loss"]), state["best_state"], state["seconds"]

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)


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
    stop_rule: StopRule = StopRule()


def fit(
    model: torch.nn.Module,
    data: PlanningSet,
    config: BaselineTrainConfig,
    to_input: Callable[[np.ndarray], torch.Tensor] | None,
    batch_loss: Callable[[torch.Tensor, torch.Tensor, np.ndarray, torch.Generator], torch.Tensor],
    on_step: Callable[[int, float], None] | None = None,
    val: PlanningSet | None = None,
    val_loss: Callable[[PlanningSet], float] | None = None,
    on_budget: Callable[[int], None] | None = None,
    val_ate: Callable[[PlanningSet], float] | None = None,
    weight_decay: float = 1e-4,
    final_lr_fraction: float = 0.01,
    betas: tuple[float, float] = (0.9, 0.999),
    progress: FitProgress | None = None,
) -> dict:
    """Minimise batch_loss(start, goal, rows, generator) over random batches of `data` (start and goal through
    `to_input` on the model's device; None without it, for a loss that reads its rows' frames itself); with `val`
    and `val_loss`, keep the weights of the best val loss (and stop early after `patience` evaluations without
    improvement, when it is set). Under the study's rule (config.stop_rule) the step count is its
    cap and the val score is `val_ate`, checked every rule.check_every examples. With `progress` (and no wall-clock
    budget) the state is kept at each check and a training cut short goes on from there. Returns what the training
    cost (steps, samples, FLOPs, seconds, the step whose weights were kept, the val curve, why it stopped)."""
    if not len(data):
        raise ValueError("no training segments")
    rule = config.stop_rule
    if rule.active and val_ate is None:
        raise ValueError("the study's rule checks the val ATE: give val_ate")
    generator = torch.Generator().manual_seed(config.seed)  # on the CPU: the same batches and noise on every device
    device = next(model.parameters()).device
    torch.manual_seed(config.seed)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=weight_decay, betas=betas)
    steps = rule.steps(config.batch_size) if rule.active else config.steps
    schedule = BudgetedSchedule(
        steps, 0.0 if rule.active else config.budget_s, config.warmup_steps, config.learning_rate, final_lr_fraction
    )
    score = val_ate if rule.active else val_loss
    checking = val is not None and score is not None and len(val) > 0 and (rule.active or config.val_every > 0)
    if checking and rule.active:
        val = val.subset(spread(list(range(len(val))), rule.check_queries))
    curve = ValCurve(rule.patience if rule.active else config.patience, config.batch_size)
    best_state, flops = None, 0
    began, loss_value, step, resumed_from = time.perf_counter(), float("nan"), 0, None
    progress = progress if progress is not None and not config.budget_s else None
    if progress is not None and (resumed := progress.restore(model, optimizer, generator, curve)) is not None:
        step, flops, loss_value, best_state, seconds = resumed
        began, resumed_from = began - seconds, step
    model.train()
    while step < schedule.total:
        step_began = time.perf_counter()
        schedule.set_learning_rate(optimizer, step)
        rows = torch.randint(len(data), (config.batch_size,), generator=generator).numpy()
        start = goal = None  # without to_input, the loss reads its rows' frames itself
        if to_input is not None:
            start = to_input(data.frames[data.start_rows[rows]]).to(device)
            goal = to_input(data.frames[data.goal_rows[rows]]).to(device)

        def run_step():
            return take_step(optimizer, batch_loss(start, goal, rows, generator), step)

        loss_value, flops = counted_step(step, run_step, flops)
        if on_step is not None:
            on_step(step, loss_value)
        if (planned := schedule.record(step, time.perf_counter() - step_began)) is not None and on_budget is not None:
            on_budget(planned)
        step += 1
        due = (
            rule.check_due(step, config.batch_size, schedule.total)
            if rule.active
            else config.val_every > 0 and (step % config.val_every == 0 or step == schedule.total)
        )
        if checking and due:
            model.eval()
            with torch.no_grad():
                current = float(score(val))
            model.train()
            if curve.add(step, current):
                best_state = copy.deepcopy(model.state_dict())
            if curve.exhausted():
                break
            if progress is not None:
                elapsed = time.perf_counter() - began
                progress.keep(model, optimizer, generator, curve, step, flops, loss_value, best_state, elapsed)
    stopped_early = step < schedule.total
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    summary = curve.summary("val ATE" if rule.active else "val loss")
    return {
        **training_cost(step, config.batch_size, time.perf_counter() - began, config.budget_s),
        "flops_per_step": flops,
        "train_flops": flops * step,
        "final_loss": loss_value,
        "planned_steps": schedule.total,
        "stopped_early": stopped_early,
        **summary,
        "kept_step": summary.get("kept_step", step),
        "best_val_loss": None if rule.active or not summary else summary["best_val"],
        **({"resumed_from_step": resumed_from} if resumed_from is not None else {}),
    }
