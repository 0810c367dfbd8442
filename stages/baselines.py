"""swam baselines: train the baselines on the run's training split and plan every query -> 05_baselines.mcap.

Methods: mean_path (the training set's mean path, whatever the images) and gnm (a direct policy,
start and goal images -> 8 waypoints). Each query's /plan (swam.Plan) carries the method's name;
the gnm model is saved to <run>/baselines/gnm (from_pretrained folder).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import time

import torch
from tqdm import tqdm

from stages._common import BASELINES, BASELINE_MODELS, DECODED, fingerprint, record_provenance, report, up_to_date
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.baselines import GNM_PRESETS, GNMPolicy, load_planning_set, mean_path, train_gnm
from swam_pipeline.datasets.actions import normalize_deltas, waypoints_to_deltas
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter
from swam_pipeline.messages import plan_message
from swam_pipeline.proto.swam.episode_pb2 import Segment

NAME = "baselines"
HELP = "train the baselines (mean_path, gnm) on the run's training split and plan every query: 05_baselines.mcap"
METHODS = ("mean_path", "gnm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument("--preset", choices=sorted(GNM_PRESETS), default="tiny")
    parser.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated, from {', '.join(METHODS)}")
    parser.add_argument("--steps", type=int, help="gnm training steps (default: the preset's)")
    parser.add_argument("--max-episodes", type=int, default=1000, help="training episodes held in memory")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown or not methods:
        raise InputError(f"--methods {args.methods}", f"unknown method(s) {', '.join(unknown) or '(none)'}; choose from {', '.join(METHODS)}")
    model_config, train_config = GNM_PRESETS[args.preset]
    train_config = dataclasses.replace(train_config, **({"steps": args.steps} if args.steps else {}))
    decoded_path, output = args.run_dir / DECODED, args.run_dir / BASELINES
    config = {"methods": methods, "preset": args.preset, "gnm": model_config, "train": dataclasses.asdict(train_config), "max_episodes": args.max_episodes}
    digest = fingerprint(NAME, config, [decoded_path])
    if not args.force and up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)

    decoded = ChannelReader(decoded_path)
    size = tuple(model_config.get("image_size", GNMPolicy().config.image_size))
    training = load_planning_set(decoded, Segment.TRAIN, size, args.max_episodes)
    queries = load_planning_set(decoded, Segment.QUERY, size)
    if not len(training) or not len(queries):
        raise InputError(decoded_path, f"the baselines need training segments and queries ({len(training)} and {len(queries)} found)")
    planners = {}
    if "mean_path" in methods:
        path = mean_path(training.waypoints)
        planners["mean_path"] = lambda row: path
    if "gnm" in methods:
        model = GNMPolicy(**model_config)
        with tqdm(total=train_config.steps, desc="baselines: gnm", unit="step") as bar:
            result = train_gnm(model, training, train_config, on_step=lambda step, loss: (bar.update(1), bar.set_postfix(loss=f"{loss:.3f}")))
        with atomic_folder(args.run_dir / BASELINE_MODELS / "gnm") as folder:
            model.save_pretrained(folder)
            (folder / "train_report.json").write_text(json.dumps({**result, "segments": len(training)}, indent=2))
        report(NAME, f"gnm: {train_config.steps} steps of {train_config.batch_size} in {result['seconds']:.0f} s, final loss {result['final_loss']:.4f}")
        planners["gnm"] = lambda row: model.plan(queries.frames[queries.start_rows[row : row + 1]], queries.frames[queries.goal_rows[row : row + 1]])[0]

    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for method, plan in planners.items():
            for row in tqdm(range(len(queries)), desc=f"baselines: plan ({method})", unit="query", leave=False):
                began = time.perf_counter()
                waypoints = plan(row)
                seconds = time.perf_counter() - began
                spacing, time_ns = float(queries.spacing[row]), int(queries.start_ns[row])
                writer.write(channels.PLAN, plan_message(time_ns, queries.ids[row], time_ns, 0, normalize_deltas(waypoints_to_deltas(waypoints)),
                                                         waypoints, waypoints * spacing, spacing, seconds, method=method), time_ns)
    report(NAME, f"wrote {output}: {', '.join(planners)} on {len(queries)} queries (trained on {len(training)} segments)")
    return 0
