"""ATE against training minutes, SWAM and GNM, on a pipeline run's data (the issue's budget curve).

    python bench/bench_budget.py --run-dir runs/synthetic [--swam-steps 3000] [--eval-every 500] [--gnm-steps 75,150,300,600,1200]

SWAM: one `tiny` training run of --swam-steps steps on the run's latent cache; every --eval-every
steps its checkpoint plans the evaluation queries (DDIM 5 steps, 1 seed, VGAR) and is scored with
the pipeline's ATE; the x0 estimate of the actions at t = T (the model's posterior mean given start
and goal only) is scored too. The learning-rate schedule is that of the whole run, so an
intermediate point is not exactly a shorter run. GNM: one run per step count (its one-cycle
schedule needs the total). Minutes are training wall-clock minutes on this machine. Prints one
JSON line per point and a table; writes nothing into the run.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import dataclasses
import json
import pathlib
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def swam_points(run_dir: pathlib.Path, steps: int, every: int, queries: int) -> list[dict]:
    from swam_pipeline.datasets.actions import deltas_to_waypoints, unnormalize_deltas
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.metrics import ate
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import TRAIN_PRESETS, action_statistics, build_model, clean_estimate, make_scheduler, train
    from swam_pipeline.proto.swam.episode_pb2 import Segment
    from swam_pipeline.sampling import denoise, make_sampler

    reader = ChannelReader(run_dir / "03_latents.mcap")
    data, evaluation = load_segments(reader, Segment.TRAIN), load_segments(reader, Segment.QUERY)
    batch = evaluation.batch(torch.arange(min(queries, len(evaluation))))
    truth = [deltas_to_waypoints(unnormalize_deltas(a.double().numpy())) for a in batch["actions"]]
    score = lambda actions: float(np.mean([ate(deltas_to_waypoints(unnormalize_deltas(a.astype(np.float64))), t) for a, t in zip(actions, truth)]))  # noqa: E731
    config = dataclasses.replace(TRAIN_PRESETS["tiny"], steps=steps, checkpoint_every=steps)
    model = build_model(config, data.latent_shape[0], action_stats=action_statistics(data))
    scheduler = make_scheduler(config)
    points, clock = [], {"train_s": 0.0, "last": time.perf_counter()}

    @torch.no_grad()
    def evaluate(step: int) -> None:
        model.eval()
        n = len(truth)
        start_depth, goal_depth = batch["start_depth"], batch["goal_depth"]
        out = denoise(model, make_sampler("ddim", scheduler, 5), batch["start_rgb"], batch["goal_rgb"], start_depth, goal_depth, 8, 8, torch.Generator().manual_seed(0))
        planned = model.unstandardize_actions(model.refine_actions(out.action_tokens, out.visual_tokens)).numpy()
        t = torch.full((n,), scheduler.config.num_train_timesteps - 1)
        generator = torch.Generator().manual_seed(1)
        noisy = lambda x: scheduler.add_noise(x, torch.randn(x.shape, generator=generator), t)  # noqa: E731
        actions = noisy(model.standardize_actions(batch["actions"]))
        rgb_condition = model.conditions(batch["start_rgb"], batch["goal_rgb"], 8)
        depth_condition = model.conditions(start_depth, goal_depth, 8)
        x0 = model(noisy(batch["target_rgb"]), rgb_condition, actions, t, noisy(batch["target_depth"]), depth_condition).actions
        posterior_mean = model.unstandardize_actions(clean_estimate(scheduler, actions, x0, t)).numpy()
        point = {"method": "swam", "steps": step, "train_minutes": round(clock["train_s"] / 60, 2), "ate": round(score(planned), 4),
                 "ate_posterior_mean": round(score(posterior_mean), 4), "queries": n}
        print(json.dumps(point), flush=True)
        points.append(point)
        model.train()

    def on_step(record) -> None:
        now = time.perf_counter()
        clock["train_s"] += now - clock["last"]
        if (record.step + 1) % every == 0 or record.step + 1 == steps:
            evaluate(record.step + 1)
        clock["last"] = time.perf_counter()

    with tempfile.TemporaryDirectory() as folder:
        train(model, data, config, pathlib.Path(folder) / "ckpt", resume=False, on_step=on_step)
    return points


def gnm_points(run_dir: pathlib.Path, step_counts: list[int]) -> list[dict]:
    from swam_pipeline.baselines import GNM_PRESETS, GNMPolicy, load_planning_set, train_gnm
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.metrics import ate
    from swam_pipeline.proto.swam.episode_pb2 import Segment

    decoded = ChannelReader(run_dir / "01_decoded.mcap")
    kwargs, config = GNM_PRESETS["tiny"]
    size = tuple(GNMPolicy(**kwargs).config.image_size)
    training, queries = load_planning_set(decoded, Segment.TRAIN, size, 1000), load_planning_set(decoded, Segment.QUERY, size)
    points = []
    for steps in step_counts:
        model = GNMPolicy(**kwargs)
        result = train_gnm(model, training, dataclasses.replace(config, steps=steps))
        planned = model.plan(queries.frames[queries.start_rows], queries.frames[queries.goal_rows])
        point = {"method": "gnm", "steps": steps, "train_minutes": round(result["seconds"] / 60, 2),
                 "ate": round(float(np.mean([ate(p, t) for p, t in zip(planned, queries.waypoints)])), 4), "queries": len(queries)}
        print(json.dumps(point), flush=True)
        points.append(point)
    return points


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=pathlib.Path("runs/synthetic"), help="a `make pipeline` run (01_decoded, 03_latents)")
    parser.add_argument("--swam-steps", type=int, default=3000)
    parser.add_argument("--eval-every", type=int, default=500)
    parser.add_argument("--gnm-steps", default="75,150,300,600,1200")
    parser.add_argument("--queries", type=int, default=100)
    parser.add_argument("--skip", choices=["swam", "gnm"], help="leave one method out")
    args = parser.parse_args()
    for name in ("01_decoded.mcap", "03_latents.mcap"):
        if not (args.run_dir / name).is_file():
            print(f"bench_budget: {args.run_dir / name} is missing: run `make pipeline` first", file=sys.stderr)
            return 2
    points = []
    if args.skip != "gnm":
        points += gnm_points(args.run_dir, [int(s) for s in args.gnm_steps.split(",")])
    if args.skip != "swam":
        points += swam_points(args.run_dir, args.swam_steps, args.eval_every, args.queries)
    print("\n| method | steps | training minutes | ATE | ATE of the posterior mean at t = T |\n|---|---|---|---|---|")
    for p in points:
        print(f"| {p['method']} | {p['steps']} | {p['train_minutes']:.1f} | {p['ate']:.3f} | {p.get('ate_posterior_mean', '—')} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
