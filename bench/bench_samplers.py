"""Which sampler, step count and timestep spacing should `swam denoise` use? Chosen on the val queries.

    python bench/bench_samplers.py --run-dir runs/synthetic_mix [--limit 100] [--seeds 2]

For each setting, plans the run's val queries with its checkpoint from the latent cache (as `swam
denoise` + `swam refine` do, each query its own noise, no frames decoded) and prints the ATE against
the true 8 waypoints of the plans from VGAR and of the diffusion's own actions (waypoint units; the
mean path's beside it), the denoising time per query, and the setting with the lowest val ATE. The
test queries are never read: the default is chosen here, and `swam score` alone reads test.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import pathlib
import time

import numpy as np

from swam_pipeline.baselines.mean_path import mean_path
from swam_pipeline.evaluation import mean_ate, plan_cached_sources, planning_rows, true_waypoints
from swam_pipeline.planner import ACTION_SOURCES
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402

SETTINGS = [
    ("ddim", 5, "leading"),
    ("ddim", 5, "trailing"),
    ("ddim", 5, "linspace"),
    ("ddim", 10, "leading"),
    ("ddim", 10, "trailing"),
    ("ddim", 25, "trailing"),
    ("dpm++", 5, "trailing"),
    ("dpm++", 10, "trailing"),
    ("ddpm", 100, "trailing"),
]


def parse_setting(text: str) -> tuple[str, int, str]:
    sampler, steps, *spacing = text.split(":")
    return sampler, int(steps), spacing[0] if spacing else "leading"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--ckpt", type=pathlib.Path, help="default: <run-dir>/ckpt")
    parser.add_argument("--limit", type=int, default=100, help="val queries")
    parser.add_argument("--seeds", type=int, default=1, help="sampling seeds per query")
    parser.add_argument("--noise-scale", type=float, help="sampling temperature (default: the planner's)")
    parser.add_argument(
        "--settings", nargs="*", help="sampler:steps[:spacing] triples, e.g. ddim:10:trailing dpm++:20"
    )
    args = parser.parse_args(argv)
    settings = [parse_setting(s) for s in args.settings] if args.settings else SETTINGS
    latents = ChannelReader(args.run_dir / "03_latents.mcap")
    val, train = load_segments(latents, "val"), load_segments(latents, "train")
    rows = planning_rows(val, args.limit)
    truth = true_waypoints(val, rows)
    mean_waypoints = mean_path(true_waypoints(train, planning_rows(train)))
    print(
        f"{len(rows)} VAL queries of {args.run_dir} (the test split is not read), {args.seeds} sampling seed(s); "
        f"mean-path ATE {mean_ate(mean_waypoints, truth):.3f} waypoint units",
        flush=True,
    )
    results = {}
    for sampler, steps, spacing in settings:
        kwargs = {} if args.noise_scale is None else {"noise_scale": args.noise_scale}
        planner = Planner.from_pretrained(
            args.ckpt or args.run_dir / "ckpt", sampler=sampler, steps=steps, timestep_spacing=spacing, **kwargs
        )
        began = time.perf_counter()
        planned = [plan_cached_sources(planner, val, rows, seed) for seed in range(args.seeds)]
        seconds = (time.perf_counter() - began) / (len(rows) * args.seeds)
        for source in ACTION_SOURCES:
            scores = [mean_ate(p[source], truth) for p in planned]
            results[(sampler, steps, spacing, source)] = (float(np.mean(scores)), seconds)
            print(
                f"  {sampler:5s} {steps:4d} steps, {spacing:8s}, actions from {source:9s}: val ATE "
                f"{np.mean(scores):.3f}"
                + (f" (seeds {', '.join(f'{s:.3f}' for s in scores)})" if args.seeds > 1 else "")
                + f", {seconds:.3f} s per query",
                flush=True,
            )
    best = min(results, key=lambda key: results[key][0])
    print(
        f"lowest val ATE: {best[0]} {best[1]} steps, {best[2]} spacing, actions from {best[3]} "
        f"({results[best][0]:.3f})"
    )
    return {":".join(map(str, key)): value for key, value in results.items()}


if __name__ == "__main__":
    main()
