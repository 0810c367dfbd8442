"""Planning ATE on the val queries against the sampling temperature.

The temperature is the initial noise's scale, `swam denoise --noise-scale`.

    python bench/bench_temperature.py --run-dir runs/synthetic_mix [--limit 100] [--seeds 2]
        [--scales 0,0.25,0.5,0.75,1]

Plans the run's val queries with its checkpoint from the latent cache (each query its own noise,
VGAR applied) at each temperature and prints the ATE (waypoint units, the NWM protocol's) and the
lowest. The default temperature is chosen here; the test queries are never read. (nomad's
temperature is chosen on val by `swam baselines` itself.)
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import pathlib

import numpy as np

from swam_pipeline.evaluation import mean_ate, plan_cached, planning_rows, true_waypoints
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--ckpt", type=pathlib.Path, help="default: <run-dir>/ckpt")
    parser.add_argument("--limit", type=int, default=100, help="val queries")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--scales", default="0,0.25,0.5,0.75,1")
    parser.add_argument("--timestep-spacing", help="default: the planner's")
    args = parser.parse_args(argv)
    val = load_segments(ChannelReader(args.run_dir / "03_latents.mcap"), "val")
    rows = planning_rows(val, args.limit)
    truth = true_waypoints(val, rows)
    print(
        f"{len(rows)} VAL queries of {args.run_dir} (the test split is not read), {args.seeds} seed(s), "
        "ATE in waypoint units",
        flush=True,
    )
    planner = Planner.from_pretrained(
        args.ckpt or args.run_dir / "ckpt",
        **({"timestep_spacing": args.timestep_spacing} if args.timestep_spacing else {}),
    )
    results = {}
    for scale in [float(s) for s in args.scales.split(",")]:
        planner.noise_scale = scale
        per_seed = [mean_ate(plan_cached(planner, val, rows, seed), truth) for seed in range(args.seeds)]
        results[scale] = float(np.mean(per_seed))
        print(
            f"noise scale {scale:4.2f}: val ATE {results[scale]:.3f}"
            + (f" (seeds: {', '.join(f'{x:.3f}' for x in per_seed)})" if args.seeds > 1 else ""),
            flush=True,
        )
    best = min(results, key=results.get)
    print(f"lowest val ATE at noise scale {best} ({results[best]:.3f})")
    return results


if __name__ == "__main__":
    main()
