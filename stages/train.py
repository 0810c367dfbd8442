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
import json
import os
import pathlib

import torch
import torch.distributed as dist
from tqdm import tqdm

from stages.progress import budget_progress, kept_weights, report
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
from swam_pipeline.model import load_cogvideox_transformer, swam_from_cogvideox
from swam_pipeline.errors import InputError
from swam_pipeline.model.data import load_segments
from swam_pipeline.model.init import check_latents_vae, cogvideox_config
from swam_pipeline.model.transformer import learned_position_frames
from swam_pipeline.planner import PLANNER_FILE
from swam_pipeline.atomic import output_lock
from swam_pipeline.datasets.splits import HeldOutSplitError
from swam_pipeline.precision import make_deterministic
from swam_pipeline.model.training import (
    TrainConfig,
    TRAIN_REPORT_FILE,
    TRAINING_FORMAT,
    action_statistics,
    StepRecord,
    build_model,
    make_scheduler,
    train,
    val_loss_check,
)

from stages.train_arguments import add_arguments, config_from_args, preset_name
from swam_pipeline.evaluation.cached import record_action_source, val_ate_check
from swam_pipeline.vae import load_vae
from swam_pipeline.model.training import checkpoint_finished
from swam_pipeline.model.training_log import TrainingLog, TrainingPreviews

NAME = "train"
__all__ = ["NAME", "add_arguments", "config_from_args", "preset_name", "run"]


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
    if not config.stop_rule.active:
        del settings["stop_rule"]
    digest = fingerprint(NAME, settings, [latents_path] + ([args.init_from] if args.init_from else []))
    current = not args.fresh and folder_up_to_date(checkpoint, digest)
    if current and checkpoint_finished(checkpoint, config.steps):
        report(NAME, f"{checkpoint} is up to date")
        if rank == 0 and config.use_vgar:
            _record_action_source(checkpoint, latents_path, args.episodes, device)  # trained before the choice existed
        return 0

    latents_file = read_run_file(latents_path)
    latents_info = latents_file.metadata("swam.latents") or {}
    data = load_segments(latents_file)
    if args.episodes:
        data = _only_episodes(data, args.episodes, latents_path)
    lengths = data.lengths
    if len(lengths) > 1 and not args.variable_length:
        lengths = {min(lengths): lengths[min(lengths)]}
        data = data.subset(lengths[min(lengths)])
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
    log = TrainingLog(checkpoint / TRAINING_LOG if resume else None)
    # a sharded model (FSDP) runs only inside its root's forward: no previews
    previews = (
        TrainingPreviews(args.vae or (args.run_dir / VAE), data, config) if rank == 0 and not config.fsdp else None
    )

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
            data_workers=args.data_workers,
            val_score=_val_score(args, config, latents_path, device, planner_info["vae"])
            if config.stop_rule.active
            else None,
        )
    if rank == 0:
        trained = json.loads((checkpoint / TRAIN_REPORT_FILE).read_text())
        report(
            NAME,
            f"wrote {checkpoint}: {trained['steps']} steps of {config.batch_size} on {len(data)} training segments in "
            f"{trained['seconds']:.0f} s"
            + (kept_weights(trained) if "val_curve" in trained else "")
            + f"; final loss {log.final_loss():.4f}",
        )
        if config.use_vgar:
            _record_action_source(checkpoint, latents_path, args.episodes, device)
    if distributed:
        dist.destroy_process_group()
    return 0


def _val_score(args, config: TrainConfig, latents_path: pathlib.Path, device: torch.device, vae_folder: str):
    """The study rule's val check: SWAM's val ATE (planned from the cache), the world model's val loss."""
    try:
        val = load_segments(read_run_file(latents_path), "val")
    except HeldOutSplitError:
        val = None
    if args.episodes and val is not None:
        val = _only_episodes(val, args.episodes, latents_path)
    if val is None or not len(val):
        raise InputError(latents_path, "the study's budget rule (--max-examples) checks val queries, and it has none")
    queries = config.stop_rule.check_queries
    if config.world_model:
        return val_loss_check(val, config, queries, device)
    return val_ate_check(val, load_vae(vae_folder), make_scheduler(config), queries, str(device))


def _record_action_source(
    checkpoint: pathlib.Path, latents_path: pathlib.Path, episodes: list[str] | None, device: torch.device
) -> None:
    """planner.json's action source, chosen on the val queries of the episodes the checkpoint was trained on."""

    def load_val():
        try:
            val = load_segments(read_run_file(latents_path), "val")
        except HeldOutSplitError:
            return None
        if episodes:
            try:
                val = _only_episodes(val, episodes, latents_path)
            except InputError:
                val = None
        if val is None or not len(val):
            report(NAME, f"no val queries of its episodes in {latents_path}: {checkpoint} plans with the diffusion's")
        return val

    choice = record_action_source(checkpoint, load_val, str(device))
    if choice is not None:
        report(
            NAME,
            f"plans with {choice['action_source']}'s actions (val ATE on {choice['val_queries']} queries: "
            + ", ".join(f"{source} {value:.3f}" for source, value in choice["val_ate"].items())
            + ")",
        )


def _only_episodes(data, patterns: list[str], latents_path: pathlib.Path):
    try:
        return data.only_episodes(patterns)
    except ValueError as error:
        raise InputError(latents_path, str(error)) from None
