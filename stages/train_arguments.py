"""`swam train`'s options and the training configuration they make from a preset (one TrainConfig per run)."""

from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib


from stages.arguments import (
    add_device_argument,
    add_budget_argument,
    add_stop_rule_arguments,
    stop_rule_from_args,
    goal_steps_argument,
    budget_seconds,
    non_negative_int,
    positive_float,
    positive_int,
)
from swam_pipeline.errors import InputError
from swam_pipeline.model.schedules import pretrained_noise_schedule
from swam_pipeline.model.config import ACTION_TIMESTEP_SAMPLINGS
from swam_pipeline.model.lora import FROZEN_DTYPES
from swam_pipeline.model.transformer import CONDITION_TOKENS, FRAME_PRIORS
from swam_pipeline.model.training import (
    PRETRAINED_PRESETS,
    TRAIN_PRESETS,
    WORLD_MODEL_PRESETS,
)


def episode_patterns(text: str) -> list[str]:
    patterns = [p.strip() for p in text.split(",") if p.strip()]
    if not patterns:
        raise argparse.ArgumentTypeError("give at least one episode name pattern")
    return patterns


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 03_latents.mcap")
    parser.add_argument(
        "--preset",
        choices=sorted(TRAIN_PRESETS),
        help="how to train: micro (tests), tiny (the default pipeline) or cogvideox (the paper's fine-tuning recipe; "
        "the default with --init-from)",
    )
    parser.add_argument("--ckpt", type=pathlib.Path, help="checkpoint folder (default: <run-dir>/ckpt)")
    parser.add_argument("--steps", type=positive_int, help="training steps (default: the preset's)")
    add_budget_argument(parser, "none: the preset's step count, swam_pipeline.budget.PRESET_STEPS")
    add_stop_rule_arguments(parser)
    parser.add_argument(
        "--goal-steps",
        type=goal_steps_argument,
        help="the condition loss's extra goals besides the segments' own, comma-separated frames ahead (the latent "
        "cache's rescaled goals), or none (default: the preset's)",
    )
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        help="training seed: batches, noise and initial weights (default 0; `make seeds` trains 0, 1, 2)",
    )
    parser.add_argument("--batch-size", type=positive_int, help="global batch size (split over torchrun's processes)")
    parser.add_argument("--learning-rate", type=positive_float)
    parser.add_argument(
        "--condition-batch-size",
        type=non_negative_int,
        help="extra (start, goal, path) pairs a step for the condition loss alone (default: the preset's)",
    )
    parser.add_argument(
        "--action-loss-weight", type=positive_float, help="weight of the actions' diffusion loss (default: 1)"
    )
    parser.add_argument(
        "--init-from", type=pathlib.Path, help="a pretrained CogVideoX transformer folder (diffusers layout)"
    )
    parser.add_argument("--no-depth", action="store_true", help="ablation: no depth streams")
    parser.add_argument("--no-tsr", action="store_true", help="ablation: no trajectory-scale regularisation")
    parser.add_argument(
        "--prediction-type", choices=["epsilon", "v_prediction"], help="diffusion target (default: the preset's)"
    )
    parser.add_argument("--no-vgar", action="store_true", help="ablation: no visual-guided action refinement")
    parser.add_argument(
        "--no-condition-encoder",
        action="store_true",
        help="ablation: no ConditionEncoder beside the transformer (the action tokens read start and goal through the "
        "transformer alone)",
    )
    parser.add_argument(
        "--no-frame-loss",
        action="store_true",
        help="ablation: the frames' (RGB and depth) losses off, the same model and inputs: no world modelling",
    )
    parser.add_argument(
        "--frame-prior",
        choices=FRAME_PRIORS,
        help="what the frames are diffused relative to: none (the latents) or blend (their residual from the blend of "
        "start and "
        "goal latents; default: the preset's)",
    )
    parser.add_argument(
        "--pair-condition", action="store_true", help="every frame slot also carries the start and goal latents"
    )
    parser.add_argument(
        "--condition-tokens",
        choices=CONDITION_TOKENS,
        help="start and goal also enter the action stream as clean tokens the action tokens attend to: patches (of "
        "both latents) or encoder (the condition encoder's feature map, its vector no longer added; default: the "
        "preset's)",
    )
    parser.add_argument(
        "--action-timesteps",
        choices=ACTION_TIMESTEP_SAMPLINGS,
        help="the actions' noise level in training: shared (the frames'), uniform or high (drawn apart from the "
        "frames', half of them in the top 30%% of the schedule; default: the preset's)",
    )
    parser.add_argument(
        "--condition-to-frames",
        action="store_true",
        help="the condition encoder's vector also modulates the frame tokens",
    )
    parser.add_argument(
        "--vgar-into-backbone",
        action="store_true",
        help="let VGAR's loss train the backbone's final-layer tokens too (the paper's wording; measured worse at "
        "tiny)",
    )
    parser.add_argument(
        "--tsr-on-diffusion",
        action="store_true",
        help="TSR also on the diffusion's x0 estimate of the actions, so it trains the backbone (the paper's loss), "
        "not only on VGAR's output",
    )
    parser.add_argument(
        "--world-model",
        action="store_true",
        help="train the nwm_nomad baselines' action-conditioned world model instead (RGB frames from the start frame "
        "and the "
        "clean actions; no goal, depth, TSR or VGAR) into <run-dir>/world_model",
    )
    parser.add_argument(
        "--variable-length",
        action="store_true",
        help="train on all segment lengths of the cache (swam latents --segment-lengths 9,17,33,65) with RoPE "
        "position interpolation",
    )
    parser.add_argument(
        "--token-budget",
        type=positive_int,
        help="with --variable-length: visual and action tokens per step, each length's batch as many segments as fit "
        "(default: the tokens of --batch-size segments of the shortest length)",
    )
    parser.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        help="bf16 autocast (GPUs; much slower on CPUs without bf16 units; default: the preset's, on for cogvideox)",
    )
    parser.add_argument(
        "--gradient-checkpointing",
        action=argparse.BooleanOptionalAction,
        help="recompute each block in the backward pass (default: the preset's, on for cogvideox)",
    )
    parser.add_argument(
        "--lora-rank",
        type=positive_int,
        help="with --init-from: train LoRA adapters of this rank on the pretrained blocks (peft), the rest of the "
        "backbone frozen, SWAM's own modules in full (docs/training.md)",
    )
    parser.add_argument(
        "--lora-alpha", type=positive_float, help="the adapters' scale is alpha / rank (default: rank)"
    )
    parser.add_argument(
        "--frozen-dtype",
        choices=FROZEN_DTYPES,
        help="dtype of the frozen pretrained weights under --lora-rank (bfloat16 halves them on a GPU; default: "
        "float32)",
    )
    parser.add_argument(
        "--fsdp",
        action="store_true",
        help="under torchrun: shard weights, gradients and Adam state over the processes (FSDP2, bf16 parameters) "
        "for full fine-tuning of a model that does not fit one GPU",
    )
    parser.add_argument(
        "--deterministic",
        action="store_true",
        help="deterministic GPU kernels where PyTorch has them, a warning for each op without (slower; for bitwise "
        "resumption on CUDA: docs/training.md)",
    )
    parser.add_argument("--checkpoint-every", type=positive_int)
    parser.add_argument(
        "--vae", type=pathlib.Path, help="VAE for the preview images (default: <run-dir>/vae when present)"
    )
    add_device_argument(parser)
    parser.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument(
        "--data-workers",
        type=non_negative_int,
        default=0,
        help="processes reading the next steps' batches from the latent store while a step trains (0: none, the "
        "default on a CPU, whose cores train; 2-4 a GPU; the batches are the same either way)",
    )
    parser.add_argument(
        "--episodes",
        type=episode_patterns,
        help="train only on the episodes whose names match one of these comma-separated shell patterns "
        "(e.g. 'outdoor_*,sidewalk_*': a part of a mix)",
    )
    parser.add_argument(
        "--fresh", action="store_true", help="start from scratch even when a checkpoint of this configuration exists"
    )


def preset_name(args: argparse.Namespace) -> str:
    """--preset, else cogvideox with --init-from and tiny without."""
    name = args.preset or ("cogvideox" if args.init_from else "tiny")
    if name in PRETRAINED_PRESETS and not args.init_from:
        raise InputError(f"--preset {name}", "fine-tunes a pretrained CogVideoX: give --init-from DIR")
    return name


def config_from_args(args: argparse.Namespace):
    name = preset_name(args)
    config = (WORLD_MODEL_PRESETS if args.world_model else TRAIN_PRESETS)[name]
    # the paper's batch of 1 is one segment per process under torchrun
    world = int(os.environ.get("WORLD_SIZE", "1"))
    overrides = {
        "steps": args.steps,
        "batch_size": args.batch_size or (world if name in PRETRAINED_PRESETS else None),
        "condition_batch_size": args.condition_batch_size,
        "action_loss_weight": args.action_loss_weight,
        "token_budget": args.token_budget,
        "learning_rate": args.learning_rate,
        "checkpoint_every": args.checkpoint_every,
        "prediction_type": args.prediction_type,
        "seed": args.seed,
    }
    if (budget := budget_seconds(args)) is not None:
        overrides["budget_s"] = budget
    elif args.steps is not None:
        overrides["budget_s"] = 0.0
    flags = {}
    for name in ("bf16", "gradient_checkpointing", "fsdp", "lora_rank", "lora_alpha", "frozen_dtype"):
        if getattr(args, name) is not None:
            flags[name] = getattr(args, name)
    if (args.lora_alpha or args.frozen_dtype) and not args.lora_rank:
        raise InputError("--lora-alpha/--frozen-dtype", "apply to LoRA fine-tuning: give --lora-rank")
    if not args.world_model:
        flags.update(
            use_depth=not args.no_depth,
            use_tsr=not args.no_tsr,
            use_vgar=not args.no_vgar,
            use_condition_encoder=not args.no_condition_encoder,
        )
        if args.vgar_into_backbone:
            flags["vgar_stop_gradient"] = False
        if args.tsr_on_diffusion:
            flags["tsr_on_diffusion"] = True
        if args.no_frame_loss:
            flags["frame_loss_weight"] = 0.0
        if args.frame_prior:
            flags["frame_prior"] = args.frame_prior
        if args.condition_tokens:
            flags["condition_tokens"] = args.condition_tokens
        if args.goal_steps is not None:
            flags["condition_goal_steps"] = args.goal_steps
        if args.action_timesteps:
            flags["action_timestep_sampling"] = args.action_timesteps
        flags.update({name: True for name in ("pair_condition", "condition_to_frames") if getattr(args, name)})
    if args.init_from and (schedule := pretrained_noise_schedule(args.init_from)) is not None:
        if args.prediction_type and args.prediction_type != schedule.get("prediction_type", "epsilon"):
            raise InputError(
                f"--prediction-type {args.prediction_type}",
                f"{args.init_from} was trained with {schedule.get('prediction_type', 'epsilon')}: its noise schedule "
                "is kept",
            )
        flags.update(
            noise_schedule=schedule,
            prediction_type=schedule.get("prediction_type", "epsilon"),
            num_train_timesteps=schedule.get("num_train_timesteps", 1000),
        )
        overrides["prediction_type"] = None
    config = dataclasses.replace(config, **{k: v for k, v in overrides.items() if v is not None}, **flags)
    if (rule := stop_rule_from_args(args)).active:
        config = dataclasses.replace(config, stop_rule=rule, steps=rule.steps(config.examples_per_step), budget_s=0.0)
    return config
