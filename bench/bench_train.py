"""Training throughput of SWAM: samples/s, peak memory, achieved GFLOP/s beside a matmul.

    python bench/bench_train.py [--presets micro tiny] [--steps 20] [--batch 16] [--device cuda [--bf16]]

Each preset runs in its own process (so peak RSS is its own) on random latents of the preset's
shape: 8 target frames, 8 actions, depth, TSR and VGAR on, the same loss as `swam train`.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import json
import resource
import subprocess
import sys
import time

import torch


def measure(preset: str, steps: int, batch: int, device: str = "cpu", bf16: bool = False) -> dict:
    from torch.utils.flop_counter import FlopCounterMode

    from swam_pipeline.model import SWAMTransformer
    from swam_pipeline.model.training import TrainConfig, compute_losses, make_scheduler

    shape = SWAMTransformer.load_config_from_preset(preset)
    model = SWAMTransformer(**shape).train().to(device)
    config = TrainConfig(preset=preset, batch_size=batch, bf16=bf16)
    scheduler = make_scheduler(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4, eps=1e-15)
    c, h, w = shape["latent_channels"], shape["sample_height"], shape["sample_width"]
    frames = 8
    batch_data = {
        "target_rgb": torch.randn(batch, frames, c, h, w),
        "target_depth": torch.randn(batch, frames, c, h, w),
        "start_rgb": torch.randn(batch, c, h, w),
        "goal_rgb": torch.randn(batch, c, h, w),
        "start_depth": torch.randn(batch, c, h, w),
        "goal_depth": torch.randn(batch, c, h, w),
        "actions": torch.rand(batch, 8, 2) * 2 - 1,
        "goal_position": torch.randn(batch, 2) * 5,
    }
    batch_data = {name: tensor.to(device) for name, tensor in batch_data.items()}
    synchronize = torch.cuda.synchronize if device.startswith("cuda") else lambda: None

    def step(generator):
        losses = compute_losses(model, scheduler, batch_data, config, generator)
        optimizer.zero_grad()
        losses["total"].backward()
        optimizer.step()

    generator = torch.Generator().manual_seed(0)
    with FlopCounterMode(display=False) as counter:
        step(generator)
    flops = counter.get_total_flops()
    for _ in range(2):
        step(generator)
    synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        step(generator)
    synchronize()
    seconds = (time.perf_counter() - start) / steps
    return {
        "preset": preset,
        "parameters_m": sum(p.numel() for p in model.parameters()) / 1e6,
        "batch": batch,
        "step_s": seconds,
        "samples_per_s": batch / seconds,
        "gflop_per_step": flops / 1e9,
        "gflop_per_s": flops / 1e9 / seconds,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "threads": torch.get_num_threads(),
        "device": device,
        "peak_gpu_mb": torch.cuda.max_memory_allocated() / 2**20 if device.startswith("cuda") else None,
    }


def matmul_gflops(n: int = 1024, repeats: int = 10) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * n**3 * repeats / (time.perf_counter() - start) / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["micro", "tiny"])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--bf16", action="store_true", help="bf16 autocast (GPUs)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args.steps, args.batch, args.device, args.bf16)))
        return
    print(f"matmul 1024x1024 fp32: {matmul_gflops():.1f} GFLOP/s (threads {torch.get_num_threads()})")
    for preset in args.presets:
        out = subprocess.run(
            [
                sys.executable,
                __file__,
                "--child",
                preset,
                "--steps",
                str(args.steps),
                "--batch",
                str(args.batch),
                "--device",
                args.device,
                *(["--bf16"] if args.bf16 else []),
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"train {r['preset']}: {r['parameters_m']:.2f}M parameters, batch {r['batch']}: {r['step_s'] * 1000:.0f} "
            f"ms/step, "
            f"{r['samples_per_s']:.1f} samples/s, {r['gflop_per_step']:.2f} GFLOP/step = {r['gflop_per_s']:.1f} "
            f"GFLOP/s, peak RSS {r['peak_rss_mb']:.0f} MB"
            + (f", peak GPU memory {r['peak_gpu_mb']:.0f} MB on {r['device']}" if r["peak_gpu_mb"] is not None else "")
        )


if __name__ == "__main__":
    main()
