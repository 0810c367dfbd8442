"""Training SWAM: the joint DDPM objective, TSR, checkpoints that resume exactly, data parallelism.

Objective (the paper's Sec. 3.4): the DDPM objective, epsilon or v prediction, on everything
diffused (RGB latents, depth latents, actions; each modality's mean squared error, summed, so that
16 action numbers weigh as much as thousands of latent numbers), plus lambda_TSR * ||p_hat_N - p_G||
/ N, where p_hat_N sums the x0 estimates of the actions in waypoint units and p_G is the true goal
position. With VGAR, its action head regresses the clean actions from the final-layer tokens
(detached by default: `vgar_stop_gradient`), and its output is the x0 estimate TSR sees.

Exact resumption: the batch of step s and every random draw in it come from generators seeded
by (seed, s), so a run killed after its last checkpoint and restarted repeats the same steps.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import functools
import json
import math
import pathlib
import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np
import torch
import torch.distributed as dist
from diffusers import DDPMScheduler
from safetensors.torch import load_file, save_file

from swam_pipeline.atomic import atomic_folder, recover_folder
from swam_pipeline.budget import StepBudget, ValCurve, counted_step, training_cost, warmup_cosine
from swam_pipeline.datasets.actions import ACTION_MAX, ACTION_MIN
from swam_pipeline.errors import InputError, TrainingDiverged, check_finite_step
from swam_pipeline.model.config import PREDICTION_TYPES, TrainConfig
from swam_pipeline.model.data import LatentSegments
from swam_pipeline.model.lora import (
    LORA_STATE_FILE,
    add_lora,
    has_lora,
    load_trainable_state,
    save_merged,
    trainable_state,
)
from swam_pipeline.model.schedules import scheduler_from_config
from swam_pipeline.model.presets import PRETRAINED_PRESETS, TRAIN_PRESETS, WORLD_MODEL_PRESETS  # noqa: F401  (re-exported beside train())
from swam_pipeline.model.transformer import SWAMTransformer

MODEL_DIR, SCHEDULER_DIR, STATE_FILE, CONFIG_FILE = "model", "scheduler", "training_state.pt", "train_config.json"
# A step's FLOPs and the study rule's val checks (TrainingProgress), and the best check's weights until training ends.
PROGRESS_FILE, BEST_WEIGHTS_FILE = "train_progress.json", "best_weights.safetensors"
# What the training cost: steps, samples seen, wall seconds, the budget (the report's run.training.<method>).
TRAIN_REPORT_FILE = "train_report.json"
# Part of every checkpoint's fingerprint: raise it when training changes what a checkpoint means,
# so that `swam train` re-runs instead of calling an old checkpoint up to date.
# 2: actions diffused standardised; 3: the condition encoder feeds the action tokens; 4: VGAR on detached tokens;
# 5: wall-clock budgets, and the val split held out of training.
TRAINING_FORMAT = 5


def make_scheduler(config: TrainConfig):
    """The training scheduler: the pretrained model's (config.noise_schedule) or the DDPM schedule of the config."""
    if config.noise_schedule:
        return scheduler_from_config(config.noise_schedule)
    if config.prediction_type not in PREDICTION_TYPES:
        raise InputError(f"prediction type {config.prediction_type}", f"choose one of {', '.join(PREDICTION_TYPES)}")
    return DDPMScheduler(
        num_train_timesteps=config.num_train_timesteps,
        beta_schedule=config.beta_schedule,
        prediction_type=config.prediction_type,
        clip_sample=False,
    )


def unnormalize(actions: torch.Tensor) -> torch.Tensor:
    low = torch.as_tensor(ACTION_MIN, dtype=actions.dtype, device=actions.device)
    high = torch.as_tensor(ACTION_MAX, dtype=actions.dtype, device=actions.device)
    return (actions + 1.0) / 2.0 * (high - low) + low


def clean_estimate(
    scheduler: DDPMScheduler, noisy: torch.Tensor, prediction: torch.Tensor, timesteps: torch.Tensor
) -> torch.Tensor:
    """The clean sample the model's prediction implies, per batch element:
    epsilon: (x_t - sqrt(1 - a_t) eps) / sqrt(a_t); v: sqrt(a_t) x_t - sqrt(1 - a_t) v. In float32 (float64 for
    float64 inputs): CogVideoX's schedulers keep alphas_cumprod in float64, which would promote a GPU batch to it."""
    dtype = torch.float64 if noisy.dtype == torch.float64 else torch.float32
    alpha_bar = scheduler.alphas_cumprod.to(noisy.device, dtype)[timesteps].reshape(-1, *([1] * (noisy.dim() - 1)))
    if scheduler.config.prediction_type == "v_prediction":
        return alpha_bar.sqrt() * noisy - (1 - alpha_bar).sqrt() * prediction
    return (noisy - (1 - alpha_bar).sqrt() * prediction) / alpha_bar.sqrt()


def diffusion_target(
    scheduler: DDPMScheduler, clean: torch.Tensor, noise: torch.Tensor, timesteps: torch.Tensor
) -> torch.Tensor:
    """What the model is trained to predict: the noise, or the velocity sqrt(a_t) eps - sqrt(1 - a_t) x_0."""
    if scheduler.config.prediction_type == "v_prediction":
        return scheduler.get_velocity(clean, noise, timesteps)
    return noise


def trajectory_scale_loss(clean_actions: torch.Tensor, goal_position: torch.Tensor) -> torch.Tensor:
    """||sum_n a_n - p_G|| / N in waypoint units, averaged over the batch."""
    endpoint = unnormalize(clean_actions).sum(dim=1)
    return (endpoint - goal_position).norm(dim=-1).mean() / clean_actions.shape[1]


@dataclass
class Noised:
    """One forward pass's inputs, drawn for a batch at `timesteps`, and what they were made from.

    clean["rgb"] and clean["depth"] are what is diffused: the latents, or their residual from the model's frame prior
    (prior[...]; None without one). Actions are standardised; a world model's are given clean."""

    timesteps: torch.Tensor
    inputs: dict[str, torch.Tensor | None]  # the model's keyword arguments
    clean: dict[str, torch.Tensor | None]  # rgb, depth, actions
    noise: dict[str, torch.Tensor | None]
    prior: dict[str, torch.Tensor | None]
    action_timesteps: torch.Tensor | None = None  # the actions' own, where they are noised apart from the frames

    def latents(self, name: str, diffused: torch.Tensor) -> torch.Tensor:
        """A clean estimate of the diffused `name` ("rgb", "depth") as latents, the prior added back."""
        return diffused if self.prior[name] is None else diffused + self.prior[name]


def noise_batch(
    model: SWAMTransformer,
    scheduler: DDPMScheduler,
    batch: dict,
    timesteps: torch.Tensor,
    generator: torch.Generator,
    use_depth: bool,
    world_model: bool = False,
    action_timesteps: torch.Tensor | None = None,
) -> Noised:
    """Noise a batch of segments at `timesteps` (the actions at `action_timesteps` where given) as training does (the
    random draws in a fixed order, from `generator`, a CPU generator: the same draws on every device, moved to the
    batch's)."""
    frames, device = batch["target_rgb"].shape[1], batch["target_rgb"].device
    timesteps = timesteps.to(device)
    own_timesteps = action_timesteps is not None
    action_timesteps = action_timesteps.to(device) if own_timesteps else timesteps
    draw = lambda shape: torch.randn(shape, generator=generator).to(device)
    goal = None if world_model else batch["goal_rgb"]
    prior = {"rgb": model.frame_prior(batch["start_rgb"], goal, frames), "depth": None}
    clean = {
        "rgb": batch["target_rgb"] if prior["rgb"] is None else batch["target_rgb"] - prior["rgb"],
        "depth": None,
        "actions": model.standardize_actions(batch["actions"]),
    }
    noise = {
        "rgb": draw(batch["target_rgb"].shape),
        "actions": draw(batch["actions"].shape),
        "depth": None,
    }
    inputs = {
        "noisy_rgb": scheduler.add_noise(clean["rgb"], noise["rgb"], timesteps),
        "rgb_condition": model.conditions(
            batch["start_rgb"], torch.zeros_like(batch["goal_rgb"]) if world_model else batch["goal_rgb"], frames
        ),
        "noisy_actions": clean["actions"]
        if world_model
        else scheduler.add_noise(clean["actions"], noise["actions"], action_timesteps),
        "timestep": timesteps,
        **({"action_timestep": action_timesteps} if own_timesteps else {}),
        "noisy_depth": None,
        "depth_condition": None,
    }
    if use_depth:
        noise["depth"] = draw(batch["target_depth"].shape)
        prior["depth"] = model.frame_prior(batch["start_depth"], batch["goal_depth"], frames)
        clean["depth"] = batch["target_depth"] if prior["depth"] is None else batch["target_depth"] - prior["depth"]
        inputs["noisy_depth"] = scheduler.add_noise(clean["depth"], noise["depth"], timesteps)
        inputs["depth_condition"] = model.conditions(batch["start_depth"], batch["goal_depth"], frames)
    return Noised(timesteps, inputs, clean, noise, prior, action_timesteps)


def regress_from_conditions(
    model: SWAMTransformer,
    scheduler: DDPMScheduler,
    ends: dict,
    generator: torch.Generator,
    slots: int = 2,
    noisy_frames: bool = True,
) -> torch.Tensor:
    """The transformer's own estimate [B, N, 2] of the clean standardised actions at t = T from start and goal
    latents alone (`LatentSegments.ends`): every frame slot and every action pure noise, start and goal in the first
    and last of `slots` condition slots. It is the planner's first denoising step on fewer frames: two slots cost a
    quarter of the planner's visual tokens. `noisy_frames=False`: zeros in the noisy frames' channels instead (a
    probe without that distraction; bench/bench_action_pathway.py)."""
    size, device = ends["start_rgb"].shape[0], ends["start_rgb"].device
    use_depth = model.config.use_depth
    rgb_condition = model.conditions(ends["start_rgb"], ends["goal_rgb"], slots)
    depth_condition = model.conditions(ends["start_depth"], ends["goal_depth"], slots) if use_depth else None
    draw = lambda shape: torch.randn(shape, generator=generator).to(device)  # noqa: E731
    noisy_actions = draw((size, ends["actions"].shape[1], model.config.action_dim))
    frames = (lambda like: draw(like.shape)) if noisy_frames else torch.zeros_like
    timesteps = torch.full((size,), scheduler.config.num_train_timesteps - 1, dtype=torch.long, device=device)
    out = model(
        noisy_rgb=frames(rgb_condition),
        rgb_condition=rgb_condition,
        noisy_actions=noisy_actions,
        timestep=timesteps,
        noisy_depth=frames(depth_condition) if use_depth else None,
        depth_condition=depth_condition,
    )
    return clean_estimate(scheduler, noisy_actions, out.actions.float(), timesteps)


def compute_losses(
    model: SWAMTransformer, scheduler: DDPMScheduler, batch: dict, config: TrainConfig, generator: torch.Generator
) -> dict[str, torch.Tensor]:
    size, device = batch["target_rgb"].shape[0], batch["target_rgb"].device
    timesteps = torch.randint(0, scheduler.config.num_train_timesteps, (size,), generator=generator).to(device)
    action_timesteps = draw_action_timesteps(config, scheduler.config.num_train_timesteps, size, generator)
    noised = noise_batch(
        model, scheduler, batch, timesteps, generator, config.use_depth, config.world_model, action_timesteps
    )
    action_t = noised.action_timesteps
    actions, noisy_actions = noised.clean["actions"], noised.inputs["noisy_actions"]
    zero = torch.zeros((), device=device)
    with bf16_autocast(device, config.bf16):
        out = model(**noised.inputs)
        refined = None
        if config.use_vgar:
            action_tokens, visual_tokens = out.action_tokens, out.visual_tokens
            if config.vgar_stop_gradient:
                action_tokens, visual_tokens = action_tokens.detach(), visual_tokens.detach()
            refined = model.refine_actions(action_tokens, visual_tokens)
    mse = torch.nn.functional.mse_loss
    target = functools.partial(diffusion_target, scheduler, timesteps=timesteps)
    losses = {"rgb": mse(out.rgb.float(), target(noised.clean["rgb"], noised.noise["rgb"]))}
    losses["actions"] = (
        zero
        if config.world_model
        else mse(out.actions.float(), diffusion_target(scheduler, actions, noised.noise["actions"], action_t))
    )
    losses["depth"] = (
        mse(out.depth.float(), target(noised.clean["depth"], noised.noise["depth"])) if config.use_depth else zero
    )
    losses["vgar"] = mse(refined.float(), actions) if refined is not None else zero
    if config.use_tsr:
        estimates = [] if refined is None else [refined.float()]
        if refined is None or config.tsr_on_diffusion:
            estimates.append(clean_estimate(scheduler, noisy_actions, out.actions.float(), action_t))
        losses["tsr"] = sum(
            trajectory_scale_loss(model.unstandardize_actions(clean).clamp(-1.0, 1.0), batch["goal_position"])
            for clean in estimates
        )
    else:
        losses["tsr"] = zero
    losses["condition"] = zero
    extra = batch.get("condition_batch")
    if config.condition_loss_weight and out.condition is not None:
        # A horizon's actions with the goal they reach: a longer segment's goal lies beyond them.
        vectors, targets = [], []
        if actions.shape[1] == model.config.horizon:
            vectors, targets = [out.condition[:, 0].float()], [actions]
        if extra is not None and extra["actions"].shape[1] == model.config.horizon:
            encoded = model.encode_conditions(
                extra["start_rgb"], extra["goal_rgb"], extra["start_depth"], extra["goal_depth"]
            )
            vectors.append(encoded[:, 0].float())
            targets.append(model.standardize_actions(extra["actions"]))
        if vectors:
            targets = torch.cat(targets)
            losses["condition"] = mse(model.condition_head(torch.cat(vectors)).view(targets.shape), targets)
    losses["regression"] = zero
    if config.action_regression_weight and extra is not None and extra["actions"].shape[1] == model.config.horizon:
        with bf16_autocast(device, config.bf16):
            regressed = regress_from_conditions(model, scheduler, extra, generator)
        losses["regression"] = mse(regressed.float(), model.standardize_actions(extra["actions"]))
    losses["total"] = (
        config.frame_loss_weight * (losses["rgb"] + losses["depth"])
        + config.action_loss_weight * losses["actions"]
        + losses["vgar"]
        + config.lambda_tsr * losses["tsr"]
        + config.condition_loss_weight * losses["condition"]
        + config.action_regression_weight * losses["regression"]
    )
    return losses


def condition_rows(data: LatentSegments, goal_steps: tuple[int, ...], horizon: int) -> torch.Tensor:
    """The condition pairs the extra segments are drawn from (LatentSegments.condition_rows); a cache without the
    rescaled goals the config asks for is refused with what to run."""
    try:
        return data.condition_rows(tuple(goal_steps), horizon)
    except ValueError as error:
        raise InputError(f"condition_goal_steps {list(goal_steps)}", str(error)) from None


def draw_action_timesteps(
    config: TrainConfig, num_timesteps: int, size: int, generator: torch.Generator
) -> torch.Tensor | None:
    """The actions' own timesteps [size] under `config.action_timestep_sampling`; None: they share the frames'."""
    if config.action_timestep_sampling == "shared" or config.world_model:
        return None
    uniform = torch.randint(0, num_timesteps, (size,), generator=generator)
    if config.action_timestep_sampling == "uniform":
        return uniform
    high = torch.randint(int(0.7 * num_timesteps), num_timesteps, (size,), generator=generator)
    return torch.where(torch.rand(size, generator=generator) < 0.5, high, uniform)


def bf16_autocast(device: torch.device, enabled: bool):
    """bf16 autocast on `device` when enabled (GPUs: much slower on CPUs without bf16 units), else nothing."""
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16) if enabled else contextlib.nullcontext()


def step_generator(seed: int, step: int, rank: int) -> torch.Generator:
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, step, rank]).generate_state(1)[0]))


def segment_tokens(data: LatentSegments, patch_size: int) -> dict[int, int]:
    """The visual (target latent frames x patches) and action tokens of a segment of each length of `data`."""
    _, height, width = data.latent_shape
    patches = (height // patch_size) * (width // patch_size)
    tokens = {}
    for length, rows in data.lengths.items():
        one = data.batch(rows[:1])
        tokens[length] = one["target_rgb"].shape[1] * patches + one["actions"].shape[1]
    return tokens


def segment_batch_sizes(tokens: dict[int, int], config: TrainConfig, world: int = 1) -> dict[int, int]:
    """The global batch of each segment length (`tokens`: segment_tokens). One length: config.batch_size. Several
    (variable-length training): as many segments as fit in config.token_budget tokens (0: the tokens of
    config.batch_size segments of the shortest length), at most config.batch_size and at least one per process, a
    multiple of the processes: at batch 16, 65-frame CogVideoX segments of 21,664 tokens each would not fit a GPU."""
    if len(tokens) == 1:
        return {length: config.batch_size for length in tokens}
    budget = config.token_budget or config.batch_size * tokens[min(tokens)]
    return {
        length: max(world, min(config.batch_size, budget // count) // world * world)
        for length, count in tokens.items()
    }


def batch_rows(
    lengths: dict[int, torch.Tensor],
    config: TrainConfig,
    step: int,
    rank: int = 0,
    world: int = 1,
    batch_sizes: dict[int, int] | None = None,
) -> torch.Tensor:
    """This rank's rows of step `step`; the global batch is split by rank.

    One segment length: epochs are seeded permutations of all segments. Several (variable-length
    training, the supplement's N in {9, 17, 33, 65}): each step draws a length uniformly, then a
    batch of that length (`batch_sizes`' for it: segment_batch_sizes; else config.batch_size), from a generator
    seeded by the step.
    """
    if len(lengths) > 1:
        generator = torch.Generator().manual_seed(config.seed * 100_003 + step)
        length = list(lengths)[int(torch.randint(len(lengths), (1,), generator=generator))]
        rows = lengths[length]
        size = batch_sizes[length] if batch_sizes else config.batch_size
        picks = torch.randint(len(rows), (size,), generator=generator)
        return rows[picks][rank::world]
    everything = next(iter(lengths.values()))
    num_segments = len(everything)
    start = step * config.batch_size
    rows = []
    while len(rows) < config.batch_size:
        epoch, offset = divmod(start + len(rows), num_segments)
        order = torch.randperm(num_segments, generator=torch.Generator().manual_seed(config.seed * 100_003 + epoch))
        rows.extend(order[offset : offset + config.batch_size - len(rows)].tolist())
    return everything[torch.tensor(rows[rank::world])]


def learning_rate(config: TrainConfig, step: int) -> float:
    """Linear warm-up, then cosine decay to a tenth."""
    return warmup_cosine(step, config.steps, config.warmup_steps, config.learning_rate, 0.1)


def parameter_groups(model: SWAMTransformer, config: TrainConfig) -> list[dict]:
    """The condition encoder and its head at condition_lr_scale times the learning rate, the rest at 1."""
    scaled = [
        p
        for module in (model.condition_encoder, model.condition_head)
        if module is not None
        for p in module.parameters()
    ]
    ids = {id(p) for p in scaled}
    groups = [{"params": [p for p in model.parameters() if id(p) not in ids and p.requires_grad], "lr_scale": 1.0}]
    return groups + ([{"params": scaled, "lr_scale": config.condition_lr_scale}] if scaled else [])


def action_statistics(data: LatentSegments) -> dict[str, list[float]]:
    """Per-dimension mean and std of the normalised training actions (the model diffuses them standardised)."""
    actions = torch.cat([a.reshape(-1, a.shape[-1]) for a in data.actions])
    return {"action_mean": actions.mean(0).tolist(), "action_std": actions.std(0).clamp_min(1e-3).tolist()}


def build_model(
    config: TrainConfig,
    latent_channels: int,
    init_from: SWAMTransformer | None = None,
    action_stats: dict | None = None,
) -> SWAMTransformer:
    if config.lora_rank:
        if init_from is None:
            raise InputError(
                f"--lora-rank {config.lora_rank}",
                "LoRA adapts pretrained weights: give --init-from (a model trained from scratch trains in full)",
            )
        return add_lora(init_from, config.lora_rank, config.lora_alpha or None, config.frozen_dtype)
    if init_from is not None:
        return init_from
    if config.preset in PRETRAINED_PRESETS:
        raise InputError(
            f"preset {config.preset}",
            "fine-tunes a pretrained CogVideoX: give --init-from DIR (a diffusers CogVideoX folder, or its "
            "transformer/ subfolder)",
        )
    shape = SWAMTransformer.load_config_from_preset(config.preset)
    if shape["latent_channels"] != latent_channels:
        raise InputError(
            f"preset {config.preset}",
            f"expects {shape['latent_channels']}-channel latents but the cache holds {latent_channels}-channel ones "
            f"(use the matching VAE preset)",
        )
    torch.manual_seed(config.seed)
    return SWAMTransformer(**{**shape, **config.model_kwargs(), **(action_stats or {})})


def training_report(config: TrainConfig, steps: int, seconds: float, progress: dict | None = None) -> dict:
    """What a training run cost, in the terms every learned method's report uses; `progress`: the FLOPs of a step
    and the study rule's val curve (TrainingProgress.state)."""
    progress = progress or {}
    flops = int(progress.get("flops_per_step", 0))
    curve = ValCurve(config.stop_rule.patience, config.examples_per_step, progress.get("val_curve", ()))
    return {
        **training_cost(steps, config.batch_size, seconds, config.budget_s),
        "condition_samples_seen": steps * config.condition_batch_size if config.condition_loss_weight else 0,
        "examples_seen": steps * config.examples_per_step,
        "flops_per_step": flops,
        "train_flops": flops * steps,
        "planned_steps": int(progress.get("planned_steps", steps)),
        "stopped_early": curve.exhausted(),
        **curve.summary("val loss" if config.world_model else "val ATE"),
    }


def save_checkpoint(
    folder: pathlib.Path,
    model: SWAMTransformer,
    scheduler: DDPMScheduler,
    optimizer,
    step: int,
    config: TrainConfig,
    write_extras: Callable[[pathlib.Path, int], None] | None = None,
    seconds: float = 0.0,
    optimizer_state: dict | None = None,
    progress: "TrainingProgress | None" = None,
) -> None:
    """Write the checkpoint atomically: the folder is replaced only once it is complete (and never by non-finite
    weights). `optimizer_state`: the optimizer's whole state, when `optimizer` holds a shard of it (FSDP);
    `progress`: the FLOPs of a step, the val curve and the best weights so far, which a resumed run goes on from."""
    for name, parameter in model.named_parameters():
        if not torch.isfinite(parameter).all():
            raise TrainingDiverged(
                f"step {step}: parameter {name} is not finite; the checkpoint at {folder} was left as it was"
            )
    with atomic_folder(folder, "world model" if config.world_model else "checkpoint") as staging:
        if has_lora(model):  # the plain model for every stage, and what training resumes from
            save_merged(model, staging / MODEL_DIR)
            save_file(trainable_state(model), staging / LORA_STATE_FILE)
        else:
            model.save_pretrained(staging / MODEL_DIR)
        scheduler.save_pretrained(staging / SCHEDULER_DIR)
        torch.save(
            {
                "step": step,
                "total_steps": config.steps,
                "seconds": seconds,
                "optimizer": optimizer.state_dict() if optimizer_state is None else optimizer_state,
            },
            staging / STATE_FILE,
        )
        (staging / CONFIG_FILE).write_text(json.dumps(asdict(config), indent=2))
        state = progress.state if progress is not None else None
        (staging / TRAIN_REPORT_FILE).write_text(json.dumps(training_report(config, step, seconds, state), indent=2))
        if progress is not None:
            progress.save(staging)
        if write_extras:
            write_extras(staging, step)


def _comparable(config: dict) -> dict:
    """A configuration as saved, without the step count a budget sets (or the study rule's early stop)."""
    ruled = (config.get("stop_rule") or {}).get("max_examples")
    return {k: v for k, v in config.items() if not (k == "steps" and (config.get("budget_s") or ruled))}


def load_training_state(folder: pathlib.Path, config: TrainConfig) -> dict | None:
    """The saved step and optimizer state when `folder` holds a checkpoint of the same configuration
    (under a budget, of any step count: the saved one, in "total_steps", is the run's)."""
    try:
        saved = json.loads((folder / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return None
    # switches added since it was saved were at their defaults (through JSON, as saved: tuples become lists)
    saved = {**json.loads(json.dumps(asdict(TrainConfig()))), **saved}
    if _comparable(saved) != _comparable(json.loads(json.dumps(asdict(config)))):
        return None
    # weights_only: the state holds tensors and numbers only, and nothing else may be unpickled.
    # map_location: a checkpoint trained on a GPU resumes (or is found finished) on a machine without one.
    state = torch.load(folder / STATE_FILE, weights_only=True, map_location="cpu")
    state.setdefault("total_steps", saved["steps"])
    state.setdefault("seconds", 0.0)
    return state


def load_weights(model: SWAMTransformer, checkpoint: pathlib.Path) -> None:
    """The checkpoint's weights into `model`: with LoRA its trainable weights, on the same pretrained ones."""
    if has_lora(model):
        load_trainable_state(model, load_file(checkpoint / LORA_STATE_FILE), checkpoint / LORA_STATE_FILE)
    else:
        model.load_state_dict(SWAMTransformer.from_pretrained(checkpoint / MODEL_DIR).state_dict())


def _full_state():
    """Whole (not sharded) state dicts, gathered onto the CPU: what a checkpoint holds, whatever trained it."""
    from torch.distributed.checkpoint.state_dict import StateDictOptions

    return StateDictOptions(full_state_dict=True, cpu_offload=True)


def check_fsdp(config: TrainConfig, model: SWAMTransformer, distributed: bool, world: int) -> bool:
    """Whether this run shards the model (config.fsdp), refused where it cannot."""
    if not config.fsdp:
        return False
    if not distributed or world < 2:
        raise InputError("--fsdp", "shards the model over torchrun's processes: run under torchrun with 2 or more")
    if has_lora(model):
        raise InputError("--fsdp", "is for full fine-tuning; LoRA (--lora-rank) trains on one GPU")
    return True


def shard(losses_of: torch.nn.Module, model: SWAMTransformer) -> None:
    """FSDP2: each transformer block and then the rest (the losses' module, whose forward uses every parameter)
    sharded over the processes; parameters gathered in bf16 for the compute, gradients reduced in float32, the
    optimizer's weights and state float32 shards."""
    from torch.distributed.fsdp import MixedPrecisionPolicy, fully_shard

    policy = MixedPrecisionPolicy(param_dtype=torch.bfloat16, reduce_dtype=torch.float32)
    for block in model.backbone.transformer_blocks:
        fully_shard(block, mp_policy=policy)
    fully_shard(losses_of, mp_policy=policy)


def gathered(model: SWAMTransformer, optimizer) -> tuple[SWAMTransformer | None, dict]:
    """A sharded model's whole weights in a CPU copy (on rank 0; None elsewhere) and the optimizer's whole state: a
    collective, every rank calls it."""
    from torch.distributed.checkpoint.state_dict import get_model_state_dict, get_optimizer_state_dict

    weights = get_model_state_dict(model, options=_full_state())
    optimizer_state = get_optimizer_state_dict(model, optimizer, options=_full_state())
    if dist.get_rank() != 0:
        return None, optimizer_state
    with torch.device("meta"):
        copy = SWAMTransformer.from_config(model.config)
    copy.load_state_dict(weights, assign=True)
    return copy, optimizer_state


def val_loss_check(
    val: LatentSegments, config: TrainConfig, queries: int, device
) -> Callable[[SWAMTransformer], float]:
    """The study rule's val score of a model with no plans of its own (the world model): its training loss on
    `queries` val segments (evenly spread), with the same noise and timesteps at every check."""
    from swam_pipeline.datasets.splits import spread

    batch = to_device(val.batch(torch.tensor(spread(val.lengths[min(val.lengths)].tolist(), queries))), device)
    scheduler = make_scheduler(config)

    def score(model: SWAMTransformer) -> float:
        return float(_Losses(model, scheduler)(dict(batch), config, torch.Generator().manual_seed(0))["total"])

    return score


class TrainingProgress:
    """What a run measures of itself beyond its weights and optimizer state: a step's FLOPs and, under the study's
    rule (config.stop_rule), its val checks and the weights of the best one; saved with each checkpoint, so a resumed
    run goes on from them."""

    def __init__(self, config: TrainConfig, flops_per_step: int = 0, checks=(), planned_steps: int | None = None):
        self.flops_per_step, self.planned_steps = int(flops_per_step), int(planned_steps or config.steps)
        self.curve = ValCurve(config.stop_rule.patience, config.examples_per_step, checks)
        self.best_weights: dict[str, torch.Tensor] | None = None

    @property
    def state(self) -> dict:
        return {
            "flops_per_step": self.flops_per_step,
            "planned_steps": self.planned_steps,
            "val_curve": [list(check) for check in self.curve.checks],
        }

    def save(self, folder: pathlib.Path) -> None:
        (folder / PROGRESS_FILE).write_text(json.dumps(self.state, indent=2))
        if self.best_weights is not None:
            save_file(self.best_weights, folder / BEST_WEIGHTS_FILE)

    @classmethod
    def load(cls, folder: pathlib.Path, config: TrainConfig) -> "TrainingProgress":
        try:
            saved = json.loads((folder / PROGRESS_FILE).read_text())
        except FileNotFoundError:
            return cls(config)  # a checkpoint from before the file existed
        except (OSError, ValueError) as error:
            raise InputError(
                folder / PROGRESS_FILE, f"unreadable ({type(error).__name__}): train with --fresh"
            ) from None
        progress = cls(config, saved.get("flops_per_step", 0), saved.get("val_curve", ()), saved.get("planned_steps"))
        if (folder / BEST_WEIGHTS_FILE).is_file():
            progress.best_weights = load_file(folder / BEST_WEIGHTS_FILE)
        return progress

    def check(self, step: int, score: float, model: torch.nn.Module) -> bool:
        """Record a val check after `step` steps, keeping the weights when it is the best; True once the rule's
        patience has run out."""
        if not math.isfinite(score):
            raise TrainingDiverged(f"step {step}: the val check gave {score}")
        if self.curve.add(step, score):
            self.best_weights = {
                name: value.detach().cpu().contiguous().clone() for name, value in model.state_dict().items()
            }
        return self.curve.exhausted()


@dataclass
class StepRecord:
    step: int
    losses: dict[str, float]
    learning_rate: float
    samples_per_second: float
    grad_norm: float


def train(
    model: SWAMTransformer,
    data: LatentSegments,
    config: TrainConfig,
    checkpoint: pathlib.Path,
    resume: bool = True,
    on_step: Callable[[StepRecord], None] | None = None,
    write_extras: Callable[[pathlib.Path, int], None] | None = None,
    on_budget: Callable[[int], None] | None = None,
    data_workers: int = 0,
    val_score: Callable[[SWAMTransformer], float] | None = None,
) -> SWAMTransformer:
    """Train `model` for config.steps (or config.budget_s seconds: on_budget(steps) is told the count once measured),
    checkpointing to `checkpoint`; continues a matching checkpoint there. `data_workers`: processes that read the
    next steps' batches from the cache while this one trains (the same batches as none: each step's rows and noise
    come from its own seed). Under the study's rule (config.stop_rule) `val_score(model)` (lower is better) is
    checked every rule.check_every examples; training stops when its patience runs out and ends on the best
    check's weights."""
    distributed = dist.is_available() and dist.is_initialized()
    rank, world = (dist.get_rank(), dist.get_world_size()) if distributed else (0, 1)
    if config.batch_size % world:
        raise InputError(f"--batch-size {config.batch_size}", f"must be a multiple of the {world} processes")
    sharded = check_fsdp(config, model, distributed, world)
    rule = config.stop_rule
    if rule.active and (distributed or val_score is None):
        raise InputError(
            "the study's budget rule", "checks the val score in one process: train without torchrun, with val queries"
        )
    scheduler = make_scheduler(config)
    if config.gradient_checkpointing:
        model.enable_gradient_checkpointing()
    start, seconds_before = 0, 0.0
    if rank == 0:
        recover_folder(
            checkpoint
        )  # a checkpoint swap a kill interrupted: the complete checkpoint is put back before resuming
    if distributed:
        dist.barrier()
    state = load_training_state(checkpoint, config) if resume else None
    if state is not None:
        config = dataclasses.replace(config, steps=int(state["total_steps"]))
        seconds_before = float(state["seconds"])
        if config.budget_s and on_budget is not None and rank == 0:
            on_budget(config.steps)
    budget = (
        StepBudget(config.budget_s, minimum_steps=config.warmup_steps + 1)
        if config.budget_s and state is None
        else None
    )
    if state is not None and state["step"] >= config.steps:
        load_weights(model, checkpoint)
        return model.eval()
    progress = TrainingProgress.load(checkpoint, config) if state is not None else TrainingProgress(config)
    if state is not None:
        load_weights(model, checkpoint)
        start = int(state["step"])
    losses_of = _Losses(model, scheduler)
    if sharded:
        shard(losses_of, model)
    optimizer = torch.optim.Adam(parameter_groups(model, config), lr=config.learning_rate, eps=config.adam_eps)
    if state is not None:
        if sharded:
            from torch.distributed.checkpoint.state_dict import set_optimizer_state_dict

            set_optimizer_state_dict(model, optimizer, state["optimizer"], options=_full_state())
        else:
            optimizer.load_state_dict(state["optimizer"])
    lengths = data.lengths
    if len(lengths) > 1 and not (model.config.use_rotary_positional_embeddings and model.config.rope_base_frames):
        raise InputError(
            "variable-length segments",
            "need rotary positions with interpolation (--variable-length sets rope_base_frames)",
        )
    batch_sizes = segment_batch_sizes(segment_tokens(data, model.config.patch_size), config, world)
    device = next(model.parameters()).device
    # Some configurations leave parameters without a gradient (the world model's action head, a condition encoder
    # without its loss): DDP looks for them, a graph walk that costs little beside a step.
    wrapped = (
        torch.nn.parallel.DistributedDataParallel(
            losses_of, device_ids=[device] if device.type == "cuda" else None, find_unused_parameters=True
        )
        if distributed and not sharded
        else losses_of
    )
    model.train()
    if budget is not None:
        config = dataclasses.replace(
            config, steps=max(config.steps, budget.calibration_steps + 1, config.warmup_steps + 1)
        )
    condition_pool = (
        condition_rows(data, config.condition_goal_steps, model.config.horizon)
        if (config.condition_loss_weight or config.action_regression_weight) and config.condition_batch_size
        else None
    )
    steps = StepBatches(data, config, lengths, batch_sizes, rank, world, condition_pool, model.config.horizon)
    batches = steps.loader(start, data_workers, pin_memory=device.type == "cuda")
    loop_began = time.perf_counter()
    step = start
    while step < config.steps:
        began = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(config, step) * group.get("lr_scale", 1.0)
        batch = to_device(next(batches), device)
        rows = batch.pop("rows")

        def forward_backward():
            losses = wrapped(batch, config, step_generator(config.seed, step, rank))
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            return losses

        # torch's FLOP counter does not follow collectives: counted in one process only
        losses, progress.flops_per_step = counted_step(
            step, forward_backward, progress.flops_per_step, count=not distributed
        )
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        grad_norm = float(grad_norm.full_tensor() if hasattr(grad_norm, "full_tensor") else grad_norm)  # a DTensor
        check_finite_step(step, losses, grad_norm)
        optimizer.step()
        elapsed = time.perf_counter() - began
        if on_step and rank == 0:
            on_step(
                StepRecord(
                    step,
                    {k: v.item() for k, v in losses.items()},
                    optimizer.param_groups[0]["lr"],
                    len(rows) * world / elapsed,
                    grad_norm,
                )
            )
        if budget is not None and (total := budget.record(step, elapsed)) is not None:
            if distributed:  # every rank takes rank 0's count
                count = torch.tensor([total], device=device)  # NCCL broadcasts device tensors only
                dist.broadcast(count, 0)
                total = budget.agree(int(count))
            config = dataclasses.replace(config, steps=total)
            if on_budget is not None and rank == 0:
                on_budget(total)
        done = step + 1
        if rule.active and rule.check_due(done, config.examples_per_step, config.steps):
            model.eval()
            with torch.no_grad():
                score = float(val_score(model))
            model.train()
            if progress.check(done, score, model):
                config = dataclasses.replace(config, steps=done)
        if done % config.checkpoint_every == 0 or done == config.steps:
            # sharded: every rank takes part in gathering the whole model and optimizer state, rank 0 writes them
            saved, optimizer_state = gathered(model, optimizer) if sharded else (model, None)
            if rank == 0:
                save_checkpoint(
                    checkpoint,
                    saved,
                    scheduler,
                    optimizer,
                    done,
                    config,
                    write_extras,
                    seconds_before + time.perf_counter() - loop_began,
                    optimizer_state,
                    progress,
                )
        if distributed:
            dist.barrier()
        step = done
    if rule.active and progress.best_weights is not None and start < config.steps:
        # the run ends on its best check's weights: what planning loads, and what a finished run resumes to
        model.load_state_dict(progress.best_weights)
        progress.best_weights = None
        seconds = seconds_before + time.perf_counter() - loop_began
        save_checkpoint(
            checkpoint, model, scheduler, optimizer, config.steps, config, write_extras, seconds, None, progress
        )
    model.eval()
    return model


class StepBatches(torch.utils.data.Dataset):
    """Step k's batch, read on the CPU: its segments (batch_rows) and condition pairs (drawn by step k's own
    generator), so that DataLoader workers can read the next steps' while a step trains, and give what one process
    reading them in turn gives."""

    def __init__(self, data, config, lengths, batch_sizes, rank, world, condition_pool, horizon):
        self.data, self.config, self.lengths, self.batch_sizes = data, config, lengths, batch_sizes
        self.rank, self.world, self.condition_pool, self.horizon = rank, world, condition_pool, horizon

    def __getitem__(self, step: int) -> dict:
        config = self.config
        rows = batch_rows(self.lengths, config, step, self.rank, self.world, self.batch_sizes)
        batch = self.data.batch(rows)
        if self.condition_pool is not None:
            extra_rows = self.condition_pool[
                torch.randint(
                    len(self.condition_pool),
                    (config.condition_batch_size // self.world,),
                    generator=step_generator(config.seed + 1, step, self.rank),
                )
            ]
            batch["condition_batch"] = self.data.condition_ends(extra_rows, "cpu", self.horizon)
        batch["rows"] = rows
        return batch

    def loader(self, start: int, workers: int = 0, pin_memory: bool = False):
        """The batches of steps start, start + 1, ... (as many as are asked for)."""
        if not workers:
            return (self[step] for step in itertools.count(start))
        return iter(
            torch.utils.data.DataLoader(
                self,
                batch_size=None,
                sampler=itertools.count(start),
                num_workers=workers,
                pin_memory=pin_memory,
                prefetch_factor=2,
            )
        )


def to_device(batch: dict, device) -> dict:
    """A batch's tensors (and its condition batch's) on `device`."""
    return {
        name: to_device(value, device) if isinstance(value, dict) else value.to(device)
        for name, value in batch.items()
    }


class _Losses(torch.nn.Module):
    """compute_losses as a module's forward: the condition encoder, its head and VGAR are used outside the
    transformer's forward, and DDP synchronises the gradients of the parameters its own forward uses."""

    def __init__(self, model: SWAMTransformer, scheduler):
        super().__init__()
        self.model, self.scheduler = model, scheduler

    def forward(self, batch: dict, config: TrainConfig, generator: torch.Generator) -> dict[str, torch.Tensor]:
        # sharded, the parameters are bf16 everywhere, also where the losses reach them outside the model's forward
        with bf16_autocast(batch["target_rgb"].device, config.fsdp):
            return compute_losses(self.model, self.scheduler, batch, config, generator)


def checkpoint_finished(checkpoint: pathlib.Path, steps: int) -> bool:
    """Whether the checkpoint's training state has all its steps (its own total, else `steps`)."""
    try:
        state = torch.load(checkpoint / STATE_FILE, weights_only=True, map_location="cpu")
        return int(state["step"]) >= int(state.get("total_steps", steps))
    except (OSError, KeyError, RuntimeError):
        return False
