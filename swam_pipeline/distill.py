"""Distilling SWAM's sampler into one or two network evaluations.

The teacher plans with a deterministic sampler (DDIM, trailing timesteps, at the planner's temperature): a fixed map
from the initial noise and the conditions to the clean frames, depth and actions. The student starts as the teacher
and learns to reach the teacher's result from the same noise in `student_steps` DDIM steps of its own, trained
through those steps (Luhman & Luhman 2021's knowledge distillation of a deterministic sampler; progressive
distillation halves the steps in rounds instead, consistency models need no teacher path). RGB, depth and actions are
distilled together, each modality's mean squared error summed as in training; VGAR is carried over unchanged and runs
on the student's final-layer tokens.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Callable

import torch

from swam_pipeline.budget import BudgetedSchedule, training_cost
from swam_pipeline.model.data import LatentSegments
from swam_pipeline.model.training import step_generator
from swam_pipeline.model.transformer import SWAMTransformer
from swam_pipeline.optim import take_step
from swam_pipeline.sampling import Denoised, denoise, make_sampler


@dataclass(frozen=True)
class DistillConfig:
    r"""
    How a student is distilled from a trained SWAM checkpoint.

    Parameters:
        student_steps (`int`, defaults to 1): the student's DDIM steps (1, 2 or 4).
        teacher_steps (`int`, defaults to 5): the teacher's DDIM steps, the planner's default.
        timestep_spacing (`str`, defaults to `"trailing"`): both samplers' spacing (trailing starts from pure noise).
        noise_scale (`float`, defaults to 0.25): the initial noise's scale, the planner's temperature.
        steps (`int`, defaults to 300): optimisation steps, unless `budget_s` sets them.
        budget_s (`float`, defaults to 0.0): wall-clock seconds of distillation (0: `steps`).
        batch_size (`int`, defaults to 16): training segments a step.
        learning_rate (`float`, defaults to 5e-5): Adam's peak rate, after a linear warm-up, decayed by a cosine.
        warmup_steps (`int`, defaults to 20).
        grad_clip (`float`, defaults to 1.0).
        seed (`int`, defaults to 0): batches and noise.
        precision (`str`, defaults to `"fp32"`): the student's and teacher's arithmetic in the sampler
            (`swam_pipeline.precision`: "bf16" autocasts each network evaluation; the weights stay float32).
    """

    student_steps: int = 1
    teacher_steps: int = 5
    timestep_spacing: str = "trailing"
    noise_scale: float = 0.25
    steps: int = 300
    budget_s: float = 0.0
    batch_size: int = 16
    learning_rate: float = 5e-5
    warmup_steps: int = 20
    grad_clip: float = 1.0
    seed: int = 0
    precision: str = "fp32"


def run_sampler(model, scheduler, batch: dict, config: DistillConfig, seed: int, grad: bool = False) -> Denoised:
    use_depth = model.config.use_depth
    return denoise(
        model,
        scheduler,
        batch["start_rgb"],
        batch["goal_rgb"],
        batch["start_depth"] if use_depth else None,
        batch["goal_depth"] if use_depth else None,
        batch["target_rgb"].shape[1],
        batch["actions"].shape[1],
        torch.Generator().manual_seed(seed),
        noise_scale=config.noise_scale,
        final_tokens=False,
        grad=grad,
        precision=config.precision,
    )


def distance_to_teacher(
    teacher: SWAMTransformer,
    student: SWAMTransformer,
    training_scheduler,
    batch: dict,
    config: DistillConfig,
    seed: int,
) -> dict[str, float]:
    """How far from the teacher's own result (its teacher_steps from the same noise) the teacher sampled in the
    student's steps lands, and the student: the distillation loss of each, on `batch`."""
    steps = {"teacher": config.teacher_steps, "student": config.student_steps}
    samplers = {
        name: make_sampler("ddim", training_scheduler, n, config.timestep_spacing) for name, n in steps.items()
    }
    target = run_sampler(teacher, samplers["teacher"], batch, config, seed)
    return {
        name: float(distillation_loss(teacher, run_sampler(model, samplers["student"], batch, config, seed), target))
        for name, model in (("teacher", teacher), ("student", student))
    }


def distillation_loss(student: SWAMTransformer, student_out: Denoised, teacher_out: Denoised) -> torch.Tensor:
    """Each modality's mean squared error between the student's and the teacher's clean results, summed (actions
    standardised, as they are diffused)."""
    mse = torch.nn.functional.mse_loss
    loss = mse(student_out.rgb, teacher_out.rgb) + mse(
        student.standardize_actions(student_out.actions), student.standardize_actions(teacher_out.actions)
    )
    if student_out.depth is not None:
        loss = loss + mse(student_out.depth, teacher_out.depth)
    return loss


def distill(
    teacher: SWAMTransformer,
    training_scheduler,
    data: LatentSegments,
    config: DistillConfig,
    on_step: Callable[[int, float], None] | None = None,
    on_budget: Callable[[int], None] | None = None,
) -> tuple[SWAMTransformer, dict]:
    """A student of `teacher` that samples in config.student_steps steps, trained on the training segments'
    conditions; returns it (in eval mode) and what the distillation cost."""
    device = next(teacher.parameters()).device
    teacher = teacher.eval().requires_grad_(False)
    student = copy.deepcopy(teacher).requires_grad_(True).train()
    teacher_sampler = make_sampler("ddim", training_scheduler, config.teacher_steps, config.timestep_spacing)
    student_sampler = make_sampler("ddim", training_scheduler, config.student_steps, config.timestep_spacing)
    rows = data.lengths[min(data.lengths)]
    optimizer = torch.optim.Adam(student.parameters(), lr=config.learning_rate)
    schedule = BudgetedSchedule(config.steps, config.budget_s, config.warmup_steps, config.learning_rate, 0.1)
    began, step, loss_value = time.perf_counter(), 0, float("nan")
    while step < schedule.total:
        step_began = time.perf_counter()
        schedule.set_learning_rate(optimizer, step)
        generator = step_generator(config.seed, step, 0)
        picks = torch.randint(len(rows), (config.batch_size,), generator=generator)
        batch = data.batch(rows[picks], device)
        noise_seed = int(torch.randint(2**31 - 1, (1,), generator=generator))
        teacher_out = run_sampler(teacher, teacher_sampler, batch, config, noise_seed, grad=False)
        student_out = run_sampler(student, student_sampler, batch, config, noise_seed, grad=True)
        loss = distillation_loss(student, student_out, teacher_out)
        loss_value = take_step(optimizer, loss, step, "distillation", student.parameters(), config.grad_clip)
        if on_step is not None:
            on_step(step, loss_value)
        if (total := schedule.record(step, time.perf_counter() - step_began)) is not None and on_budget is not None:
            on_budget(total)
        step += 1
    student.eval().requires_grad_(False)
    return student, {
        **training_cost(step, config.batch_size, time.perf_counter() - began, config.budget_s),
        "final_loss": loss_value,
        "student_steps": config.student_steps,
        "teacher_steps": config.teacher_steps,
    }


def live_choice(ids: list[str], teacher_ates: list[float], student_ates: list[float]) -> dict:
    """Which model a robot should plan with live: the student unless val shows it plans worse than its teacher,
    i.e. unless the paired 95 % interval of (student - teacher) ATE over the val queries lies above zero. A tie keeps
    the student: it plans as well, several times faster. Returns {"model", "reason", "interval"}."""
    from swam_pipeline.comparison import interval_text, paired_interval

    teacher = {"0": dict(zip(ids, map(float, teacher_ates)))}
    student = {"0": dict(zip(ids, map(float, student_ates)))}
    interval = paired_interval(teacher, student)
    if interval is None:
        return {"model": "teacher", "reason": "no val query to compare them on", "interval": None}
    text = f"val ATE student - teacher {interval_text(interval, 3)} on {interval['queries']} queries"
    if interval["interval"][0] > 0:
        return {"model": "teacher", "reason": f"{text}: the student plans worse", "interval": interval}
    return {"model": "student", "reason": f"{text}: not worse than its teacher", "interval": interval}
