"""GPU memory of fine-tuning SWAM on CogVideoX-2b and -5b, per GPU, batch 1, 49 frames at 480x720.

    python bench/bench_memory.py [--lora-rank 64] [--measure --frames 13]

Prints a table COMPUTED from the published transformer configs (tests/data/cogvideox/), with the models built on
the meta device (no memory, no weights): the parameters of SWAM on each backbone, what LoRA of --lora-rank trains,
and for three ways to fine-tune the bytes of weights, gradients and Adam's state, plus the activations a
checkpointed step keeps (one block input per layer, and one block's working set during its recomputation:
query, key, value, attention output and the feed-forward's hidden layer, with memory-efficient attention, which
keeps no token x token matrix). Activations are an estimate of the dominant terms, not a profile.

With --measure on a machine with CUDA it also runs one training step of each row on the GPU (the real weights are
not needed: random ones of the same shape) and prints torch.cuda.max_memory_allocated: the measured figure. A
smaller --frames (latent frames) fits the measurement into a smaller GPU.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import json
import pathlib

import torch

from swam_pipeline.model.lora import LORA_TARGETS

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIGS = {name: ROOT / "tests" / "data" / "cogvideox" / f"{name}.json" for name in ("CogVideoX-2b", "CogVideoX-5b")}
GIB = 1024**3


def build(name: str | dict, device: str = "meta"):
    """SWAM on the published `name` backbone (or a CogVideoX config) with random weights (shapes only on meta)."""
    from swam_pipeline.model.init import random_swam

    return random_swam(json.loads(CONFIGS[name].read_text()) if isinstance(name, str) else name, device)


def lora_parameters(model, rank: int) -> int:
    count = 0
    for name, module in model.backbone.transformer_blocks.named_modules():
        if isinstance(module, torch.nn.Linear) and name.endswith(LORA_TARGETS):
            count += rank * (module.in_features + module.out_features)
    return count


def computed_rows(name: str, rank: int, latent_frames: int) -> list[dict]:
    model = build(name)
    total = sum(p.numel() for p in model.parameters())
    backbone = sum(p.numel() for p in model.backbone.parameters())
    patch = sum(p.numel() for p in model.backbone.patch_embed.parameters())
    own = total - backbone  # SWAM's modules: trained in full in every row
    config = model.config
    p = config.patch_size
    tokens = latent_frames * (config.sample_height // p) * (config.sample_width // p) + config.horizon
    width, layers = model.inner_dim, config.num_layers
    saved = tokens * width * 2 * layers  # one block input per layer (gradient checkpointing), bf16 under autocast
    working = tokens * width * (4 * 2 + 4 * 2 * 2)  # q, k, v, out in bf16 + the 4x feed-forward in and out
    no_checkpointing = tokens * width * 40 * layers  # every block's intermediates kept
    lora = lora_parameters(model, rank)
    rows = [
        ("full, fp32 weights, Adam", total * 16, no_checkpointing),
        ("full, fp32 weights, Adam, gradient checkpointing", total * 16, saved + 2 * working),
        (
            f"LoRA r={rank} + SWAM's modules, bf16 frozen weights, checkpointing",
            (backbone - patch) * 2 + (own + patch + lora) * 16,
            saved + 2 * working,
        ),
    ]
    return [
        {
            "model": name,
            "parameters_m": round(total / 1e6),
            "trained_m": round((total if "full" in how else own + patch + lora) / 1e6, 1),
            "how": how,
            "states_gib": round(states / GIB, 1),
            "activations_gib": round(activations / GIB, 1),
            "total_gib": round((states + activations) / GIB, 1),
        }
        for how, states, activations in rows
    ]


def measure(name: str, rank: int, latent_frames: int, lora: bool, checkpointing: bool) -> float:
    """Peak GiB of one bf16-autocast training step on CUDA, counted from the model as it trains (after building it
    and casting LoRA's frozen weights)."""
    import dataclasses

    from swam_pipeline.model.lora import add_lora
    from swam_pipeline.model.training import TRAIN_PRESETS, compute_losses, make_scheduler, step_generator

    model = build(name, "cuda")
    if lora:
        add_lora(model, rank, frozen_dtype="bfloat16")
    if checkpointing:
        model.enable_gradient_checkpointing()
    torch.cuda.empty_cache()
    torch.cuda.reset_peak_memory_stats()
    config = dataclasses.replace(TRAIN_PRESETS["tiny"], bf16=True, condition_batch_size=0, lora_rank=rank * lora)
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-5)
    c, h, w = model.config.latent_channels, model.config.sample_height, model.config.sample_width
    batch = {
        "target_rgb": torch.randn(1, latent_frames, c, h, w, device="cuda"),
        "target_depth": torch.randn(1, latent_frames, c, h, w, device="cuda"),
        "start_rgb": torch.randn(1, c, h, w, device="cuda"),
        "goal_rgb": torch.randn(1, c, h, w, device="cuda"),
        "start_depth": torch.randn(1, c, h, w, device="cuda"),
        "goal_depth": torch.randn(1, c, h, w, device="cuda"),
        "actions": torch.zeros(1, 8, 2, device="cuda"),
        "goal_position": torch.zeros(1, 2, device="cuda"),
    }
    losses = compute_losses(model, make_scheduler(config), batch, config, step_generator(0, 0, 0))
    losses["total"].backward()
    optimizer.step()
    return torch.cuda.max_memory_allocated() / GIB


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--lora-rank", type=int, default=64)
    parser.add_argument("--frames", type=int, default=13, help="latent frames (49 video frames: 13)")
    parser.add_argument("--measure", action="store_true", help="also measure one step of each row on CUDA")
    parser.add_argument("--models", default="CogVideoX-2b,CogVideoX-5b")
    args = parser.parse_args(argv)
    rows = [row for name in args.models.split(",") for row in computed_rows(name, args.lora_rank, args.frames)]
    print(f"COMPUTED, per GPU, batch 1, {args.frames} latent frames of 60x90 (49 frames at 480x720):")
    print(
        "| model | parameters (M) | trained (M) | how | weights, gradients, Adam (GiB) | activations (GiB) | total |"
    )
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        print(
            f"| {row['model']} | {row['parameters_m']:,} | {row['trained_m']:,} | {row['how']} | "
            f"{row['states_gib']} | {row['activations_gib']} | {row['total_gib']} |"
        )
    if args.measure:
        if not torch.cuda.is_available():
            raise SystemExit("--measure needs a CUDA GPU")
        for row in rows:
            lora, checkpointing = row["how"].startswith("LoRA"), "checkpointing" in row["how"]
            try:
                row["measured_gib"] = round(measure(row["model"], args.lora_rank, args.frames, lora, checkpointing), 1)
            except torch.cuda.OutOfMemoryError:
                row["measured_gib"] = "out of memory"
            torch.cuda.empty_cache()
            print(f"MEASURED {row['model']}, {row['how']}: {row['measured_gib']} GiB", flush=True)
    return rows


if __name__ == "__main__":
    main()
