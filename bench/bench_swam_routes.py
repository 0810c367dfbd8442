"""How many distinct routes SWAM needs: SWAM trained on N training trajectories a style of a larger world, on val.

    python bench/bench_swam_routes.py --world-dir W/outdoor --world-dir W/sidewalk ... --per-style 556 \
        [--steps 2200] [--run-dir runs/synthetic_mix] [--work DIR] [--out docs/results/swam_routes.jsonl]

The larger world is rendered as the default run's was, with more training trajectories a style (`swam world
--preset tiny --style S --train 2223 --test 1`: its first trajectories are the run's own, the rest new routes).
For each --per-style N the bench
1. links N training trajectories a style of each --world-dir, evenly spread and less the run's val trajectories
   (the same names and content), into one world folder a style under --work, with the run's val trajectories as
   val and the world's test ones as test;
2. decodes them into one run (--queries 25 a style), labels its depth with the run's fitted depth network and
   caches its latents with the run's VAE: the same labels and latents as the run's, so only the routes differ;
3. trains SWAM (`swam train --preset P --steps S`, training seed --seed);
4. plans the run's val queries (the test split is never read) from the run's latent cache with both action
   sources, and again with every goal replaced by the next query's (the start-only control: a planner that reads
   the goal must get clearly worse), and appends one JSON line to --out.

Depth labelling and latent caching grow with the routes: on 2 cores, 15 and 33 minutes for 8,896 trajectories.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import json
import os
import pathlib
import shutil
import time

import numpy as np

from stages.cli import main as swam
from stages.run_folder import DEFAULT_RUN_DIR, LATENTS
from swam_pipeline.datasets.splits import selects
from swam_pipeline.evaluation.cached import (
    goals_replaced,
    mean_ate,
    plan_cached_sources,
    planning_rows,
    query_ates,
    true_waypoints,
)
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline import channels
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner

SPLITS_DIR = pathlib.Path("data_splits/synthetic")


def split_names(world: pathlib.Path, split: str) -> list[str]:
    path = world / SPLITS_DIR / split / "traj_names.txt"
    return path.read_text().split() if path.is_file() else []


def link_world(world: pathlib.Path, target: pathlib.Path, per_style: int, held_out: set[str]) -> int:
    """A world folder of `per_style` of `world`'s training trajectories (less `held_out`), the held-out ones as val
    and its test ones; returns the training trajectories linked."""
    train = [name for name in split_names(world, "train") if name not in held_out]
    if per_style > len(train):
        raise SystemExit(f"{world}: {per_style} training trajectories asked, it has {len(train)} (less val)")
    picked = [train[i] for i in np.linspace(0, len(train) - 1, per_style).round().astype(int)]
    val = sorted(name for name in split_names(world, "train") + split_names(world, "val") if name in held_out)
    test = split_names(world, "test")
    target.mkdir(parents=True)
    for name in picked + val + test:
        os.symlink((world / name).resolve(), target / name)
    for item in world.iterdir():
        if item.is_file():
            shutil.copy(item, target / item.name)
    for split, names in (("train", picked), ("val", val), ("test", test)):
        (target / SPLITS_DIR / split).mkdir(parents=True)
        (target / SPLITS_DIR / split / "traj_names.txt").write_text("\n".join(names) + "\n")
    return len(picked)


def score_on_val(checkpoint: pathlib.Path, run_dir: pathlib.Path) -> dict:
    """Val ATE of both action sources, and with every goal replaced by the next query's."""
    val = load_segments(ChannelReader(run_dir / LATENTS), "val")
    rows = planning_rows(val)
    truth = true_waypoints(val, rows)
    planner = Planner.from_pretrained(checkpoint)
    own = plan_cached_sources(planner, val, rows)
    replaced = plan_cached_sources(planner, goals_replaced(val, rows), rows)
    ids = [val.ids[r] for r in rows]
    return {
        "queries": len(rows),
        **{f"val_ate_{source}": mean_ate(waypoints, truth) for source, waypoints in own.items()},
        **{f"val_ate_{source}_goal_replaced": mean_ate(waypoints, truth) for source, waypoints in replaced.items()},
        # Each query's ATE by segment id, so that methods and training runs can be compared pairwise.
        **{
            f"val_query_ates_{source}": dict(zip(ids, query_ates(waypoints, truth).round(6).tolist()))
            for source, waypoints in own.items()
        },
    }


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--world-dir", type=pathlib.Path, action="append", required=True, help="one a style")
    parser.add_argument("--per-style", default="556", help="training trajectories a style, comma-separated")
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--steps", type=int, default=2200, help="SWAM's training steps (the tiny preset's: 550)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--queries", type=int, default=25, help="val and test queries a style of the decoded run")
    parser.add_argument("--work", type=pathlib.Path, default=pathlib.Path("runs/bench_swam_routes"))
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/results/swam_routes.jsonl"))
    args = parser.parse_args(argv)
    decoded = ChannelReader(args.run_dir / "01_decoded.mcap")
    held_out = {r.message.episode for r in decoded.messages([channels.SEGMENT.topic]) if selects(r.message, "val")}
    rows = []
    for per_style in [int(value) for value in args.per_style.split(",")]:
        began = time.perf_counter()
        work = args.work / f"per_style_{per_style}"
        if work.exists():
            raise SystemExit(f"{work} exists: remove it or give another --work")
        worlds = [work / "worlds" / world.name for world in args.world_dir]
        trained = sum(link_world(w, t, per_style, held_out) for w, t in zip(args.world_dir, worlds))
        run = work / "run"
        sources = [argument for world in worlds for argument in ("--data-dir", str(world))]
        steps = [
            ["decode", "--data", "synthetic", *sources, "--queries", str(args.queries), "--run-dir", str(run)],
            ["depth", "--run-dir", str(run), "--backend", "learned", "--weights", str(args.run_dir / "depth_model")],
            ["latents", "--run-dir", str(run), "--vae", str(args.run_dir / "vae")],
            ["train", "--run-dir", str(run), "--preset", args.preset, "--steps", str(args.steps)]
            + ["--seed", str(args.seed)],
        ]
        for command in steps:
            if swam(command) != 0:
                raise SystemExit(f"swam {' '.join(command)} failed")
        row = {
            "training_trajectories": trained,
            "steps": args.steps,
            "preset": args.preset,
            "seed": args.seed,
            **score_on_val(run / "ckpt", args.run_dir),
            "seconds": round(time.perf_counter() - began),
        }
        print(json.dumps(row), flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("a") as out:
            out.write(json.dumps(row) + "\n")
        rows.append(row)
    return rows


if __name__ == "__main__":
    main()
