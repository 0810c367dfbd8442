"""swam train: 03_latents.mcap -> <run>/ckpt/, the SWAM checkpoint planning uses.

The checkpoint folder holds model/ (SWAMTransformer.from_pretrained), scheduler/ (DDPMScheduler, or
the noise schedule of the pretrained CogVideoX it started from), the optimizer state and
train_log.mcap (/train/step: every step's loss terms, learning rate and throughput;
/train/preview: decoded predictions beside the true frames). It is rewritten atomically every
--checkpoint-every steps; a killed run started again continues from it with the same data order
and random draws. Under torchrun the processes train data-parallel.
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import json
import os
import pathlib
import time

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from stages.arguments import (
    add_device_argument,
    add_budget_argument,
    goal_steps_argument,
    budget_seconds,
    non_negative_int,
    positive_float,
    positive_int,
)
from stages.progress import budget_progress, report
from stages.run_folder import (
    CHECKPOINT,
    WORLD_MODEL,
    LATENTS,
    TRAINING_LOG,
    VAE,
    fingerprint,
    folder_up_to_date,
    stamp_folder,
    read_run_file,
)
from swam_pipeline import channels
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, to_timestamp
from swam_pipeline.messages import compressed_image, encode_jpeg
from swam_pipeline.model import load_cogvideox_transformer, swam_from_cogvideox
from swam_pipeline.errors import InputError
from swam_pipeline.model.data import load_segments
from swam_pipeline.model.schedules import pretrained_noise_schedule
from swam_pipeline.model.init import check_latents_vae, cogvideox_config
from swam_pipeline.model.config import ACTION_TIMESTEP_SAMPLINGS
from swam_pipeline.model.lora import FROZEN_DTYPES
from swam_pipeline.model.transformer import CONDITION_TOKENS, FRAME_PRIORS, learned_position_frames
from swam_pipeline.planner import PLANNER_FILE, Planner
from swam_pipeline.atomic import atomic_write_text, output_lock
from swam_pipeline.datasets.splits import HeldOutSplitError
from swam_pipeline.evaluation import choose_action_source
from swam_pipeline.precision import make_deterministic
from swam_pipeline.model.training import (
    PRETRAINED_PRESETS,
    TRAIN_PRESETS,
    TrainConfig,
    TRAIN_REPORT_FILE,
    TRAINING_FORMAT,
    WORLD_MODEL_PRESETS,
    action_statistics,
    clean_estimate,
    noise_batch,
    StepRecord,
    build_model,
    make_scheduler,
    train,
)
from swam_pipeline.proto.swam.training_pb2 import TrainingStep

NAME = "train"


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
        "--episodes",
        type=_episode_patterns,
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
    return dataclasses.replace(config, **{k: v for k, v in overrides.items() if v is not None}, **flags)


def run(args: argparse.Namespace) -> int:
    checkpoint = args.ckpt or args.run_dir / (WORLD_MODEL if args.world_model else CHECKPOINT)
    if int(os.environ.get("RANK", "0")) != 0:
        return _run(args, checkpoint)
    with output_lock(checkpoint):  # a second `swam train` on this checkpoint would silently replace the first's
        return _run(args, checkpoint)


def _run(args: argparse.Namespace, checkpoint: pathlib.Path) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.deterministic:
        make_deterministic()
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    device = torch.device(args.device)
    if distributed and device.type == "cuda":
        # One GPU per process: torchrun's LOCAL_RANK picks it (every rank on cuda:0 otherwise).
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    if distributed and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    rank = dist.get_rank() if distributed else 0
    config = config_from_args(args)
    if config.bf16 and device.type == "cpu" and rank == 0:
        report(NAME, "warning: bf16 autocast on the CPU is much slower than float32 here (--no-bf16 turns it off)")
    latents_path = args.run_dir / LATENTS
    settings = {
        **dataclasses.asdict(config),
        "init_from": str(args.init_from) if args.init_from else None,
        "variable_length": args.variable_length,
        "format": TRAINING_FORMAT,
    }
    if args.episodes:
        settings["episodes"] = args.episodes
    if args.variable_length:
        # The condition loss pairs a horizon's actions with the goal they reach (before: with a longer segment's goal).
        settings["condition_goal"] = "horizon"
    for switch in (
        "use_condition_encoder",
        "frame_prior",
        "condition_to_frames",
        "pair_condition",
        "frame_loss_weight",
        "action_loss_weight",
        "action_regression_weight",
        "noise_schedule",
        "condition_tokens",
        "action_timestep_sampling",
        "tsr_on_diffusion",
        "token_budget",
        "fsdp",
        "lora_rank",
        "lora_alpha",
        "frozen_dtype",
        "longest_horizon",
    ):
        if settings[switch] == getattr(TrainConfig, switch):
            del settings[switch]  # at its default a switch leaves the fingerprint as it was before it existed
    digest = fingerprint(NAME, settings, [latents_path] + ([args.init_from] if args.init_from else []))
    current = not args.fresh and folder_up_to_date(checkpoint, digest)
    if current and _finished(checkpoint, config):
        report(NAME, f"{checkpoint} is up to date")
        if rank == 0 and config.use_vgar:
            _choose_action_source(checkpoint, latents_path, args.episodes, device)  # trained before the choice existed
        return 0

    latents_file = read_run_file(latents_path)
    latents_info = latents_file.metadata("swam.latents") or {}
    data = load_segments(latents_file)
    if args.episodes:
        data = _only_episodes(data, args.episodes, latents_path)
    lengths = data.lengths
    if len(lengths) > 1 and not args.variable_length:
        lengths = {min(lengths): lengths[min(lengths)]}
        data = _only_rows(data, lengths[min(lengths)])
    if args.variable_length:
        shortest = data.batch(lengths[min(lengths)][:1])["target_rgb"].shape[1]
        config = dataclasses.replace(config, rope_base_frames=shortest, longest_horizon=max(lengths) - 1)
    stats = action_statistics(data)
    if args.init_from and (positions := learned_position_frames(cogvideox_config(args.init_from))) is not None:
        frames = {data.batch(rows[:1])["target_rgb"].shape[1] for rows in data.lengths.values()}
        if frames != {positions}:  # refused before gigabytes of weights are loaded
            raise InputError(
                args.init_from,
                f"its learned positional embeddings (CogVideoX-5b-I2V) cover {positions} latent frames, and the "
                f"latent cache's segments have {', '.join(map(str, sorted(frames)))}: use CogVideoX-5b or -2b, whose "
                "positions fit any frame count",
            )
    if args.init_from and (note := check_latents_vae(args.init_from, latents_info, latents_path)) and rank == 0:
        report(NAME, f"warning: {note}")
    torch.manual_seed(config.seed)  # the modules CogVideoX lacks are drawn from the seed, whatever ran before
    initial = (
        swam_from_cogvideox(load_cogvideox_transformer(args.init_from), **config.model_kwargs(), **stats)
        if args.init_from
        else None
    )
    model = build_model(config, data.latent_shape[0], initial, stats).to(device)
    resume = current
    log = _TrainingLog(checkpoint / TRAINING_LOG if resume else None)
    # a sharded model (FSDP) runs only inside its root's forward: no previews
    previews = _Previews(args.vae or (args.run_dir / VAE), data, config) if rank == 0 and not config.fsdp else None

    planner_info = {
        "vae": str(pathlib.Path(latents_info.get("vae", args.run_dir / VAE)).resolve()),
        "metric_waypoint_spacing": float(data.spacing[0]),
        "latents": str(latents_path.resolve()),
    }
    spacings = sorted({round(float(s), 6) for s in data.spacing.tolist()})
    if len(spacings) > 1:
        # A mix of datasets: each plan's metric scale is its robot's (swam live --spacing), not the first dataset's.
        planner_info["metric_waypoint_spacings"] = spacings
    if args.episodes:
        planner_info["training_episodes"] = args.episodes
    if config.use_depth and not config.world_model:
        # The depth the model learns to read; the Planner estimates it from RGB with the same backend.
        planner_info |= {
            "depth_backend": latents_info.get("depth_backend") or None,
            "depth_weights": latents_info.get("depth_weights") or None,
        }

    def write_extras(folder: pathlib.Path, step: int) -> None:
        log.write(folder / TRAINING_LOG, previews.render(model, step) if previews else [])
        (folder / PLANNER_FILE).write_text(json.dumps(planner_info, indent=2))
        stamp_folder(folder, NAME, settings, digest)

    remaining = config.steps - log.last_step()
    with tqdm(
        total=config.steps, initial=config.steps - remaining, desc="train", unit="step", disable=rank != 0
    ) as bar:

        def on_step(record: StepRecord) -> None:
            log.add(record)
            bar.update(1)
            bar.set_postfix(loss=f"{record.losses['total']:.4f}", lr=f"{record.learning_rate:.1e}")

        train(
            model,
            data,
            config,
            checkpoint,
            resume=resume,
            on_step=on_step,
            write_extras=write_extras,
            on_budget=budget_progress(bar, NAME, config.budget_s),
        )
    if rank == 0:
        trained = json.loads((checkpoint / TRAIN_REPORT_FILE).read_text())
        report(
            NAME,
            f"wrote {checkpoint}: {trained['steps']} steps of {config.batch_size} on {len(data)} training segments in "
            f"{trained['seconds']:.0f} s; "
            f"final loss {log.final_loss():.4f}",
        )
        if config.use_vgar:
            _choose_action_source(checkpoint, latents_path, args.episodes, device)
    if distributed:
        dist.destroy_process_group()
    return 0


def _choose_action_source(
    checkpoint: pathlib.Path, latents_path: pathlib.Path, episodes: list[str] | None, device: torch.device
) -> None:
    """Records in planner.json's "sampling" which actions the checkpoint plans with, VGAR's or the diffusion's own,
    chosen on the val queries of the episodes it was trained on (the stages that plan default to it)."""
    info_path = checkpoint / PLANNER_FILE
    info = json.loads(info_path.read_text())
    if "action_source" in (info.get("sampling") or {}):
        return
    try:
        val = load_segments(read_run_file(latents_path), "val")
    except HeldOutSplitError:
        return
    if episodes:
        try:
            val = _only_episodes(val, episodes, latents_path)
        except InputError:
            val = None
    if val is None or not len(val):
        report(NAME, f"no val queries of its episodes in {latents_path}: {checkpoint} plans with the diffusion's")
        return
    planner = Planner.from_pretrained(checkpoint, device=str(device))
    with torch.no_grad():
        choice = choose_action_source(planner, val)
    info["sampling"] = {**(info.get("sampling") or {}), "action_source": choice["action_source"]}
    info["action_source_choice"] = {"val_ate": choice["val_ate"], "val_queries": choice["val_queries"]}
    atomic_write_text(info_path, json.dumps(info, indent=2))
    report(
        NAME,
        f"plans with {choice['action_source']}'s actions (val ATE on {choice['val_queries']} queries: "
        + ", ".join(f"{source} {value:.3f}" for source, value in choice["val_ate"].items())
        + ")",
    )


def _episode_patterns(text: str) -> list[str]:
    patterns = [p.strip() for p in text.split(",") if p.strip()]
    if not patterns:
        raise argparse.ArgumentTypeError("give at least one episode name pattern")
    return patterns


def _only_episodes(data, patterns: list[str], latents_path: pathlib.Path):
    """The segments of the episodes matching `patterns`; refused when none match."""
    rows = [
        i for i, segment in enumerate(data.segments) if any(fnmatch.fnmatchcase(segment.episode, p) for p in patterns)
    ]
    if not rows:
        names = sorted({segment.episode for segment in data.segments})
        raise InputError(
            latents_path,
            f"no training episode matches --episodes {','.join(patterns)} (its episodes: {', '.join(names[:3])}"
            f"{', ...' if len(names) > 3 else ''})",
        )
    return _only_rows(data, torch.tensor(rows))


def _only_rows(data, rows):
    """The segments at `rows` (the fixed-length part of a variable-length cache, some episodes)."""
    keep = rows.tolist()
    pick = lambda items: [items[r] for r in keep] if items is not None else None
    return dataclasses.replace(
        data,
        ids=pick(data.ids),
        frames=pick(data.frames),
        actions=pick(data.actions),
        goal_position=data.goal_position[rows],
        spacing=data.spacing[rows],
        rgb_clips=pick(data.rgb_clips),
        depth_clips=pick(data.depth_clips),
        start_stamps=pick(data.start_stamps),
        segments=pick(data.segments),
        frame_stamps=pick(data.frame_stamps),
    )


def _finished(checkpoint: pathlib.Path, config) -> bool:
    """The checkpoint (whose stamp matched this configuration) has all its steps."""
    from swam_pipeline.model.training import STATE_FILE

    try:
        state = torch.load(checkpoint / STATE_FILE, weights_only=True, map_location="cpu")
        return int(state["step"]) >= int(state.get("total_steps", config.steps))
    except (OSError, KeyError, RuntimeError):
        return False


class _TrainingLog:
    """Step records kept in memory and written whole into each checkpoint (so a resumed run keeps its history)."""

    def __init__(self, previous: pathlib.Path | None):
        self.steps: list[tuple[int, TrainingStep]] = []
        self.previews: list[tuple[int, object]] = []
        if previous is not None and previous.is_file():
            reader = ChannelReader(previous)
            self.steps = [(r.log_time_ns, r.message) for r in reader.messages([channels.TRAINING_STEP.topic])]
            self.previews = [(r.log_time_ns, r.message) for r in reader.messages([channels.TRAINING_PREVIEW.topic])]

    def last_step(self) -> int:
        return self.steps[-1][1].step + 1 if self.steps else 0

    def final_loss(self) -> float:
        return self.steps[-1][1].loss if self.steps else float("nan")

    def add(self, record: StepRecord) -> None:
        # A resumed run repeats the steps after its checkpoint: keep the newer record.
        while self.steps and self.steps[-1][1].step >= record.step:
            self.steps.pop()
        now = time.time_ns()
        losses = record.losses
        self.steps.append(
            (
                now,
                TrainingStep(
                    timestamp=to_timestamp(now),
                    step=record.step,
                    loss=losses["total"],
                    loss_rgb=losses["rgb"],
                    loss_depth=losses["depth"],
                    loss_actions=losses["actions"],
                    loss_vgar=losses["vgar"],
                    loss_tsr=losses["tsr"],
                    loss_condition=losses.get("condition", 0.0),
                    learning_rate=record.learning_rate,
                    samples_per_second=record.samples_per_second,
                    grad_norm=record.grad_norm,
                ),
            )
        )

    def write(self, path: pathlib.Path, new_previews: list) -> None:
        self.previews.extend(new_previews)
        with ChannelWriter(path) as writer:
            for time_ns, message in self.steps:
                writer.write(channels.TRAINING_STEP, message, time_ns)
            for time_ns, message in self.previews:
                writer.write(channels.TRAINING_PREVIEW, message, time_ns)


class _Previews:
    """One-step x0 estimates of two fixed training segments at t = T/2, decoded: true frames above, predicted below."""

    def __init__(self, vae_dir: pathlib.Path, data, config):
        from swam_pipeline.vae import load_vae

        self.vae = load_vae(vae_dir) if (vae_dir / "config.json").is_file() else None
        self.data, self.config = data, config
        self.scheduler = make_scheduler(config)

    @torch.no_grad()
    def render(self, model, step: int) -> list:
        if self.vae is None or self.data.rgb_clips is not None:
            return []
        from swam_pipeline.vae import decode, tensor_to_rgb

        rows = self.data.lengths[min(self.data.lengths)]
        batch = self.data.batch(rows[torch.tensor([0, len(rows) // 2])], model.device)
        t = torch.full((2,), self.scheduler.config.num_train_timesteps // 2)
        noised = noise_batch(
            model,
            self.scheduler,
            batch,
            t,
            torch.Generator().manual_seed(0),
            self.config.use_depth,
            self.config.world_model,
        )
        was_training = model.training
        model.eval()
        out = model(**noised.inputs)
        model.train(was_training)
        estimate = noised.latents("rgb", clean_estimate(self.scheduler, noised.inputs["noisy_rgb"], out.rgb, t))
        shown = []
        for sample in range(2):
            true = tensor_to_rgb(decode(self.vae, batch["target_rgb"][sample : sample + 1].flatten(0, 1)[:, None]))[
                :, 0
            ]
            predicted = tensor_to_rgb(decode(self.vae, estimate[sample : sample + 1].flatten(0, 1)[:, None]))[:, 0]
            shown.append(
                np.concatenate([np.concatenate(list(true), axis=1), np.concatenate(list(predicted), axis=1)], axis=0)
            )
        now = time.time_ns()
        return [
            (
                now,
                compressed_image(now, f"preview_step_{step}", encode_jpeg(np.concatenate(shown, axis=0), 90), "jpeg"),
            )
        ]
