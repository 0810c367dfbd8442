"""Do SWAM's predicted frames show the scene? Measured on the val queries as training goes.

    python bench/bench_frames.py --run-dir runs/synthetic_mix --minutes 4 [--set learning_rate=1e-3]
        [--model patch_size=2]

Trains SWAM (the preset's configuration with --set / --model overrides) on the run's latent cache
under a wall-clock budget and, every --eval-every steps and at the end, prints for the val queries
(the test split is never read):

- goal slot: the model's one-step estimate of the clean last frame (the goal, whose latent is
  given in that very slot of the condition) at t = T, decoded, as PSNR against the true goal frame,
  beside the VAE's own reconstruction of it (the ceiling);
- x0 error: the latent mean squared error of the one-step clean estimate of frames 1-7 at several t;
- sampled frames: DDIM samples at the planner's temperature, decoded, PSNR and SSIM on frames 1-7
  against the true frames, with the trivial predictors (copying the start frame, blending start and
  goal) beside them;
- the val ATE of the diffusion's own actions and of VGAR's, the mean path's, and the condition diagnostics
  (swam_pipeline.evaluation.diagnostics: the plan's change when the goal is replaced, as a fraction of the true
  change).

At the end it also samples with leading and trailing spacing at 5, 25 and 100 steps.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import dataclasses
import json
import pathlib
import tempfile
import time

import numpy as np
import torch

from swam_pipeline import channels
from swam_pipeline.baselines.mean_path import mean_path
from swam_pipeline.evaluation.diagnostics import condition_diagnostics
from swam_pipeline.evaluation import mean_ate, plan_cached_sources, planning_rows, true_waypoints
from swam_pipeline.frames import frames_at
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.metrics import psnr, ssim
from swam_pipeline.model.data import load_segments
from swam_pipeline.model.training import (
    TRAIN_PRESETS,
    action_statistics,
    build_model,
    clean_estimate,
    make_scheduler,
    noise_batch,
    train,
)
from swam_pipeline.model.transformer import SWAMTransformer, blend_latents
from swam_pipeline.planner import DEFAULT_NOISE_SCALE, Planner
from swam_pipeline.sampling import denoise, make_sampler, query_seed
from swam_pipeline.vae import decode, load_vae, tensor_to_rgb
from stages.arguments import key_value_overrides  # noqa: E402
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402

SCORED = slice(0, 7)  # frames 1-7: frame 8 is the goal, an input
ONE_STEP_T = (999, 750, 500, 250, 50)


def append_json_line(path: pathlib.Path | None, summary: dict) -> None:
    """Append a bench's summary to `path` as one JSON line (nothing when no path is given)."""
    if path is not None:
        with path.open("a") as handle:
            handle.write(json.dumps(summary) + "\n")


class ValFrames:
    """The val queries' latents and true frames, and the trivial predictors' scores on them."""

    def __init__(self, run_dir: pathlib.Path, segments, rows: list[int], vae):
        self.segments, self.rows, self.vae = segments, rows, vae
        decoded = ChannelReader(run_dir / "01_decoded.mcap")
        self.frames = [
            frames_at(decoded, channels.CAMERA_IMAGE, segments.frame_stamps[row]) for row in rows
        ]  # start .. goal
        batch = segments.batch(torch.tensor(rows))
        self.batch = batch
        with torch.no_grad():
            goal_recon = tensor_to_rgb(decode(vae, batch["goal_rgb"][:, None]))[:, 0]
        self.vae_goal_psnr = float(np.mean([psnr(r, f[-1], 255.0) for r, f in zip(goal_recon, self.frames)]))
        blend, copy = [], []
        for f in self.frames:
            start, goal, steps = f[0].astype(np.float64), f[-1].astype(np.float64), len(f) - 1
            copy.append(np.mean([psnr(start, t, 255.0) for t in f[1:8]]))
            blend.append(
                np.mean([psnr(np.round((1 - k / steps) * start + k / steps * goal), f[k], 255.0) for k in range(1, 8)])
            )
        self.floors = {"copy_start": float(np.mean(copy)), "blend": float(np.mean(blend))}
        self.floors["latent_blend"] = self.frame_scores(
            blend_latents(batch["start_rgb"], batch["goal_rgb"], batch["target_rgb"].shape[1])
        )["psnr"]

    def decoded(self, latents: torch.Tensor) -> np.ndarray:
        """[B, F, C, h, w] RGB latents -> [B, F, H, W, 3] uint8, each frame decoded alone (as it was encoded)."""
        with torch.no_grad():
            return tensor_to_rgb(decode(self.vae, latents.flatten(0, 1)[:, None]))[:, 0].reshape(
                *latents.shape[:2], *self.frames[0].shape[1:]
            )

    def frame_scores(self, latents: torch.Tensor) -> dict:
        predicted = self.decoded(latents)
        return {
            "psnr": float(
                np.mean(
                    [
                        np.mean([psnr(p, t, 255.0) for p, t in zip(pr[SCORED], f[1:][SCORED])])
                        for pr, f in zip(predicted, self.frames)
                    ]
                )
            ),
            "ssim": float(
                np.mean(
                    [
                        np.mean([ssim(p, t, 255.0) for p, t in zip(pr[SCORED], f[1:][SCORED])])
                        for pr, f in zip(predicted, self.frames)
                    ]
                )
            ),
            "goal_psnr": float(np.mean([psnr(pr[-1], f[-1], 255.0) for pr, f in zip(predicted, self.frames)])),
        }


@torch.no_grad()
def one_step(model: SWAMTransformer, scheduler, val: ValFrames) -> dict:
    """Latent MSE of the one-step clean estimate of frames 1-7 per t, and the decoded goal slot's PSNR at t = T."""
    b = val.batch
    generator = torch.Generator().manual_seed(0)
    result = {}
    for t in ONE_STEP_T:
        timesteps = torch.full((len(val.rows),), t, dtype=torch.long)
        noised = noise_batch(model, scheduler, b, timesteps, generator, model.config.use_depth)
        out = model(**noised.inputs)
        x0 = noised.latents("rgb", clean_estimate(scheduler, noised.inputs["noisy_rgb"], out.rgb, timesteps))
        result[f"x0_mse@{t}"] = float(((x0 - b["target_rgb"])[:, SCORED] ** 2).mean())
        result[f"goal_mse@{t}"] = float(((x0 - b["target_rgb"])[:, -1] ** 2).mean())
        if t == ONE_STEP_T[0]:
            result["goal_psnr@T"] = val.frame_scores(x0)["goal_psnr"]
    return result


@torch.no_grad()
def sampled(model: SWAMTransformer, scheduler, val: ValFrames, sampler: str, steps: int, spacing: str) -> dict:
    b = val.batch
    rgb = []
    for i, row in enumerate(val.rows):
        pick = lambda key: b[key][i : i + 1]  # noqa: E731
        depth = model.config.use_depth
        out = denoise(
            model,
            make_sampler(sampler, scheduler, steps, spacing),
            pick("start_rgb"),
            pick("goal_rgb"),
            pick("start_depth") if depth else None,
            pick("goal_depth") if depth else None,
            b["target_rgb"].shape[1],
            model.config.horizon,
            torch.Generator().manual_seed(query_seed(0, val.segments.ids[row])),
            noise_scale=DEFAULT_NOISE_SCALE,
        )
        rgb.append(out.rgb[0])
    return val.frame_scores(torch.stack(rgb))


def evaluate(model, scheduler, val: ValFrames, vae, spacing: float, settings) -> dict:
    was_training = model.training
    model.eval()
    result = one_step(model, scheduler, val)
    for sampler, steps, timestep_spacing in settings:
        scores = sampled(model, scheduler, val, sampler, steps, timestep_spacing)
        result |= {f"{key}[{sampler}{steps}{timestep_spacing[0]}]": value for key, value in scores.items()}
    planner = Planner(model, vae, scheduler, spacing, sampler="ddim", steps=5, timestep_spacing="trailing")
    planned = plan_cached_sources(planner, val.segments, val.rows, 0)
    truth = true_waypoints(val.segments, val.rows)
    result |= {f"ate[{source}]": mean_ate(p, truth) for source, p in planned.items()}
    result["ate[mean_path]"] = mean_ate(val.mean_path, truth)
    planner.action_source = "diffusion"
    diagnostics = condition_diagnostics(planner, val.segments, val.rows, truth)
    result["sensitivity[goal_replaced]"] = diagnostics["goal_replaced"]
    result |= {f"x0_ate[{key}]": value for key, value in diagnostics["x0_ate"].items()}
    model.train(was_training)
    return result


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--minutes", type=float, default=4.0, help="training budget")
    parser.add_argument("--steps", type=int, help="train this many steps instead of a budget")
    parser.add_argument("--eval-every", type=int, default=0, help="steps between evaluations (0: at the end only)")
    parser.add_argument("--queries", type=int, default=32, help="val queries")
    parser.add_argument("--set", nargs="*", default=[], help="TrainConfig overrides, key=value")
    parser.add_argument("--model", nargs="*", default=[], help="SWAMTransformer config overrides, key=value")
    parser.add_argument(
        "--final-sweep",
        action="store_true",
        help="at the end, sample with leading/trailing spacing at 5, 25 and 100 steps",
    )
    parser.add_argument("--json", type=pathlib.Path, help="append the results as one JSON line to this file")
    parser.add_argument("--label", default="")
    args = parser.parse_args(argv)

    latents = ChannelReader(args.run_dir / "03_latents.mcap")
    data, val_segments = load_segments(latents, "train"), load_segments(latents, "val")
    vae = load_vae(args.run_dir / "vae").eval()
    rows = planning_rows(val_segments, args.queries)
    val = ValFrames(args.run_dir, val_segments, rows, vae)
    val.mean_path = mean_path(true_waypoints(data, planning_rows(data)))
    spacing = float(val_segments.spacing[0])
    overrides = key_value_overrides(args.set)
    budget = {"budget_s": 0.0, "steps": args.steps} if args.steps else {"budget_s": args.minutes * 60.0}
    config = dataclasses.replace(TRAIN_PRESETS[args.preset], checkpoint_every=10**9, **budget, **overrides)
    model_overrides = key_value_overrides(args.model)
    shape = SWAMTransformer.load_config_from_preset(config.preset)
    torch.manual_seed(config.seed)
    model = (
        SWAMTransformer(**{**shape, **config.model_kwargs(), **action_statistics(data), **model_overrides})
        if model_overrides
        else build_model(config, data.latent_shape[0], action_stats=action_statistics(data))
    )
    scheduler = make_scheduler(config)
    print(
        f"{args.label or 'run'}: {len(data)} train segments, {len(rows)} VAL queries (test is not read); trivial "
        f"floors on frames 1-7: "
        f"copy start {val.floors['copy_start']:.2f} dB, blend {val.floors['blend']:.2f} dB, latent blend "
        f"{val.floors['latent_blend']:.2f} dB; VAE's own goal {val.vae_goal_psnr:.2f} dB; "
        f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters",
        flush=True,
    )
    settings = [("ddim", 5, "trailing")]
    history, began, losses = [], time.perf_counter(), []

    def report(step: int, final: bool = False) -> None:
        result = {
            "step": step,
            "seconds": round(time.perf_counter() - began, 1),
            "loss": {k: float(np.mean([record[k] for record in losses[-50:]])) for k in losses[-1]},
        }
        sweep = (
            [(s, n, sp) for sp in ("leading", "trailing") for n in (5, 25, 100) for s in ("ddim",)]
            if final and args.final_sweep
            else settings
        )
        result |= evaluate(model, scheduler, val, vae, spacing, sweep)
        history.append(result)
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in result.items()}), flush=True)

    def on_step(record) -> None:
        losses.append(record.losses)
        if args.eval_every and (record.step + 1) % args.eval_every == 0:
            report(record.step + 1)

    with tempfile.TemporaryDirectory() as folder:
        train(model, data, config, pathlib.Path(folder) / "ckpt", resume=False, on_step=on_step)
    report(len(losses), final=True)
    summary = {
        "label": args.label,
        "set": overrides,
        "model": model_overrides,
        "floors": val.floors,
        "vae_goal_psnr": val.vae_goal_psnr,
        "history": history,
    }
    append_json_line(args.json, summary)
    return summary


if __name__ == "__main__":
    main()
