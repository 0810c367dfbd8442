"""The command-line arguments the stages share, each refused up front when it cannot be used: counts and rates,
devices, splits, horizons, the sampler's settings, budgets."""

from __future__ import annotations

import argparse
import ast
import math
import pathlib

from swam_pipeline.budget import StopRule
from swam_pipeline.datasets.actions import HORIZON, HORIZONS
from swam_pipeline.datasets.splits import QUERY_SPLITS
from swam_pipeline.errors import InputError


def add_horizon_argument(parser) -> None:
    parser.add_argument(
        "--horizon",
        type=int,
        choices=HORIZONS,
        default=HORIZON,
        help="steps per plan: the test queries with the goal that far ahead (decode --horizons draws them); more than "
        f"{HORIZON} needs a model trained with --variable-length; outputs carry the horizon in their name "
        "(04_denoised_h64.mcap)",
    )


def add_split_argument(parser) -> None:
    parser.add_argument(
        "--split",
        choices=QUERY_SPLITS,
        default="test",
        help="the queries to plan: test (what the report scores) or val (where choices are made; make val plans them "
        "in <run>/val)",
    )


def method_list(text: str, known) -> list[str]:
    """`--methods a,b,c`: the names, each one of `known` (InputError naming the unknown ones otherwise)."""
    methods = [m.strip() for m in text.split(",") if m.strip()]
    unknown = sorted(set(methods) - set(known))
    if unknown or not methods:
        raise InputError(
            f"--methods {text}", f"unknown method(s) {', '.join(unknown) or '(none)'}; choose from {', '.join(known)}"
        )
    return methods


def device_syntax(text: str):
    """A --device value's form: cpu, cuda or cuda:N (whatever this machine has)."""
    import torch

    try:
        device = torch.device(text)
    except RuntimeError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a device: use cpu, cuda or cuda:N") from None
    if device.type not in ("cpu", "cuda"):
        raise argparse.ArgumentTypeError(f"{text}: the stages run on cpu or cuda[:N]")
    return device


def device_name(text: str) -> str:
    """--device: cpu, cuda or cuda:N, refused up front when this torch cannot reach it."""
    import torch

    device = device_syntax(text)
    if device.type == "cpu":
        return text
    if not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
        raise argparse.ArgumentTypeError(f"{text}: torch {torch.__version__} ({build}) sees no CUDA device")
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise argparse.ArgumentTypeError(f"{text}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return text


# What the docs check holds a documented value to: its form, not this machine's devices.
device_name.documented = device_syntax


def add_device_argument(parser) -> None:
    parser.add_argument(
        "--device", type=device_name, default="cpu", help="where the models run: cpu (default), cuda or cuda:N"
    )


def add_precision_argument(parser) -> None:
    from swam_pipeline.precision import PRECISIONS

    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default="auto",
        help="the denoiser's arithmetic: fp32, tf32 (TF32 matrix products on CUDA) or bf16 autocast (default auto: "
        "bf16 on CUDA, fp32 on the CPU)",
    )


def precision_setting(args, settings: dict) -> str:
    """--precision made concrete for --device, recorded in the stage's `settings` (its fingerprint) unless it is
    fp32, so that outputs from before the option stay up to date."""
    from swam_pipeline.precision import resolve_precision

    precision = resolve_precision(args.precision, args.device)
    if precision != "fp32":
        settings["precision"] = precision
    return precision


def add_sampling_arguments(parser) -> None:
    """The sampler's settings; each defaults to the checkpoint's (a distilled student plans in its own steps)."""
    from swam_pipeline.planner import (
        DEFAULT_NOISE_SCALE,
        DEFAULT_RANKING,
        DEFAULT_SAMPLER,
        DEFAULT_SAMPLES,
        DEFAULT_STEPS,
        DEFAULT_TIMESTEP_SPACING,
    )
    from swam_pipeline.sampling import RANKINGS, SAMPLERS, TIMESTEP_SPACINGS

    default = "default: the checkpoint's, {} unless it was distilled"
    parser.add_argument("--sampler", choices=SAMPLERS, help=default.format(DEFAULT_SAMPLER))
    parser.add_argument(
        "--steps", type=positive_int, help="sampling steps (" + default.format(DEFAULT_STEPS) + "; ddpm: all of them)"
    )
    parser.add_argument(
        "--timestep-spacing",
        choices=TIMESTEP_SPACINGS,
        help="where the sampler's steps fall in the training schedule ("
        + default.format(DEFAULT_TIMESTEP_SPACING)
        + ", chosen on val)",
    )
    parser.add_argument(
        "--noise-scale",
        type=non_negative_float,
        help="scale of the initial noise, the sampling temperature ("
        + default.format(DEFAULT_NOISE_SCALE)
        + ", chosen on val; 1 samples the model as the paper does)",
    )
    parser.add_argument(
        "--samples",
        type=positive_int,
        help="samples drawn per query in one batch, the plan picked by --ranking ("
        + default.format(DEFAULT_SAMPLES)
        + ")",
    )
    parser.add_argument(
        "--ranking",
        choices=RANKINGS,
        help="how the plan is picked among --samples: goal (predicted last frame nearest the goal) or medoid (path "
        "nearest the others') (" + default.format(DEFAULT_RANKING) + ")",
    )


def add_action_source_argument(parser) -> None:
    from swam_pipeline.planner import ACTION_SOURCES

    parser.add_argument(
        "--actions",
        dest="action_source",
        choices=ACTION_SOURCES,
        help="the plan's actions: VGAR's refinement of the final-layer tokens, or the diffusion's own (default: the "
        "checkpoint's, chosen on val after training; the diffusion's for a checkpoint without the choice)",
    )


def sampling_settings(args, checkpoint: pathlib.Path, ddpm_every_step: bool = True) -> dict:
    """The sampler settings a planning stage uses: what it was given over the checkpoint's own (`--sampler ddpm`
    without `--steps`: every training step, where `ddpm_every_step`)."""
    from swam_pipeline.planner import SAMPLING_KEYS, check_sampling, sampling_defaults

    given = {key: getattr(args, key, None) for key in SAMPLING_KEYS if getattr(args, key, None) is not None}
    if ddpm_every_step and given.get("sampler") == "ddpm" and "steps" not in given:
        given["steps"] = None
    check_sampling(given, "the sampling options")
    return {**sampling_defaults(checkpoint), **given}


def add_budget_argument(parser, default: str) -> None:
    parser.add_argument(
        "--budget-minutes",
        type=positive_float,
        help="wall-clock training budget instead of a step count; the count follows from the time of the first steps "
        f"(default: {default})",
    )


def budget_seconds(args) -> float | None:
    """--budget-minutes in seconds (None when not given; its type refuses anything but a finite positive number)."""
    return None if args.budget_minutes is None else 60.0 * args.budget_minutes


def add_stop_rule_arguments(parser) -> None:
    """The study's budget rule (swam_pipeline.budget.StopRule), the same options for every learned method."""
    rule = StopRule()
    group = parser.add_argument_group("the study's budget rule (docs/study.md)")
    group.add_argument(
        "--max-examples",
        type=positive_int,
        help="train to this many examples seen ((start, goal, path) triples in a loss) or until the val score stops "
        "improving, keeping the best check's weights (instead of the step count or --budget-minutes)",
    )
    group.add_argument(
        "--check-every", type=positive_int, default=rule.check_every, help="examples between val checks"
    )
    group.add_argument(
        "--patience",
        type=non_negative_int,
        default=rule.patience,
        help="val checks without a new best before training stops (0: to --max-examples)",
    )
    group.add_argument(
        "--check-queries", type=positive_int, default=rule.check_queries, help="val queries a check plans"
    )


def stop_rule_from_args(args) -> StopRule:
    """The rule of --max-examples (off without it); refused beside --steps or --budget-minutes."""
    if not args.max_examples:
        return StopRule()
    if args.steps is not None or args.budget_minutes is not None:
        raise InputError("--max-examples", "sets the step count itself: leave out --steps and --budget-minutes")
    return StopRule(args.max_examples, args.check_every, args.patience, args.check_queries)


def _number(kind, test, requirement: str):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {requirement}, not {text!r}") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"expected {requirement}, not {text!r}")
        return value

    parse.__name__ = requirement
    return parse


# argparse types: a bad count or rate is refused when the command line is read, before any work.
positive_int = _number(int, lambda v: v > 0, "a positive integer")
non_negative_int = _number(int, lambda v: v >= 0, "an integer >= 0")
finite_float = _number(float, math.isfinite, "a finite number")
positive_float = _number(float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0")
non_negative_float = _number(float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")


def goal_steps_argument(text: str) -> tuple[int, ...]:
    """--goal-steps: extra training goals, comma-separated frames ahead (2 to 64), or `none`."""
    if text.strip().lower() == "none":
        return ()
    try:
        steps = tuple(sorted({int(v) for v in text.split(",")}))
    except ValueError:
        steps = ()
    if not steps or any(not 2 <= s <= 64 for s in steps):
        raise argparse.ArgumentTypeError(f"expected comma-separated frame counts from 2 to 64, or none, not {text!r}")
    return steps


goal_steps_argument.__name__ = "frames ahead"


def key_value_overrides(pairs: list[str] | None) -> dict:
    """A config's overrides from `key=value` words (--set, --model): each value a Python literal, else the text."""
    values = {}
    for pair in pairs or []:
        key, _, text = pair.partition("=")
        try:
            values[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            values[key] = text
    return values


# Val episodes a fit reads (spread over the split): its choices and report read that many, however large the dataset.
MAX_VAL_EPISODES = 100


def add_max_val_episodes_argument(parser) -> None:
    parser.add_argument(
        "--max-val-episodes",
        type=positive_int,
        default=MAX_VAL_EPISODES,
        help=f"val episodes held in memory for the fit's choices and report, spread over the split (default "
        f"{MAX_VAL_EPISODES}: memory that does not grow with the dataset)",
    )


def max_val_setting(args, settings: dict) -> None:
    """--max-val-episodes in the stage's `settings` (its fingerprint) unless it is the default, so that the outputs of
    runs from before the option stay up to date."""
    if args.max_val_episodes != MAX_VAL_EPISODES:
        settings["max_val_episodes"] = args.max_val_episodes
