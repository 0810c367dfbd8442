"""What the released models cost a query on this machine, at their published sizes (deterministic weights of the
released shapes: the arithmetic is the released models', the outputs are not).

    python bench/bench_released.py [--threads 2] [--repeats 3] [--out docs/results/released_cost.jsonl] [--load TEXT]

Times one plan of GNM, ViNT and NoMaD (10 U-Net steps) as `swam baselines --official-weights` makes it, one forward
pass of NWM's CDiT-XL/2 on 224-pixel frames with 4 context frames, and one encoding (4 frames) and decoding (1 frame)
of sd-vae-ft-ema at its size; then prints what NWM's planners cost a query at NWM's settings (250 denoising steps a
frame, 8 frames a rollout, one frame at a time): NWM+NoMaD x16 (16 rollouts) and NWM's CEM (120 samples, 3 repeats).
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import json
import os
import pathlib
import time

import numpy as np
import torch
from diffusers import AutoencoderKL

from swam_pipeline.baselines.official import CDiT, GNM, NoMaD, ViNT
from swam_pipeline.baselines.official.deterministic import fill_deterministic
from swam_pipeline.baselines.official.planners import RELEASED_POLICIES, ReleasedPolicy
from swam_pipeline.baselines.official.world import NWM_DIFFUSION_STEPS, NWMCEMSettings
from swam_pipeline.datasets.actions import HORIZON

# sd-vae-ft-ema's config.json (stabilityai/sd-vae-ft-ema), the architecture diffusers builds from it.
SD_VAE_FT_EMA = dict(
    in_channels=3,
    out_channels=3,
    down_block_types=["DownEncoderBlock2D"] * 4,
    up_block_types=["UpDecoderBlock2D"] * 4,
    block_out_channels=[128, 256, 512, 512],
    layers_per_block=2,
    latent_channels=4,
    sample_size=256,
)


def seconds(run, repeats: int) -> float:
    """The fastest of `repeats` timed calls after one untimed."""
    run()
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        run()
        times.append(time.perf_counter() - began)
    return min(times)


class OneQuery:
    """A planning set of one query whose context and goal frames are noise at the model's size."""

    def __init__(self, size: tuple[int, int]):
        rng = np.random.default_rng(0)
        self.frames = rng.integers(0, 256, (7, *size, 3), dtype=np.uint8)
        self.start_rows, self.goal_rows, self.first_rows = np.array([5]), np.array([6]), np.array([0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=pathlib.Path, help="append the figures as one JSON row")
    parser.add_argument("--load", default="none", help="what else ran on the machine, for the row")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    row = {
        "date": time.strftime("%Y-%m-%d"),
        "machine": f"{os.cpu_count()} cores, {'a GPU' if torch.cuda.is_available() else 'no GPU'} (CPU timings)",
        "load": args.load,
        "threads": args.threads,
        "torch": torch.__version__,
    }
    with torch.no_grad():
        for name, build in (("gnm", GNM), ("vint", ViNT), ("nomad", NoMaD)):
            policy = ReleasedPolicy(name, fill_deterministic(build()))
            query = OneQuery(RELEASED_POLICIES[name].image_size)
            row[f"{name}_plan_s"] = seconds(lambda: policy.plan(query, 0, seed=0), args.repeats)
            print(f"{name}: a plan {row[f'{name}_plan_s']:.3f} s")
        cdit = fill_deterministic(CDiT.from_size("CDiT-XL/2", context_size=4, input_size=28))
        x, x_cond = torch.randn(1, 4, 28, 28), torch.randn(1, 4, 4, 28, 28)
        t, y, rel_t = torch.tensor([500]), torch.zeros(1, 3), torch.tensor([1 / 128])
        row["cdit_xl_forward_s"] = seconds(lambda: cdit(x, t, y, x_cond, rel_t), args.repeats)
        print(f"CDiT-XL/2: a forward pass (224 px, 4 context frames, batch 1) {row['cdit_xl_forward_s']:.2f} s")
        vae = fill_deterministic(AutoencoderKL(**SD_VAE_FT_EMA))
        frames, latent = torch.rand(4, 3, 224, 224) * 2 - 1, torch.randn(1, 4, 28, 28)
        row["sd_vae_encode_4_s"] = seconds(lambda: vae.encode(frames).latent_dist.sample(), args.repeats)
        row["sd_vae_decode_1_s"] = seconds(lambda: vae.decode(latent).sample, args.repeats)
        print(
            f"sd-vae-ft-ema: encoding 4 frames {row['sd_vae_encode_4_s']:.2f} s, "
            f"decoding 1 {row['sd_vae_decode_1_s']:.2f} s"
        )
    frame = NWM_DIFFUSION_STEPS * row["cdit_xl_forward_s"] + row["sd_vae_encode_4_s"] + row["sd_vae_decode_1_s"]
    rollout = HORIZON * frame
    cem = NWMCEMSettings()
    row |= {
        "nwm_frame_s": frame,
        "nwm_rollout_s": rollout,
        "nwm_nomad_x16_query_s": 16 * rollout,
        "nwm_cem_query_s": cem.samples * cem.repeats * cem.iterations * rollout,
    }
    print(
        f"NWM at its settings, one rollout after another (batching trades memory for little on a CPU): a frame "
        f"{frame:.0f} s, a rollout of {HORIZON} {rollout / 3600:.2f} h; a query: NWM+NoMaD x16 "
        f"{row['nwm_nomad_x16_query_s'] / 3600:.1f} h, NWM's CEM ({cem.samples} x {cem.repeats}) "
        f"{row['nwm_cem_query_s'] / 86400:.0f} days"
    )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("a") as out:
            out.write(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}) + "\n")


if __name__ == "__main__":
    main()
