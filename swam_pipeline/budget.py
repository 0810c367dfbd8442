"""Training budgets: step counts per preset and method (the default), or wall-clock seconds, and the schedule they
share.

The presets train for a fixed number of steps, so that two hosts train the same models from one commit: a shared
machine's speed drifts by up to 2x, and a wall-clock budget then buys as many more or fewer steps. The counts are
what an equal wall-clock budget bought each method on a quiet host (PRESET_CALIBRATION).

A wall-clock budget (`--budget-minutes`) is turned into a step count by timing the method's first steps on this
machine: a few untimed steps pay for allocation and warm-up, then the median of the timed ones divides the budget.
The count is revised three times, at a quarter, half and three quarters of that first count, from the budget's time
left and the typical step since the last revision: a shared machine's speed drifts by up to 2x within minutes, and a
count fixed from 20 steps made runs of one method under one budget differ by as much. After the last revision the
count is fixed (and saved with the checkpoint, so a resumed run repeats it); the learning-rate schedule follows the
count.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from typing import Callable


def training_cost(steps: int, batch_size: int, seconds: float, budget_s: float = 0.0) -> dict:
    """What a training run cost, in the terms every learned model's report uses. The thread count is part of it: torch
    sums in another order with another count, so one seed trains other weights (`make pipeline THREADS=`)."""
    import torch

    return {
        "steps": steps,
        "batch_size": batch_size,
        "samples_seen": steps * batch_size,
        "seconds": round(seconds, 1),
        "budget_s": budget_s,
        "torch_threads": torch.get_num_threads(),
    }


# The wall-clock budget the step counts were calibrated under (per learned method), chosen so that `make pipeline` at
# the tiny preset keeps within its 45 minutes on 2 cores; the distillation ablation still trains by it.
PRESET_BUDGET_S = {"micro": 0.0, "tiny": 240.0}

# Steps per learned method at each preset: SWAM (and each of its ablations, which train as many steps as the full
# model), the world model of the NWM planners, GNM, NoMaD, the condition encoder trained alone, the depth network.
PRESET_STEPS: dict[str, dict[str, int]] = {
    "tiny": {
        "swam": 550,
        "world_model": 670,
        "gnm": 1880,
        "nomad": 1010,
        "condition_encoder_only": 2350,
        "depth": 410,
    },
}

# Where the counts come from: method -> (steps, seconds, samples seen) under PRESET_BUDGET_S (90 s for the depth
# network), on an otherwise idle x86_64 host with 2 cores: the default run of commit e82f59b (the condition encoder's,
# not in that run, from the mix's run of commit db1e433).
PRESET_CALIBRATION: dict[str, dict[str, tuple[int, float, int]]] = {
    "tiny": {
        "swam": (551, 251.0, 8816),
        "world_model": (669, 241.7, 10704),
        "gnm": (1880, 242.2, 120320),
        "nomad": (1009, 243.1, 64576),
        "condition_encoder_only": (2349, 232.7, 187920),
        "depth": (410, 109.0, 13120),
    },
}


def preset_steps(preset: str, method: str, default: int) -> int:
    """The step count `method` trains for at `preset` (PRESET_STEPS), else `default` (the preset's own)."""
    return PRESET_STEPS.get(preset, {}).get(method, default)


class StepBudget:
    """Counts the steps a wall-clock budget buys, from the measured time of the steps so far."""

    UNTIMED_STEPS = 3
    TIMED_STEPS = 20
    REVISIONS = (0.25, 0.5, 0.75)

    def __init__(self, seconds: float, first_step: int = 0, minimum_steps: int = 1):
        if not (seconds > 0 and math.isfinite(seconds)):
            raise ValueError(f"a training budget must be a positive number of seconds, got {seconds}")
        self.seconds, self.minimum_steps = float(seconds), minimum_steps
        self._first, self._timed, self.steps = first_step, [], None
        self._spent = 0.0  # the first steps at the typical step's rate (warm-up and stalls forgiven), then as timed
        self._revisions: list[int] = []  # the steps at which the count is revised
        self._step, self._planned_at = first_step, None

    @property
    def calibration_steps(self) -> int:
        return self.UNTIMED_STEPS + self.TIMED_STEPS

    def record(self, step: int, seconds: float) -> int | None:
        """Report one step's duration; returns the total step count when it becomes known or is revised, else
        None."""
        if step - self._first < self.UNTIMED_STEPS:
            return None
        self._step = step
        self._timed.append(seconds)
        if self.steps is None:
            if len(self._timed) < self.TIMED_STEPS:
                return None
            # The median: one step slowed by another process (or a checkpoint write) must not shorten the whole run.
            typical = statistics.median(self._timed)
            self._spent = (step + 1 - self._first) * typical
            return self.agree(self._count(step, typical))
        self._spent += seconds
        if not self._revisions or step < self._revisions[0]:
            return None
        self._revisions.pop(0)
        self.steps, self._timed = self._count(step, statistics.median(self._timed)), []
        return self.steps

    def agree(self, steps: int) -> int:
        """Take `steps` as the count (every rank takes rank 0's); the first count, agreed at the step it was measured,
        sets the revision steps, so that every rank revises at the same ones."""
        self.steps, self._timed = int(steps), []
        if self._planned_at in (None, self._step):
            self._planned_at = self._step
            self._revisions = sorted(
                {round(f * self.steps) for f in self.REVISIONS if round(f * self.steps) > self._step}
            )
        return self.steps

    def _count(self, step: int, typical: float) -> int:
        left = max(0.0, self.seconds - self._spent)
        return max(self.minimum_steps, step + 1, step + 1 + int(left / max(typical, 1e-9) + 1e-6))


def warmup_cosine(step: int, total_steps: int, warmup_steps: int, peak: float, final_fraction: float) -> float:
    """Linear warm-up to `peak` over `warmup_steps`, then cosine decay to `final_fraction * peak` at `total_steps`."""
    if step < warmup_steps:
        return peak * (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return peak * (final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + math.cos(math.pi * progress)))


class BudgetedSchedule:
    """A training run's step count (fixed, or bought by a wall-clock budget) and its warm-up and cosine learning
    rate."""

    def __init__(self, steps: int, budget_s: float, warmup_steps: int, peak: float, final_fraction: float):
        self.budget = StepBudget(budget_s, minimum_steps=warmup_steps + 1) if budget_s else None
        self.total = max(steps, self.budget.calibration_steps + 1) if self.budget else steps
        self.warmup_steps, self.peak, self.final_fraction = warmup_steps, peak, final_fraction

    def set_learning_rate(self, optimizer, step: int) -> None:
        for group in optimizer.param_groups:
            group["lr"] = warmup_cosine(
                step, self.total, self.warmup_steps, self.peak, self.final_fraction
            ) * group.get("lr_scale", 1.0)

    def record(self, step: int, seconds: float) -> int | None:
        """Report a step's duration; returns the step count the budget buys when measured or revised, else None."""
        steps = self.budget.record(step, seconds) if self.budget is not None else None
        if steps is not None:
            self.total = steps
        return steps


@dataclass(frozen=True)
class StopRule:
    r"""
    The study's budget rule (docs/study.md), the same for every learned method: train to a cap of examples seen, and
    stop earlier once the val score has not improved for `patience` checks in a row; the weights of the best check
    are kept. An example is one (start, goal, path) triple that enters a loss: a SWAM step of 16 clips and 64
    condition pairs sees 80, a GNM step of 64 segments 64.

    Parameters:
        max_examples (`int`, defaults to 0): the cap; 0 leaves the rule off (the step count or wall-clock budget).
        check_every (`int`, defaults to 64000): examples between val checks.
        patience (`int`, defaults to 4): checks without a new best before training stops (0: never, to the cap).
        check_queries (`int`, defaults to 100): val queries a check plans, evenly spread over the val split (the
            choices made after training read all of them).
    """

    max_examples: int = 0
    check_every: int = 64_000
    patience: int = 4
    check_queries: int = 100

    @property
    def active(self) -> bool:
        return self.max_examples > 0

    def steps(self, examples_per_step: int) -> int:
        """The step count the cap allows a method seeing `examples_per_step` a step."""
        return max(1, math.ceil(self.max_examples / examples_per_step))

    def check_due(self, done: int, examples_per_step: int, total: int) -> bool:
        """Whether the val score is measured after `done` steps: each time the examples seen pass a multiple of
        check_every, and at the last step."""
        if done >= total:
            return True
        return done * examples_per_step // self.check_every > (done - 1) * examples_per_step // self.check_every


class ValCurve:
    """A training run's val checks, (step, examples seen, score; lower is better), the best of them and whether the
    patience has run out."""

    def __init__(self, patience: int, examples_per_step: int, checks: list | tuple = ()):
        self.patience, self.examples_per_step = patience, examples_per_step
        self.checks = [tuple(check) for check in checks]

    def add(self, step: int, score: float) -> bool:
        """Record a check; True when it is the best so far (its weights are the ones to keep)."""
        improved = not self.checks or score < self.best[2]
        self.checks.append((step, step * self.examples_per_step, float(score)))
        return improved

    @property
    def best(self) -> tuple:
        return min(self.checks, key=lambda check: check[2])

    @property
    def since_best(self) -> int:
        return len(self.checks) - 1 - self.checks.index(self.best)

    def exhausted(self) -> bool:
        return bool(self.patience) and bool(self.checks) and self.since_best >= self.patience

    def summary(self, metric: str) -> dict:
        """What the training report records: the curve, the kept step and why training ended ("patience": the val
        score stopped improving; "cap, improving": the cap came while it was, the table marks it)."""
        if not self.checks:
            return {}
        step, examples, score = self.best
        return {
            "val_metric": metric,
            "val_curve": [list(check) for check in self.checks],
            "kept_step": step,
            "kept_examples": examples,
            "best_val": score,
            "stopped_by": "patience" if self.exhausted() else "cap, improving" if self.patience else "cap",
        }


def step_flops(run_step: Callable[[], object]) -> int:
    """The floating-point operations torch's FLOP counter counts in one call of `run_step` (a training step: forward
    and backward; matrix products, convolutions and attention, which are nearly all of it)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        run_step()
    return int(counter.get_total_flops())


def counted_step(step: int, run_step: Callable[[], object], flops: int, count: bool = True) -> tuple[object, int]:
    """run_step()'s value and the FLOPs of a step: counted on the first (which a budget's timing leaves out) when
    `count`, else `flops` as it was."""
    if step or not count:
        return run_step(), flops
    values: list = []
    flops = step_flops(lambda: values.append(run_step()))
    return values[0], flops
