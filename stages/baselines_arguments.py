"""`swam baselines`' methods and options, and the training configuration and temperatures they set."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

from stages.arguments import (
    add_device_argument,
    add_split_argument,
    goal_steps_argument,
    add_budget_argument,
    add_stop_rule_arguments,
    stop_rule_from_args,
    budget_seconds,
    non_negative_int,
    positive_int,
)
from stages.shards import add_shard_argument
from swam_pipeline.baselines import (
    GNM_PRESETS,
    TRAINED_BASELINES,
)
from swam_pipeline.baselines.nomad import TEMPERATURES
from swam_pipeline.baselines.official.planners import RELEASED_POLICIES
from swam_pipeline.baselines.official.recipes import TRAINABLE_RECIPES
from swam_pipeline.baselines.official.world import NWM_DIFFUSION_STEPS, OFFICIAL_MODELS, NWMCEMSettings
from swam_pipeline.errors import InputError

NAME = "baselines"
# Trained methods: presets (model kwargs, training config), model class, training function.
TRAINED = TRAINED_BASELINES
NWM, CEM = "nwm_nomad", "nwm_cem"
# SWAM's condition encoder trained alone on the latent cache: an ablation (`make ablation`), not one of the default
# methods.
REGRESSOR = "condition_encoder_only"
DEFAULT_METHODS = ("mean_path", *TRAINED, NWM, CEM)
METHODS = (*DEFAULT_METHODS, REGRESSOR)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument("--preset", choices=sorted(GNM_PRESETS), default="tiny")
    parser.add_argument(
        "--methods",
        default=",".join(DEFAULT_METHODS),
        help=f"comma-separated, from {', '.join(METHODS)} (default: all but {REGRESSOR})",
    )
    parser.add_argument(
        "--steps",
        type=positive_int,
        help="training steps of each trained baseline (default: the preset's, one count per method)",
    )
    add_budget_argument(parser, "none: the preset's step counts, swam_pipeline.budget.PRESET_STEPS")
    add_stop_rule_arguments(parser)
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="training seed of gnm and nomad (batches, noise, initial weights)",
    )
    parser.add_argument(
        "--seeds", type=positive_int, default=3, help="sampling seeds of the stochastic baselines (nomad, nwm_nomad)"
    )
    parser.add_argument(
        "--nomad-temperature",
        default="auto",
        help=f"nomad's sampling temperature, or auto: the best of {', '.join(map(str, TEMPERATURES))} on the val "
        f"queries",
    )
    parser.add_argument(
        "--candidate-temperature",
        default="auto",
        help="nomad's temperature for nwm_nomad's candidates, or auto: the best of the x16 planner on "
        "the first val queries (swam_pipeline.baselines.nwm.CANDIDATE_TEMPERATURES)",
    )
    parser.add_argument(
        "--cem-seeds", type=positive_int, default=1, help="sampling seeds of nwm_cem (each query costs 32 rollouts)"
    )
    parser.add_argument(
        "--goal-steps",
        type=goal_steps_argument,
        help="gnm's and nomad's extra training goals, comma-separated frames ahead (the path to each at 8 steps), or "
        "none (default: each preset's)",
    )
    parser.add_argument("--max-episodes", type=positive_int, default=1000, help="training episodes held in memory")
    parser.add_argument(
        "--world-model",
        type=pathlib.Path,
        help="the world model of nwm_nomad and nwm_cem (default: <run-dir>/world_model, or that of --models-from)",
    )
    parser.add_argument(
        "--lpips-weights",
        type=pathlib.Path,
        help="rank world-model rollouts by LPIPS (NWM's choice) with these weights; without them by 1 - SSIM",
    )
    parser.add_argument(
        "--sequential-timing",
        type=non_negative_int,
        default=10,
        metavar="Q",
        help="time the world model's rollouts one after another, as the paper does, on the first Q queries (0: charge "
        "the batched time)",
    )
    parser.add_argument(
        "--models-from",
        type=pathlib.Path,
        help="plan with the models another run trained (zero-shot: its mean path too); train nothing",
    )
    parser.add_argument(
        "--official-weights",
        type=pathlib.Path,
        metavar="DIR",
        help="also plan with the released models in DIR, as their authors published them (gnm_large.pth, vint.pth, "
        "nomad.pth from visualnav-transformer; NWM's cdit_xl_100000.pth.tar and sd-vae-ft-ema/): rows gnm_released, "
        "vint_released, nomad_released, nwm_nomad_x2..x16_released, nwm_cem_released (docs/evaluation.md)",
    )
    parser.add_argument(
        "--official",
        default=",".join(RELEASED_POLICIES),
        help="the released models --official-weights plans with, comma-separated from "
        f"{', '.join(OFFICIAL_MODELS)} (default: the policies; NWM's planners take hours a query without a GPU)",
    )
    parser.add_argument(
        "--official-diffusion-steps",
        type=positive_int,
        default=NWM_DIFFUSION_STEPS,
        metavar="N",
        help=f"the released CDiT's denoising steps a frame (NWM: {NWM_DIFFUSION_STEPS})",
    )
    parser.add_argument(
        "--official-cem-samples",
        type=positive_int,
        default=NWMCEMSettings.samples,
        metavar="N",
        help=f"nwm_cem_released's samples (NWM: {NWMCEMSettings.samples}; top {NWMCEMSettings.top_k}, "
        f"{NWMCEMSettings.iterations} iteration, each rolled out {NWMCEMSettings.repeats} times)",
    )
    parser.add_argument(
        "--official-train",
        metavar="MODELS",
        help="also train these released architectures on the run by their released recipes "
        f"({', '.join(TRAINABLE_RECIPES)}): rows <model>_recipe (docs/evaluation.md)",
    )
    parser.add_argument(
        "--official-train-steps",
        type=positive_int,
        metavar="N",
        help="their steps (default: the recipe's epochs over the run's training segments)",
    )
    parser.add_argument(
        "--official-train-batch", type=positive_int, metavar="B", help="their batch (default: the recipe's)"
    )
    add_device_argument(parser)
    add_split_argument(parser)
    parser.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    add_shard_argument(parser)
    parser.add_argument("--force", action="store_true")


def training_config(train, args):
    """A learned baseline's training: its preset's, with the command line's budget (a step count, minutes or the
    study's rule) and seed."""
    if (rule := stop_rule_from_args(args)).active:
        train = dataclasses.replace(train, stop_rule=rule, budget_s=0.0)
    elif (budget := budget_seconds(args)) is not None:
        train = dataclasses.replace(train, budget_s=budget)
    elif args.steps is not None:
        train = dataclasses.replace(train, steps=args.steps, budget_s=0.0)
    if getattr(args, "goal_steps", None) is not None and hasattr(train, "goal_steps"):
        train = dataclasses.replace(train, goal_steps=args.goal_steps)
    return dataclasses.replace(train, seed=args.seed)


def temperature_option(text: str, option: str = "--nomad-temperature") -> float | None:
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.0 <= value <= 10.0:
        raise InputError(f"{option} {text}", "expected auto or a temperature between 0 and 10")
    return value
