"""ATE against training minutes for every learned method, on a pipeline run's data: the report's main figure.

    python bench/bench_budget.py --run-dir runs/synthetic_mix [--minutes 2,5,10,20] [--queries 50] [--methods
    swam,gnm,nomad,nwm_nomad_x16]

Each method is trained from scratch once per budget, with the same wall-clock budget on this machine
(swam_pipeline.budget: the step count follows from the time of the first steps), as the pipeline trains it (the
presets of --preset, `tiny`; gnm and nomad keep the weights of their best val loss; SWAM's action source, nomad's
temperature and nwm_nomad's candidate temperature are chosen on val). nwm_nomad_x16 plans with the world model and
the nomad of the same budget: its budget is one world model and one nomad. Every trained model plans --queries val
queries and as many test queries (1 sampling seed, each query its own noise); the points go to
<run-dir>/budget.json, which `swam score` draws as the report's first figure (val and test ATE against minutes, one
line a method). The curves choose nothing: the val line is there to be read beside the test line. Runs for hours at the
default budgets (about 40 minutes of training a method); nothing else should run on the machine meanwhile, since
the budgets are wall-clock.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import dataclasses
import datetime
import json
import pathlib
import sys
import tempfile

import numpy as np
import torch

from swam_pipeline.atomic import atomic_write_text
from swam_pipeline.baselines import (
    GNM_PRESETS,
    NOMAD_PRESETS,
    GNMPolicy,
    NoMaDPolicy,
    load_planning_set,
    train_gnm,
    train_nomad,
)
from swam_pipeline.baselines.nomad import TEMPERATURES
from swam_pipeline.baselines.nwm import NWMPlanner, choose_candidate_temperature, ssim_distance
from swam_pipeline.evaluation import mean_ate, planning_rows, true_waypoints
from swam_pipeline.evaluation.cached import plan_cached_sources
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.model.data import load_segments
from swam_pipeline.model.training import (
    TRAIN_PRESETS,
    TRAIN_REPORT_FILE,
    WORLD_MODEL_PRESETS,
    action_statistics,
    build_model,
    make_scheduler,
    train,
)
from swam_pipeline.planner import Planner
from swam_pipeline.sampling import query_seed
from swam_pipeline.evaluation.scores import machine_description
from swam_pipeline.vae import load_vae
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402

METHODS = ("swam", "gnm", "nomad", "nwm_nomad_x16")


class Run:
    """The run's data, loaded once: the latent cache (SWAM, the world model) and the frames (the pixel baselines)."""

    def __init__(self, run_dir: pathlib.Path, queries: int, preset: str = "tiny"):
        self.preset = preset
        latents = ChannelReader(run_dir / "03_latents.mcap")
        self.train_latents = load_segments(latents)
        self.query_latents = {split: load_segments(latents, split) for split in ("val", "test")}
        self.latent_rows = {split: planning_rows(s, queries) for split, s in self.query_latents.items()}
        decoded = ChannelReader(run_dir / "01_decoded.mcap")
        size = tuple(GNMPolicy(**GNM_PRESETS[preset][0]).config.image_size)
        self.training = load_planning_set(decoded, "train", size, 1000)
        self.queries = {}
        for split in ("val", "test"):
            frames = load_planning_set(decoded, split, size)
            pick = np.unique(np.linspace(0, len(frames) - 1, min(queries, len(frames))).round().astype(int))
            self.queries[split] = (frames, pick)
        self.vae = load_vae(pathlib.Path(json.loads((run_dir / "ckpt" / "planner.json").read_text())["vae"]))
        self.planner_info = json.loads((run_dir / "ckpt" / "planner.json").read_text())


def _pixel_ate(plan, split_queries) -> float:
    frames, pick = split_queries
    planned = np.concatenate([plan(frames, [row]) for row in pick])
    return mean_ate(planned, frames.waypoints[pick])


def swam_point(run: Run, seconds: float) -> dict:
    config = dataclasses.replace(TRAIN_PRESETS[run.preset], budget_s=seconds)
    model = build_model(config, run.train_latents.latent_shape[0], action_stats=action_statistics(run.train_latents))
    with tempfile.TemporaryDirectory() as folder:
        train(model, run.train_latents, config, pathlib.Path(folder) / "ckpt", resume=False)
        trained = json.loads((pathlib.Path(folder) / "ckpt" / TRAIN_REPORT_FILE).read_text())
    from swam_pipeline.depth import load_backend

    depth = run.planner_info.get("depth_backend")
    planner = Planner(
        model,
        run.vae,
        make_scheduler(config),
        float(run.planner_info["metric_waypoint_spacing"]),
        depth_backend=load_backend(depth, run.planner_info.get("depth_weights"))
        if depth not in (None, "dataset")
        else None,
    )
    # both action sources from one pass; the one with the lower val ATE plans, as `swam train` chooses it
    scores = {
        split: {
            source: mean_ate(planned, true_waypoints(s, run.latent_rows[split]))
            for source, planned in plan_cached_sources(planner, s, run.latent_rows[split]).items()
        }
        for split, s in run.query_latents.items()
    }
    source = min(scores["val"], key=scores["val"].get)
    return {
        **{split: by_source[source] for split, by_source in scores.items()},
        "action_source": source,
        "steps": trained["steps"],
        "seconds": trained["seconds"],
    }


def gnm_point(run: Run, seconds: float) -> tuple[dict, GNMPolicy]:
    kwargs, config = GNM_PRESETS[run.preset]
    torch.manual_seed(config.seed)
    model = GNMPolicy(**kwargs)
    result = train_gnm(model, run.training, dataclasses.replace(config, budget_s=seconds), val=run.queries["val"][0])
    scores = {
        split: _pixel_ate(lambda f, rows: model.plan(f.frames[f.start_rows[rows]], f.frames[f.goal_rows[rows]]), q)
        for split, q in run.queries.items()
    }
    return {
        **scores,
        "steps": result["steps"],
        "seconds": result["seconds"],
        "stopped_early": result["stopped_early"],
    }, model


def nomad_point(run: Run, seconds: float) -> tuple[dict, NoMaDPolicy]:
    kwargs, config = NOMAD_PRESETS[run.preset]
    torch.manual_seed(config.seed)
    model = NoMaDPolicy(**kwargs)
    val_frames = run.queries["val"][0]
    result = train_nomad(model, run.training, dataclasses.replace(config, budget_s=seconds), val=val_frames)
    start, goal = val_frames.frames[val_frames.start_rows], val_frames.frames[val_frames.goal_rows]
    choice = {t: mean_ate(model.plan(start, goal, seed=0, temperature=t), val_frames.waypoints) for t in TEMPERATURES}
    model.register_to_config(temperature=min(choice, key=choice.get))

    def plan(frames, rows):
        return model.plan(
            frames.frames[frames.start_rows[rows]],
            frames.frames[frames.goal_rows[rows]],
            seed=query_seed(0, frames.ids[rows[0]]),
        )

    scores = {split: _pixel_ate(plan, q) for split, q in run.queries.items()}
    return {
        **scores,
        "steps": result["steps"],
        "seconds": result["seconds"],
        "stopped_early": result["stopped_early"],
        "temperature": model.config.temperature,
    }, model


def nwm_point(run: Run, seconds: float, nomad: NoMaDPolicy, nomad_seconds: float) -> dict:
    config = dataclasses.replace(WORLD_MODEL_PRESETS[run.preset], budget_s=seconds)
    model = build_model(config, run.train_latents.latent_shape[0], action_stats=action_statistics(run.train_latents))
    with tempfile.TemporaryDirectory() as folder:
        train(model, run.train_latents, config, pathlib.Path(folder) / "ckpt", resume=False)
        trained = json.loads((pathlib.Path(folder) / "ckpt" / TRAIN_REPORT_FILE).read_text())
    world = Planner(model, run.vae, make_scheduler(config), float(run.planner_info["metric_waypoint_spacing"]))
    planner = NWMPlanner(nomad, world, ssim_distance, counts=(16,))

    def inputs(frames, rows):
        start, goal = frames.frames[frames.start_rows[rows]], frames.frames[frames.goal_rows[rows]]
        return start, goal, fit_to_size(start, world.image_size)[0], fit_to_size(goal, world.image_size)[0]

    val_frames, _ = run.queries["val"]  # the candidates' temperature is chosen on val, as `swam baselines` does
    temperature, _ = choose_candidate_temperature(planner, lambda row: inputs(val_frames, [row]), val_frames.waypoints)

    def plan(frames, rows):
        result = planner.plan(*inputs(frames, rows), query_seed(0, frames.ids[rows[0]]))
        return result.waypoints[16][None]

    scores = {split: _pixel_ate(plan, q) for split, q in run.queries.items()}
    return {
        **scores,
        "steps": trained["steps"],
        "seconds": trained["seconds"] + nomad_seconds,
        "world_model_seconds": trained["seconds"],
        "candidate_temperature": temperature,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--run-dir",
        type=pathlib.Path,
        default=DEFAULT_RUN_DIR,
        help="a `make pipeline` run (01_decoded, 03_latents, ckpt)",
    )
    parser.add_argument("--minutes", default="2,5,10,20", help="training budgets, minutes of wall clock")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--preset", default="tiny", help="every method's preset, as the run was made with")
    parser.add_argument(
        "--queries", type=int, default=50, help="val queries, and as many test queries, each point is scored on"
    )
    args = parser.parse_args(argv)
    for name in ("01_decoded.mcap", "03_latents.mcap", "ckpt/planner.json"):
        if not (args.run_dir / name).is_file():
            print(f"bench_budget: {args.run_dir / name} is missing: run `make pipeline` first", file=sys.stderr)
            return 2
    methods = [m for m in args.methods.split(",") if m]
    run = Run(args.run_dir, args.queries, args.preset)
    output = args.run_dir / "budget.json"
    document = json.loads(output.read_text()) if output.is_file() else {"methods": {}}
    document |= {
        "machine": machine_description(),
        "date": f"{datetime.date.today()}",
        "queries": args.queries,
        "note": "each point one training run from scratch under that wall-clock budget; 1 sampling seed",
    }

    def record(method: str, minutes: float, point: dict) -> None:
        points = [p for p in document["methods"].get(method, []) if p["minutes"] != minutes]
        document["methods"][method] = sorted(
            points
            + [
                {
                    "minutes": minutes,
                    "val_ate": round(point.pop("val"), 4),
                    "test_ate": round(point.pop("test"), 4),
                    **point,
                }
            ],
            key=lambda p: p["minutes"],
        )
        atomic_write_text(output, json.dumps(document, indent=1))
        recorded = next(p for p in document["methods"][method] if p["minutes"] == minutes)
        print(json.dumps({"method": method, **recorded}), flush=True)

    for minutes in [float(m) for m in args.minutes.split(",")]:
        seconds = 60.0 * minutes
        if "swam" in methods:
            record("swam", minutes, swam_point(run, seconds))
        if "gnm" in methods:
            record("gnm", minutes, gnm_point(run, seconds)[0])
        if "nomad" in methods or "nwm_nomad_x16" in methods:
            point, nomad = nomad_point(run, seconds)
            nomad_seconds = point["seconds"]
            if "nomad" in methods:
                record("nomad", minutes, point)
            if "nwm_nomad_x16" in methods:
                record("nwm_nomad_x16", minutes, nwm_point(run, seconds, nomad, nomad_seconds))
    print("\n| method | minutes | steps | val ATE | test ATE |\n|---|---|---|---|---|")
    for method, points in document["methods"].items():
        for p in points:
            print(f"| {method} | {p['minutes']:g} | {p['steps']} | {p['val_ate']:.3f} | {p['test_ate']:.3f} |")
    print(f"wrote {output}; `swam score --run-dir {args.run_dir}` draws it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
