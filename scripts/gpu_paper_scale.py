"""The paper-scale part of the GPU check (scripts/gpu_check.sh): SWAM on a random-weight CogVideoX-5b backbone.

    python scripts/gpu_paper_scale.py --device cuda --out DIR
    python scripts/gpu_paper_scale.py --device cpu --backbone micro --out DIR   # the same steps, small (tests)

The backbone is built on the meta device and allocated once on --device, its frozen weights in bf16 under LoRA
r=64 with gradient checkpointing and the cogvideox training preset (bf16 autocast, CogVideoX-5b's noise schedule).
Then:

1. three training steps at each of (2 target latents x batch 16), (13 x 1) and (16 x 1; RoPE interpolated from the
   2 latents of an 8-step segment): the peak memory, seconds a step, the loss and the gradient norm (both must be
   finite);
2. the model saved as `swam train` saves it (adapters merged) and loaded by `Planner.from_pretrained` on --device;
3. plans of 8 and 64 steps with CogVideoX's DDIM in fp32, TF32 and bf16: seconds a plan and the largest difference
   of each plan's actions from the fp32 plan's.

Every figure is one line "CHECK <what> key=value ..." (docs/training.md's GPU table is filled from them); the script
exits non-zero at the first failure.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import dataclasses
import json
import math
import pathlib
import sys
import time

import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
PUBLISHED = ROOT / "tests" / "data" / "cogvideox"
# (target latent frames, batch) of each training check: 8-step segments at batch 16, then 49 and 65 frames alone
TRAINING_SHAPES = ((2, 16), (13, 1), (16, 1))
PLAN_HORIZONS = (8, 64)
PRECISIONS = ("fp32", "tf32", "bf16")
STEPS_PER_SHAPE = 3


def check(what: str, **figures) -> None:
    print(f"CHECK {what} " + " ".join(f"{key}={value}" for key, value in figures.items()), flush=True)


def backbone_config(name: str) -> dict:
    if name != "micro":
        return json.loads((PUBLISHED / f"{name}.json").read_text())
    from swam_pipeline.model.transformer import BACKBONE_KEYS, SWAMTransformer

    shape = SWAMTransformer.load_config_from_preset("micro")
    config = {k: v for k, v in shape.items() if k in BACKBONE_KEYS}
    return config | dict(in_channels=4, out_channels=4, use_rotary_positional_embeddings=True)


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def peak_gib(device: torch.device) -> float:
    return round(torch.cuda.max_memory_allocated(device) / 1024**3, 2) if device.type == "cuda" else float("nan")


def reset_peak(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)


def random_batch(model, latents: int, batch: int, device: torch.device, generator: torch.Generator) -> dict:
    c, h, w = model.config.latent_channels, model.config.sample_height, model.config.sample_width
    draw = lambda *shape: torch.randn(*shape, generator=generator).to(device)  # noqa: E731
    actions = latents * 4  # CogVideoX's VAE: 4 frames a latent
    return {
        "target_rgb": draw(batch, latents, c, h, w),
        "target_depth": draw(batch, latents, c, h, w),
        "start_rgb": draw(batch, c, h, w),
        "goal_rgb": draw(batch, c, h, w),
        "start_depth": draw(batch, c, h, w),
        "goal_depth": draw(batch, c, h, w),
        "actions": 0.1 * draw(batch, actions, 2),
        "goal_position": draw(batch, 2),
        "spacing": torch.full((batch,), 0.25, device=device),
    }


def train_steps(model, config, device: torch.device) -> None:
    from swam_pipeline.model.training import compute_losses, make_scheduler, step_generator

    scheduler = make_scheduler(config)
    optimizer = torch.optim.Adam(
        [p for p in model.parameters() if p.requires_grad], lr=config.learning_rate, eps=config.adam_eps
    )
    generator = torch.Generator().manual_seed(0)
    model.train()
    for latents, batch in TRAINING_SHAPES:
        reset_peak(device)
        seconds = []
        for step in range(STEPS_PER_SHAPE):
            data = random_batch(model, latents, batch, device, generator)
            synchronize(device)
            began = time.perf_counter()
            losses = compute_losses(model, scheduler, data, config, step_generator(0, step, 0))
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip))
            optimizer.step()
            synchronize(device)
            seconds.append(time.perf_counter() - began)
            loss = float(losses["total"].detach())
            if not (math.isfinite(loss) and math.isfinite(grad_norm)):
                raise SystemExit(f"FAILED train {latents}x{batch}: step {step} loss {loss} gradient norm {grad_norm}")
        check(
            f"train latents={latents} batch={batch}",
            peak_gib=peak_gib(device),
            seconds_per_step=round(sorted(seconds)[len(seconds) // 2], 3),
            first_step_s=round(seconds[0], 3),
            loss=f"{loss:.4g}",
            grad_norm=f"{grad_norm:.4g}",
        )
    model.eval()


def save_planner(model, config, folder: pathlib.Path) -> None:
    """model/, scheduler/, planner.json and a small random VAE of the latents' shape: what Planner.from_pretrained
    reads (the VAE is only needed for its shape here: the plans start from latents)."""
    from diffusers import AutoencoderKLCogVideoX

    from swam_pipeline.model.lora import save_merged
    from swam_pipeline.model.training import make_scheduler

    save_merged(model, folder / "model")
    make_scheduler(config).save_pretrained(folder / "scheduler")
    c, h, w = model.config.latent_channels, model.config.sample_height, model.config.sample_width
    vae = AutoencoderKLCogVideoX(
        latent_channels=c, block_out_channels=(32,) * 4, sample_height=8 * h, sample_width=8 * w
    )
    vae.save_pretrained(folder / "vae")
    (folder / "planner.json").write_text(json.dumps({"vae": str(folder / "vae"), "metric_waypoint_spacing": 0.25}))


def plans(folder: pathlib.Path, device: torch.device, repeats: int) -> None:
    from swam_pipeline.planner import Planner

    for horizon in PLAN_HORIZONS:
        reference = None
        for precision in PRECISIONS:
            planner = Planner.from_pretrained(
                folder, device=str(device), horizon=horizon, precision=precision, sampler="ddim"
            )
            model = planner.model
            c, h, w = model.config.latent_channels, model.config.sample_height, model.config.sample_width
            generator = torch.Generator().manual_seed(1)
            start, goal = (torch.randn(1, c, h, w, generator=generator).to(device) for _ in range(2))
            seconds = []
            for _ in range(repeats + 1):  # the first is a warm-up
                synchronize(device)
                began = time.perf_counter()
                denoised = planner.denoise_latents(start, goal, start, goal, seed=0)
                actions = planner.refine(denoised.actions, denoised.action_tokens, denoised.visual_tokens)
                synchronize(device)
                seconds.append(time.perf_counter() - began)
            if not torch.isfinite(torch.as_tensor(actions)).all():
                raise SystemExit(f"FAILED plan horizon={horizon} precision={precision}: non-finite actions")
            reference = actions if reference is None else reference
            check(
                f"plan horizon={horizon} precision={precision}",
                ran_as=planner.precision,
                sampler=type(planner.make_sampler()).__name__,
                denoising_steps=planner.num_steps,
                seconds=round(min(seconds[1:]), 3),
                peak_gib=peak_gib(device),
                max_action_difference_from_fp32=f"{float(abs(actions - reference).max()):.3g}",
            )
            del planner, model
            reset_peak(device)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--backbone", default="CogVideoX-5b", help="CogVideoX-5b, CogVideoX-2b or micro")
    parser.add_argument("--lora-rank", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=2, help="timed plans after a warm-up one")
    parser.add_argument("--out", type=pathlib.Path, required=True, help="where the checkpoint is saved")
    args = parser.parse_args(argv)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("FAILED: no CUDA device")

    import diffusers

    check(
        "versions",
        torch=torch.__version__,
        cuda=torch.version.cuda,
        diffusers=diffusers.__version__,
        device=torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
    )
    from swam_pipeline.model.init import random_swam
    from swam_pipeline.model.lora import add_lora
    from swam_pipeline.model.training import TRAIN_PRESETS

    schedule = json.loads((PUBLISHED / "schedulers" / "CogVideoX-5b.json").read_text())
    config = dataclasses.replace(
        TRAIN_PRESETS["cogvideox"],
        noise_schedule=schedule,
        prediction_type=schedule.get("prediction_type", "epsilon"),
        lora_rank=args.lora_rank,
        frozen_dtype="bfloat16",
        rope_base_frames=TRAINING_SHAPES[0][0],
        longest_horizon=max(PLAN_HORIZONS),
        condition_batch_size=0,
    )
    reset_peak(device)
    began = time.perf_counter()
    model = random_swam(backbone_config(args.backbone), device, **config.model_kwargs())
    add_lora(model, args.lora_rank, frozen_dtype="bfloat16")
    model.enable_gradient_checkpointing()
    synchronize(device)
    parameters = sum(p.numel() for p in model.parameters())
    trained = sum(p.numel() for p in model.parameters() if p.requires_grad)
    check(
        f"build backbone={args.backbone} lora_rank={args.lora_rank}",
        parameters_m=round(parameters / 1e6, 1),
        trained_m=round(trained / 1e6, 1),
        seconds=round(time.perf_counter() - began, 1),
        peak_gib=peak_gib(device),
    )
    train_steps(model, config, device)
    folder = args.out / "paper_scale_ckpt"
    began = time.perf_counter()
    save_planner(model, config, folder)
    del model
    reset_peak(device)
    check("save", seconds=round(time.perf_counter() - began, 1), folder=folder)
    plans(folder, device, args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
