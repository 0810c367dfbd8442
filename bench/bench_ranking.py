"""Several samples per query, the plan picked by the model's own predicted frames: what it buys on the val queries.

    python bench/bench_ranking.py --run-dir runs/synthetic_mix [--ckpt DIR] [--limit 50] [--samples 8]
        [--scales 0.25,1]

For each temperature (the initial noise's scale) it draws --samples samples of every val query in one batch with
the checkpoint's sampler and prints the val ATE (waypoint units) of

- one sample (the first: what `--samples 1` plans);
- the sample each ranking of `sampling.RANKINGS` picks among the first k, for k = 2, 4, ... --samples: "goal" (the
  predicted last frame nearest the goal's latent, as NWM ranks its candidates by the goal image), "medoid" (the
  path nearest the others', which uses no frames);
- the best of k by its true ATE (oracle: it reads the true path; the ceiling of any ranking);

and, per query, the rank correlation between the goal ranking's score and the sample's ATE (near 0: the predicted
frames say nothing about which actions are right). Then it times one plan with 1 and with --samples samples (the
denoising pass, batched). The test split is never read.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import pathlib
import time

import numpy as np
import torch

from swam_pipeline.evaluation import planning_rows, true_waypoints
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.metrics import ate
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner, actions_to_plan_arrays
from swam_pipeline.sampling import RANKINGS, denoise, query_seed, sample_scores
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402


def _rank_correlation(a: np.ndarray, b: np.ndarray) -> float:
    ranks = lambda x: np.argsort(np.argsort(x)).astype(float)
    ra, rb = ranks(a), ranks(b)
    if ra.std() == 0 or rb.std() == 0:
        return 0.0
    return float(np.corrcoef(ra, rb)[0, 1])


def draw_samples(planner: Planner, batch: dict, samples: int, seed: int):
    """`samples` joint samples of one query in one batch: (Denoised, waypoints [K, 8, 2])."""
    use_depth = planner.model.config.use_depth
    keys = ("start_rgb", "goal_rgb", "start_depth", "goal_depth")
    conditions = [
        batch[key].expand(samples, *batch[key].shape[1:]) if use_depth or "depth" not in key else None for key in keys
    ]
    with torch.no_grad():
        out = denoise(
            planner.model,
            planner.make_sampler(),
            *conditions,
            planner.latent_frames,
            planner.model.config.horizon,
            torch.Generator().manual_seed(int(seed)),
            noise_scale=planner.noise_scale,
            final_tokens=False,
        )
    actions = out.actions.clamp(-1.0, 1.0).cpu().numpy()
    return out, np.stack([actions_to_plan_arrays(a, 1.0)[1] for a in actions])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--ckpt", type=pathlib.Path, help="default: <run-dir>/ckpt")
    parser.add_argument("--limit", type=int, default=50, help="val queries")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--scales", default="0.25,0.5,1")
    parser.add_argument("--time-queries", type=int, default=10, help="queries timed at 1 and --samples samples")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    val = load_segments(ChannelReader(args.run_dir / "03_latents.mcap"), "val")
    rows = planning_rows(val, args.limit)
    truth = true_waypoints(val, rows)
    planner = Planner.from_pretrained(args.ckpt or args.run_dir / "ckpt")
    ks = [k for k in (1, 2, 4, 8, 16, 32, 64) if k <= args.samples]
    print(
        f"{len(rows)} VAL queries of {args.run_dir} (the test split is not read), {args.samples} samples each, "
        f"{planner.sampler} {planner.num_steps} steps; ATE in waypoint units",
        flush=True,
    )
    results: dict = {}
    for scale in [float(s) for s in args.scales.split(",")]:
        planner.noise_scale = scale
        picked = {(ranking, k): [] for ranking in (*RANKINGS, "oracle") for k in ks}
        correlations = []
        for row, true_path in zip(rows, truth):
            batch = val.batch(torch.tensor([row]), planner.device)
            out, paths = draw_samples(planner, batch, args.samples, query_seed(args.seed, val.ids[row]))
            errors = np.array([ate(path, true_path) for path in paths])
            goal_scores = sample_scores(out, batch["goal_rgb"], "goal").cpu().numpy()
            correlations.append(_rank_correlation(goal_scores, errors))
            for k in ks:
                subset = out.select(slice(0, k)) if k > 1 else None
                for ranking in RANKINGS:
                    best = 0 if k == 1 else int(sample_scores(subset, batch["goal_rgb"], ranking).argmin())
                    picked[ranking, k].append(errors[best])
                picked["oracle", k].append(errors[:k].min())
        results[scale] = {f"{ranking}@{k}": float(np.mean(v)) for (ranking, k), v in picked.items()}
        results[scale]["goal_score_vs_ate_rank_correlation"] = float(np.mean(correlations))
        print(f"noise scale {scale:4.2f}: one sample {results[scale]['goal@1']:.3f}", flush=True)
        for k in ks[1:]:
            print(
                f"  k={k:2d}: "
                + ", ".join(f"{ranking} {results[scale][f'{ranking}@{k}']:.3f}" for ranking in RANKINGS)
                + f", oracle best of k {results[scale][f'oracle@{k}']:.3f}",
                flush=True,
            )
        print(f"  rank correlation of the goal score with ATE: {np.mean(correlations):+.3f}", flush=True)
    timing = {}
    for k in sorted({1, args.samples}) if args.time_queries else ():
        planner.samples = k
        seconds = []
        for row in rows[: args.time_queries + 1]:
            batch = val.batch(torch.tensor([row]), planner.device)
            began = time.perf_counter()
            with torch.no_grad():
                planner.denoise_latents(
                    batch["start_rgb"], batch["goal_rgb"], batch["start_depth"], batch["goal_depth"], 0, False
                )
            seconds.append(time.perf_counter() - began)
        timing[k] = float(np.median(seconds[1:]))
        print(f"denoising one plan with {k} sample(s): {timing[k]:.3f} s (median of {len(seconds) - 1})", flush=True)
    return {"ate": results, "seconds": timing}


if __name__ == "__main__":
    main()
