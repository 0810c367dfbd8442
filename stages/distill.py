"""swam distill: <run>/ckpt -> <run>/ckpt_distilled/, a student that plans in one or two network evaluations.

The student keeps the teacher's checkpoint layout (model/, scheduler/, planner.json, train_config.json), so the
Planner, `swam denoise --ckpt` and `swam live --ckpt` load it as any checkpoint; planner.json's "sampling" makes them
sample in the student's steps unless told otherwise. distill_report.json holds what distillation cost and, on the
val queries (the test split is read by scoring alone), the ATE of the student, of the teacher at its own steps and of
the teacher sampled in the student's steps without distillation: what distillation buys.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import shutil

import torch
from tqdm import tqdm

from stages.arguments import (
    add_budget_argument,
    add_device_argument,
    add_precision_argument,
    budget_seconds,
    non_negative_int,
    positive_int,
)
from stages.progress import budget_progress, report, step_progress
from stages.run_folder import CHECKPOINT, LATENTS, fingerprint, folder_up_to_date, read_run_file, stamp_folder
from swam_pipeline.precision import resolve_precision
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.budget import PRESET_BUDGET_S
from swam_pipeline.distill import DistillConfig, distance_to_teacher, distill, live_choice
from swam_pipeline.errors import InputError
from swam_pipeline.evaluation import mean_ate, plan_cached, planning_rows, query_ates, true_waypoints
from swam_pipeline.model.data import load_segments
from swam_pipeline.model.training import CONFIG_FILE, MODEL_DIR, SCHEDULER_DIR
from swam_pipeline.planner import PLANNER_FILE, Planner

NAME = "distill"
DISTILLED = "ckpt_distilled"
DISTILL_REPORT = "distill_report.json"
STUDENT_STEPS = (1, 2, 4)
PRESETS = {
    "micro": DistillConfig(steps=3, batch_size=2, warmup_steps=1),
    "tiny": DistillConfig(budget_s=PRESET_BUDGET_S["tiny"]),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 03_latents.mcap")
    parser.add_argument("--ckpt", type=pathlib.Path, help="the teacher (default: <run-dir>/ckpt)")
    parser.add_argument("--out", type=pathlib.Path, help=f"the student's folder (default: <run-dir>/{DISTILLED})")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="tiny")
    parser.add_argument(
        "--student-steps", type=int, choices=STUDENT_STEPS, default=1, help="the student's sampling steps"
    )
    parser.add_argument("--steps", type=positive_int, help="optimisation steps (instead of the wall-clock budget)")
    add_budget_argument(parser, "the preset's: SWAM's training budget")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="batches and noise")
    parser.add_argument("--val-queries", type=positive_int, default=50, help="val queries the report plans")
    add_device_argument(parser)
    add_precision_argument(parser)
    parser.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    teacher_folder = args.ckpt or args.run_dir / CHECKPOINT
    output = args.out or args.run_dir / DISTILLED
    teacher, student = teacher_folder.resolve(), output.resolve()
    if student == teacher or teacher.is_relative_to(student):
        raise InputError(output, f"would replace the teacher {teacher_folder}: a student never overwrites its teacher")
    latents_path = args.run_dir / LATENTS
    config = dataclasses.replace(
        PRESETS[args.preset],
        student_steps=args.student_steps,
        seed=args.seed,
        precision=resolve_precision(args.precision, args.device),
    )
    if (budget := budget_seconds(args)) is not None:
        config = dataclasses.replace(config, budget_s=budget)
    elif args.steps is not None:
        config = dataclasses.replace(config, steps=args.steps, budget_s=0.0)
    if config.student_steps >= config.teacher_steps:
        raise InputError(f"--student-steps {config.student_steps}", f"the teacher takes {config.teacher_steps}")
    settings = {"config": dataclasses.asdict(config), "val_queries": args.val_queries}
    if config.precision == "fp32":
        del settings["config"]["precision"]  # the fingerprint of students from before the option
    inputs = [latents_path, teacher_folder / MODEL_DIR, teacher_folder / PLANNER_FILE]
    digest = fingerprint(NAME, settings, inputs)
    if not args.force and folder_up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    sampling = dict(sampler="ddim", timestep_spacing=config.timestep_spacing, noise_scale=config.noise_scale)
    sampling["precision"] = config.precision
    teacher = Planner.from_pretrained(teacher_folder, device=args.device, steps=config.teacher_steps, **sampling)
    reader = read_run_file(latents_path)
    training, val = load_segments(reader), load_segments(reader, "val")
    with tqdm(total=config.steps, desc=f"distill ({config.student_steps} step)", unit="step") as bar:
        student, cost = distill(
            teacher.model, teacher.training_scheduler, training, config, step_progress(bar, 1), budget_progress(bar)
        )

    rows = planning_rows(val, args.val_queries)
    truth = true_waypoints(val, rows)
    with_steps = lambda model, steps: Planner(  # noqa: E731
        model, teacher.vae, teacher.training_scheduler, teacher.spacing, device=args.device, steps=steps, **sampling
    )
    steps = f"{config.student_steps} step{'s' if config.student_steps > 1 else ''}"
    teacher_ates = query_ates(plan_cached(teacher, val, rows), truth)
    student_ates = query_ates(plan_cached(with_steps(student, config.student_steps), val, rows), truth)
    val_ate = {
        f"teacher, {config.teacher_steps} steps": float(teacher_ates.mean()),
        f"teacher, {steps}": mean_ate(plan_cached(with_steps(teacher.model, config.student_steps), val, rows), truth),
        f"student, {steps}": float(student_ates.mean()),
    }
    live = live_choice([val.ids[r] for r in rows], teacher_ates.tolist(), student_ates.tolist())
    # The whole result (frames, depth and actions), against the teacher's own from the same noise.
    distance = distance_to_teacher(
        teacher.model, student, teacher.training_scheduler, val.batch(torch.tensor(rows), args.device), config, 0
    )
    info = json.loads((teacher_folder / PLANNER_FILE).read_text())
    info["sampling"] = {**sampling, "steps": config.student_steps}
    info["distilled_from"] = str(teacher_folder.resolve())
    with atomic_folder(output, "distilled checkpoint") as staging:
        student.save_pretrained(staging / MODEL_DIR)
        shutil.copytree(teacher_folder / SCHEDULER_DIR, staging / SCHEDULER_DIR)
        shutil.copy(teacher_folder / CONFIG_FILE, staging / CONFIG_FILE)
        (staging / PLANNER_FILE).write_text(json.dumps(info, indent=2))
        (staging / DISTILL_REPORT).write_text(
            json.dumps(
                {
                    **cost,
                    "config": dataclasses.asdict(config),
                    "val_queries": len(rows),
                    "val_ate": val_ate,
                    "live_model": live,
                    f"val_distance_to_teacher_{config.teacher_steps}_steps": distance,
                },
                indent=2,
            )
        )
        stamp_folder(staging, NAME, settings, digest)
    report(
        NAME,
        f"wrote {output}: {cost['steps']} steps of {config.batch_size} in {cost['seconds']:.0f} s; val ATE on "
        f"{len(rows)} queries: "
        + ", ".join(f"{name} {value:.3f}" for name, value in val_ate.items())
        + f"; distance to the teacher's {config.teacher_steps}-step result in {steps}: teacher "
        f"{distance['teacher']:.4f}, student {distance['student']:.4f}; live model: the {live['model']} "
        f"({live['reason']})",
    )
    return 0
