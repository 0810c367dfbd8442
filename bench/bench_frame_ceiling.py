"""How far do a run's trained models' frames get, and is it the data or the fit? No training: the run's checkpoints.

    python bench/bench_frame_ceiling.py --run-dir runs/synthetic_mix [--queries 100]

On the val queries and on as many training segments (data the models were fitted on; the test split
is never read), PSNR and SSIM on frames 1-7 against the true frames of:

- the VAE's reconstruction of the true frames: the ceiling of any model of these latents;
- copying the start frame, blending start and goal in pixels and in latents: the floors;
- SWAM's one-step clean estimate at t = T (its mean given start and goal) and its DDIM samples at
  the planner's settings;
- the run's world model (nwm_nomad's) rolled out with the true actions, at temperature 1 (as the
  NWM planners rank) and at the planner's: an oracle of the motion, what the frames reach when
  the path is known.

The same figures on training segments tell under-fitting (no better where it was trained) from
failing to generalise.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import json
import pathlib
import sys

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from bench_frames import ValFrames, sampled  # noqa: E402
from swam_pipeline.evaluation import planning_rows  # noqa: E402
from swam_pipeline.mcap_io import ChannelReader  # noqa: E402
from swam_pipeline.model.data import load_segments  # noqa: E402
from swam_pipeline.model.training import clean_estimate, noise_batch  # noqa: E402
from swam_pipeline.planner import DEFAULT_NOISE_SCALE, Planner  # noqa: E402
from swam_pipeline.sampling import denoise, query_seed  # noqa: E402
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402


@torch.no_grad()
def one_step_frames(planner: Planner, frames: ValFrames) -> dict:
    """Frame scores of SWAM's one-step clean estimate at t = T."""
    model, scheduler = planner.model, planner.training_scheduler
    t = torch.full((len(frames.rows),), scheduler.config.num_train_timesteps - 1, dtype=torch.long)
    noised = noise_batch(model, scheduler, frames.batch, t, torch.Generator().manual_seed(0), model.config.use_depth)
    out = model(**noised.inputs)
    return frames.frame_scores(
        noised.latents("rgb", clean_estimate(scheduler, noised.inputs["noisy_rgb"], out.rgb, t))
    )


@torch.no_grad()
def world_model_frames(world: Planner, frames: ValFrames, noise_scale: float) -> dict:
    """Frame scores of the world model's rollouts with each segment's true actions."""
    batch, rollouts = frames.batch, []
    for i, row in enumerate(frames.rows):
        out = denoise(
            world.model,
            world.make_sampler(),
            batch["start_rgb"][i : i + 1],
            None,
            None,
            None,
            batch["target_rgb"].shape[1],
            batch["actions"].shape[1],
            torch.Generator().manual_seed(query_seed(0, frames.segments.ids[row])),
            given_actions=batch["actions"][i : i + 1],
            noise_scale=noise_scale,
        )
        rollouts.append(out.rgb[0])
    return frames.frame_scores(torch.stack(rollouts))


def measure(run_dir: pathlib.Path, split: str, queries: int, planner: Planner, world: Planner) -> dict:
    segments = load_segments(ChannelReader(run_dir / "03_latents.mcap"), split)
    frames = ValFrames(run_dir, segments, planning_rows(segments, queries), planner.vae)
    sampler = (planner.sampler, planner.steps, planner.timestep_spacing)
    rows = {
        "VAE reconstruction of the true frames (ceiling)": frames.frame_scores(frames.batch["target_rgb"]),
        "copy the start frame": {"psnr": frames.floors["copy_start"]},
        "blend start and goal (pixels)": {"psnr": frames.floors["blend"]},
        "blend start and goal (latents)": {"psnr": frames.floors["latent_blend"]},
        "SWAM, one-step estimate at t = T": one_step_frames(planner, frames),
        f"SWAM, {sampler[0]} {sampler[1]} {sampler[2]}": sampled(
            planner.model, planner.training_scheduler, frames, *sampler
        ),
        "world model given the true actions, temperature 1 (oracle)": world_model_frames(world, frames, 1.0),
        f"world model given the true actions, temperature {DEFAULT_NOISE_SCALE:g} (oracle)": world_model_frames(
            world, frames, DEFAULT_NOISE_SCALE
        ),
    }
    return {"queries": len(frames.rows), "rows": rows}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--queries", type=int, default=100, help="val queries, and as many training segments")
    parser.add_argument("--json", type=pathlib.Path, help="write the results to this file")
    args = parser.parse_args(argv)
    planner = Planner.from_pretrained(args.run_dir / "ckpt")
    world = Planner.from_pretrained(args.run_dir / "world_model", world_model=True)
    results = {split: measure(args.run_dir, split, args.queries, planner, world) for split in ("val", "train")}
    print(f"frames 1-7 of {args.run_dir}: PSNR (dB) / SSIM on val | on training segments")
    for name in results["val"]["rows"]:
        cells = []
        for split in ("val", "train"):
            scores = results[split]["rows"][name]
            cells.append(f"{scores['psnr']:.2f}" + (f" / {scores['ssim']:.3f}" if "ssim" in scores else ""))
        print(f"  {name}: {cells[0]} | {cells[1]}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return results


if __name__ == "__main__":
    main()
