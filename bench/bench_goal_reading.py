"""Does a direct planner read the goal image? GNM or NoMaD under the levers of issue 35, on val only.

    python bench/bench_goal_reading.py --run-dir runs/synthetic_mix \
        [--method gnm|nomad] [--variants plain,rescaled,mirror,rescaled+mirror] [--goal-steps 5,6,7,9,10,11,12]
        [--steps N | --minutes M] [--seed 0] [--train-run RUN_DIR --train-trajectories 540,2000,8000]

With one goal exactly 8 steps after every training start, the start image alone identifies a training segment and
its answer, so nothing makes a planner compare start and goal. Each variant trains the baselines stage's GNM or NoMaD
(its preset, its step count, its early stopping on the val loss; NoMaD plans at temperature 0, the value the stage
chose on val in every measured run) on the run's training segments, changed:

- `plain`: as the baselines stage trains it;
- `rescaled`: each start also paired with goals --goal-steps frames ahead, the path to it at 8 equal steps of time
  (the same ground covered at another speed: `load_planning_set(goal_steps=...)`), so how far the robot goes is
  told by the goal, not the start;
- `mirror`: every training segment also mirrored left to right (frames flipped, the path's y negated);
- `rescaled+mirror`: both.

and prints per variant, on the run's val queries (the test split is never read): steps and segments, the ATE of
its plans, the ATE on as many training segments (fitting against generalising), the mean path's on each, the ATE
with every goal image replaced by the next query's (the start-only control: a planner that reads the goal must get
clearly worse) and the goal-replaced sensitivity (swam_pipeline.evaluation.diagnostics' definition), and the R²
on val of a ridge probe from the head's last hidden layer to the true distance travelled and the goal's bearing
(fitted on the training segments). One JSON line per variant is appended to --out.

How many distinct routes a planner needs: `--train-run` trains on another decoded run's training trajectories (a
world rendered with more of them: `swam world --train N` draws the same first trajectories and then new routes),
less those that are --run-dir's val trajectories, and `--train-trajectories` repeats every variant on that many of
them, evenly spread; val stays --run-dir's.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import dataclasses
import json
import pathlib
import time

import numpy as np
import torch

from swam_pipeline.baselines import GNM_PRESETS, TRAINED_BASELINES, NoMaDPolicy, load_planning_set, mean_path
from swam_pipeline.baselines.data import PlanningSet, mirrored
from swam_pipeline.baselines.oracle import path_length
from swam_pipeline.evaluation.diagnostics import goal_replaced_sensitivity
from swam_pipeline.evaluation import mean_ate, query_ates
from swam_pipeline.mcap_io import ChannelReader
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402
from stages.arguments import key_value_overrides  # noqa: E402

VARIANTS = ("plain", "rescaled", "mirror", "rescaled+mirror")
METHODS = TRAINED_BASELINES
# Training segments the fit and the probe are measured on (a fixed, evenly spread subset).
MEASURED_TRAINING_SEGMENTS = 2000


def _plans_and_features(model, data: PlanningSet, goal_rows: np.ndarray | None = None, batch: int = 256):
    """The plans [S, 8, 2] and the last hidden features of GNM's head (NoMaD's context) [S, hidden] for `data`
    (goals from `goal_rows`)."""
    goal_rows = data.goal_rows if goal_rows is None else goal_rows
    captured = []
    is_nomad = isinstance(model, NoMaDPolicy)
    head = model.observation.head if is_nomad else model.head
    hook = head[-2].register_forward_hook(lambda _, __, output: captured.append(output.detach().double()))
    plan = (lambda s, g: model.plan(s, g, seed=0, temperature=0.0)) if is_nomad else model.plan
    try:
        plans = [
            plan(data.frames[data.start_rows[i : i + batch]], data.frames[goal_rows[i : i + batch]])
            for i in range(0, len(data), batch)
        ]
    finally:
        hook.remove()
    return np.concatenate(plans), torch.cat(captured).numpy()


def _probe_targets(waypoints: np.ndarray) -> np.ndarray:
    """[S, 2]: each path's length (the distance travelled) and its goal's bearing from the start."""
    return np.stack(
        [[path_length(w) for w in waypoints], np.arctan2(waypoints[:, -1, 1], waypoints[:, -1, 0])], axis=1
    )


def ridge_r2(train_x, train_y, test_x, test_y, alpha: float = 1.0) -> list[float]:
    """R² on (test_x, test_y) of a ridge regression fitted on (train_x, train_y), per target column."""
    # features (nearly) constant on the training segments (dead ReLU units, alive on a few rows) carry nothing the fit
    # can use: scaled to zero, not blown up on the held-out rows where they wake
    mean_x, spread = train_x.mean(0), train_x.std(0)
    typical = np.median(spread[spread > 0]) if (spread > 0).any() else 1.0
    scale_x = np.where(spread > 1e-2 * typical, spread, np.inf)
    a, b = (train_x - mean_x) / scale_x, (test_x - mean_x) / scale_x
    a, b = np.hstack([a, np.ones((len(a), 1))]), np.hstack([b, np.ones((len(b), 1))])
    weights = np.linalg.solve(a.T @ a + alpha * np.eye(a.shape[1]), a.T @ train_y)
    residual = ((b @ weights - test_y) ** 2).sum(0)
    return [float(v) for v in 1.0 - residual / ((test_y - test_y.mean(0)) ** 2).sum(0)]


def measure(model, training: PlanningSet, val: PlanningSet, floor: np.ndarray) -> dict:
    measured = training.subset(
        np.linspace(0, len(training) - 1, min(MEASURED_TRAINING_SEGMENTS, len(training))).round()
    )
    planned, features = _plans_and_features(model, val)
    replaced_rows = np.roll(val.goal_rows, -1)
    replaced, _ = _plans_and_features(model, val, replaced_rows)
    fitted, training_features = _plans_and_features(model, measured)
    r2 = ridge_r2(training_features, _probe_targets(measured.waypoints), features, _probe_targets(val.waypoints))
    return {
        "val_ate": mean_ate(planned, val.waypoints),
        "val_ate_goal_replaced": mean_ate(replaced, val.waypoints),
        "goal_replaced_sensitivity": goal_replaced_sensitivity(planned, replaced, val.waypoints),
        "training_ate": mean_ate(fitted, measured.waypoints),
        "mean_path_val_ate": mean_ate(floor, val.waypoints),
        "mean_path_training_ate": mean_ate(floor, measured.waypoints),
        "probe_r2_distance": r2[0],
        "probe_r2_bearing": r2[1],
        # Each query's ATE by segment id, so that methods and training runs can be compared pairwise.
        "val_query_ates": dict(zip(val.ids, query_ates(planned, val.waypoints).round(6).tolist())),
    }


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--method", choices=sorted(METHODS), default="gnm")
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--goal-steps", default="5,6,7,9,10,11,12", help="the rescaled variants' other goal distances")
    parser.add_argument("--steps", type=int, help="training steps (default: the preset's)")
    parser.add_argument("--minutes", type=float, help="a wall-clock training budget instead of a step count")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", choices=sorted(GNM_PRESETS), default="tiny")
    parser.add_argument(
        "--model", nargs="*", default=[], help="the model's config overrides, key=value (e.g. fusion=early)"
    )
    parser.add_argument("--set", nargs="*", default=[], help="BaselineTrainConfig overrides, key=value")
    parser.add_argument(
        "--depth",
        action="store_true",
        help="each frame's estimated depth (the runs' 02_depth.mcap) as a 4th input channel",
    )
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("bench_goal_reading.jsonl"))
    parser.add_argument("--train-run", type=pathlib.Path, help="the decoded run to train on (default: --run-dir)")
    parser.add_argument(
        "--train-trajectories",
        help="train on this many training trajectories, evenly spread, e.g. 540,2000,all",
    )
    args = parser.parse_args(argv)
    variants = args.variants.split(",")
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        parser.error(f"--variants: unknown {unknown[0]!r} (expected some of {', '.join(VARIANTS)})")
    goal_steps = tuple(int(v) for v in args.goal_steps.split(","))

    presets, model_class, train_function = METHODS[args.method]
    kwargs, config = presets[args.preset]
    model_overrides, train_overrides = key_value_overrides(args.model), key_value_overrides(args.set)
    kwargs = {**kwargs, **({"in_channels": 4} if args.depth else {}), **model_overrides}
    config = dataclasses.replace(config, **train_overrides)
    if args.steps is not None:
        config = dataclasses.replace(config, steps=args.steps, budget_s=0.0)
    elif args.minutes is not None:
        config = dataclasses.replace(config, budget_s=60.0 * args.minutes)
    config = dataclasses.replace(config, seed=args.seed)
    size = tuple(kwargs.get("image_size", model_class().config.image_size))
    training_run = args.train_run or args.run_dir

    def depth_of(run: pathlib.Path) -> ChannelReader | None:
        return ChannelReader(run / "02_depth.mcap") if args.depth else None

    val = load_planning_set(ChannelReader(args.run_dir / "01_decoded.mcap"), "val", size, depth=depth_of(args.run_dir))
    decoded = ChannelReader(training_run / "01_decoded.mcap")
    # another rendering of the world repeats the val trajectories under their names: never trained on
    held_out = frozenset(segment.episode for segment in val.segments)
    everything = load_planning_set(
        decoded,
        "train",
        size,
        goal_steps=goal_steps if "rescaled" in args.variants else (),
        exclude_episodes=held_out,
        depth=depth_of(training_run),
    )
    names = sorted({segment.episode for segment in everything.segments})
    given = args.train_trajectories.split(",") if args.train_trajectories else ["all"]
    counts = [len(names) if value == "all" else int(value) for value in given]
    if max(counts) > len(names):
        parser.error(f"--train-trajectories: {max(counts)} asked, the training run has {len(names)}")
    rows = []
    for count in counts:
        picked = {names[i] for i in np.linspace(0, len(names) - 1, count).round().astype(int)}
        rescaled = everything.subset([r for r, s in enumerate(everything.segments) if s.episode in picked])
        plain = rescaled.with_goal_steps()
        floor = mean_path(plain.waypoints)
        print(
            f"{count} training trajectories, {len(plain)} training segments, {len(val)} val queries; mean path val "
            f"ATE {mean_ate(floor, val.waypoints):.3f}",
            flush=True,
        )
        for variant in variants:
            data = rescaled if variant.startswith("rescaled") else plain
            data = mirrored(data) if variant.endswith("mirror") else data
            torch.manual_seed(config.seed)
            model = model_class(**kwargs)
            began = time.perf_counter()
            result = train_function(model, data, config, val=val)
            row = {
                "method": args.method,
                "variant": variant,
                "goal_steps": list(goal_steps) if variant.startswith("rescaled") else [8],
                "seed": config.seed,
                "model": model_overrides,
                "set": train_overrides,
                "depth": args.depth,
                "segments": len(data),
                "training_trajectories": count,
                "training_run": str(training_run),
                "steps": result["steps"],
                "kept_step": result["kept_step"],
                "seconds": round(time.perf_counter() - began, 1),
                **measure(model, plain, val, floor),
            }
            print(
                f"{args.method} {variant}, {count} trajectories: {row['steps']} steps (kept {row['kept_step']}) on "
                f"{row['segments']} segments; val ATE "
                f"{row['val_ate']:.3f} (goal replaced {row['val_ate_goal_replaced']:.3f}, sensitivity "
                f"{row['goal_replaced_sensitivity']:.2f}), training {row['training_ate']:.3f}; mean path "
                f"{row['mean_path_val_ate']:.3f} / {row['mean_path_training_ate']:.3f}; probe R² distance "
                f"{row['probe_r2_distance']:.2f}, bearing {row['probe_r2_bearing']:.2f}",
                flush=True,
            )
            with args.out.open("a") as out:
                out.write(json.dumps(row) + "\n")
            rows.append(row)
    return rows


if __name__ == "__main__":
    main()
