"""swam baselines: train the baselines on the run's training split and plan every query -> 05_baselines.mcap.

Methods: mean_path (the training set's mean path, whatever the images), gnm (a direct policy,
start and goal images -> 8 waypoints), nomad (a goal-conditioned diffusion policy over the 8
deltas, sampled with --seeds seeds) and nwm_nomad (NWM's two-stage planner: nomad's candidates
rolled out by the action-conditioned world model of `swam train --world-model`, ranked against the
goal; scored as nwm_nomad_x2, _x4, _x8 and _x16). Each query's /plan (swam.Plan) carries the method's name and
seed (the sampling run's; each query's noise is seeded by sampling.query_seed(seed, query id)); the trained models are saved to <run>/baselines/<method> (from_pretrained folders).
With --models-from RUN nothing is trained: RUN's models (and its mean path) plan this run's queries,
which is how the report scores models on an unseen scene style (zero-shot).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import time

import numpy as np
import torch
from tqdm import tqdm

from stages._common import BASELINES, BASELINE_MODELS, DECODED, LATENTS, NWM_METADATA, WORLD_MODEL, fingerprint, record_provenance, report, up_to_date
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.baselines import GNM_PRESETS, NOMAD_PRESETS, GNMPolicy, NoMaDPolicy, load_planning_set, mean_path, train_gnm, train_nomad
from swam_pipeline.datasets.actions import normalize_deltas, waypoints_to_deltas
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter
from swam_pipeline.messages import plan_message
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.sampling import query_seed

NAME = "baselines"
HELP = "train the baselines (mean_path, gnm, nomad) on the run's training split and plan every query: 05_baselines.mcap"
# Trained methods: presets (model kwargs, training config), model class, training function.
TRAINED = {"gnm": (GNM_PRESETS, GNMPolicy, train_gnm), "nomad": (NOMAD_PRESETS, NoMaDPolicy, train_nomad)}
NWM = "nwm_nomad"
METHODS = ("mean_path", *TRAINED, NWM)
MEAN_PATH_FILE = "mean_path.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument("--preset", choices=sorted(GNM_PRESETS), default="tiny")
    parser.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated, from {', '.join(METHODS)}")
    parser.add_argument("--steps", type=int, help="training steps of each trained baseline (default: the preset's)")
    parser.add_argument("--seeds", type=int, default=3, help="sampling seeds of the stochastic baselines (nomad)")
    parser.add_argument("--max-episodes", type=int, default=1000, help="training episodes held in memory")
    parser.add_argument("--world-model", type=pathlib.Path, help="nwm_nomad's world model checkpoint (default: <run-dir>/world_model, or that of --models-from)")
    parser.add_argument("--lpips-weights", type=pathlib.Path, help="rank nwm_nomad's rollouts by LPIPS (NWM's choice) with these weights; without them by 1 - SSIM")
    parser.add_argument("--sequential-timing", type=int, default=10, metavar="Q",
                        help="also time nwm_nomad with its rollouts one after another, as the paper times it, on the first Q queries (0: not)")
    parser.add_argument("--models-from", type=pathlib.Path, help="plan with the models another run trained (zero-shot: its mean path too); train nothing")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown or not methods:
        raise InputError(f"--methods {args.methods}", f"unknown method(s) {', '.join(unknown) or '(none)'}; choose from {', '.join(METHODS)}")
    decoded_path, output = args.run_dir / DECODED, args.run_dir / BASELINES
    if NWM in methods and "nomad" not in methods:
        raise InputError(f"--methods {args.methods}", "nwm_nomad samples its candidates from nomad: list nomad too")
    world_model = args.world_model or (args.models_from or args.run_dir) / WORLD_MODEL
    presets = {name: TRAINED[name][0][args.preset] for name in methods if name in TRAINED}
    presets = {name: (kwargs, dataclasses.replace(train, **({"steps": args.steps} if args.steps else {}))) for name, (kwargs, train) in presets.items()}
    config = {"methods": methods, "preset": args.preset, "max_episodes": args.max_episodes, "seeds": args.seeds, "noise": "per query",
              **{name: {"model": kwargs, "train": dataclasses.asdict(train)} for name, (kwargs, train) in presets.items()}}
    trained_models = args.models_from / BASELINE_MODELS if args.models_from else None
    if trained_models is not None:
        config["models_from"] = str(trained_models.resolve())
    inputs = [decoded_path] + ([trained_models / m for m in methods if m != NWM] if trained_models else [])
    if NWM in methods:
        config[NWM] = {"world_model": str(world_model.resolve()), "lpips": str(args.lpips_weights.resolve()) if args.lpips_weights else None,
                       "sequential_timing": args.sequential_timing}
        inputs += [world_model / "model", args.run_dir / LATENTS]
    digest = fingerprint(NAME, config, inputs)
    if not args.force and up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    world = _load_world_model(world_model) if NWM in methods else None  # a missing or wrong one is refused before anything is trained

    decoded = ChannelReader(decoded_path)
    size = tuple(GNM_PRESETS[args.preset][0].get("image_size", GNMPolicy().config.image_size))
    queries = load_planning_set(decoded, Segment.QUERY, size)
    training = None if trained_models else load_planning_set(decoded, Segment.TRAIN, size, args.max_episodes)
    if not len(queries) or (training is not None and not len(training)):
        raise InputError(decoded_path, f"the baselines need training segments and queries ({len(training)} and {len(queries)} found)")
    planners, nwm_note = {}, {}  # method -> (seeds, plan(row, seed) -> waypoints); nwm_nomad's metadata
    if "mean_path" in methods:
        path = _load_mean_path(trained_models) if trained_models else mean_path(training.waypoints)
        if trained_models is None:
            with atomic_folder(args.run_dir / BASELINE_MODELS / "mean_path") as folder:
                (folder / MEAN_PATH_FILE).write_text(json.dumps({"waypoints_units": path.tolist(), "segments": len(training)}))
        planners["mean_path"] = ([0], lambda row, seed: path)
    for name, (kwargs, train_config) in presets.items():
        _, model_class, train_function = TRAINED[name]
        if trained_models:
            model = _load_model(model_class, trained_models / name)
        else:
            # Seeded here, not only in the training loop: the initial weights would otherwise depend on whatever drew
            # from torch's generator before (the earlier stages, under `swam chain`).
            torch.manual_seed(train_config.seed)
            model = model_class(**kwargs)
            with tqdm(total=train_config.steps, desc=f"baselines: {name}", unit="step") as bar:
                result = train_function(model, training, train_config, on_step=lambda step, loss: (bar.update(1), bar.set_postfix(loss=f"{loss:.3f}")))
            with atomic_folder(args.run_dir / BASELINE_MODELS / name) as folder:
                model.save_pretrained(folder)
                (folder / "train_report.json").write_text(json.dumps({**result, "segments": len(training)}, indent=2))
            report(NAME, f"{name}: {train_config.steps} steps of {train_config.batch_size} in {result['seconds']:.0f} s, final loss {result['final_loss']:.4f}")
        frames = lambda row: (queries.frames[queries.start_rows[row : row + 1]], queries.frames[queries.goal_rows[row : row + 1]])  # noqa: E731
        if name == "nomad":
            planners[name] = (list(range(args.seeds)), lambda row, seed, model=model: model.plan(*frames(row), seed=query_seed(seed, queries.ids[row]))[0])
            if NWM in methods:
                nwm_planners, nwm_note = _nwm_planners(args, model, world, world_model, queries, frames)
                planners.update(nwm_planners)
        else:
            planners[name] = ([0], lambda row, seed, model=model: model.plan(*frames(row))[0])

    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        if nwm_note:
            writer.add_metadata(NWM_METADATA, nwm_note)
        for method, (seeds, plan) in planners.items():
            for row, seed in tqdm([(r, s) for r in range(len(queries)) for s in seeds], desc=f"baselines: plan ({method})", unit="sample", leave=False):
                began = time.perf_counter()
                waypoints = plan(row, seed)
                seconds = time.perf_counter() - began
                if isinstance(waypoints, tuple):  # a planner that times itself (nwm_nomad: its share of a batched rollout)
                    waypoints, seconds = waypoints
                spacing, time_ns = float(queries.spacing[row]), int(queries.start_ns[row])
                writer.write(channels.PLAN, plan_message(time_ns, queries.ids[row], time_ns, seed, normalize_deltas(waypoints_to_deltas(waypoints)),
                                                         waypoints, waypoints * spacing, spacing, seconds, method=method), time_ns)
    trained_on = f"the models of {args.models_from}" if trained_models else f"trained on {len(training)} segments"
    report(NAME, f"wrote {output}: {', '.join(planners)} on {len(queries)} queries ({trained_on})")
    return 0


def _nwm_planners(args, nomad, world, world_model: pathlib.Path, queries, frames) -> tuple[dict, str]:
    """nwm_nomad_x2..x16: one batched rollout of 16 candidates per query and seed serves all four (nested draws);
    and a line saying how they plan, for the report."""
    from swam_pipeline.baselines.nwm import CANDIDATE_COUNTS, METHOD_PREFIX, NWMPlanner, ssim_distance
    from swam_pipeline.imaging import fit_to_size
    from swam_pipeline.lpips import load_lpips
    from swam_pipeline.model.data import load_segments

    lpips, _ = load_lpips(args.lpips_weights)
    distance = ssim_distance if lpips is None else (lambda frames, goal: lpips.rgb_distance(frames, np.repeat(goal[None], len(frames), axis=0)))
    planner = NWMPlanner(nomad, world, distance)
    latents = load_segments(ChannelReader(args.run_dir / LATENTS), kind=Segment.QUERY)
    latent_row = {segment_id: row for row, segment_id in enumerate(latents.ids)}
    results = {}  # (query row, seed) -> NWMResult, small: the four methods share each rollout

    def plan(nwm: NWMPlanner, row: int, seed: int):
        start, goal = frames(row)
        start_latent = latents.frame_rgb[latents.frames[latent_row[queries.ids[row]]][0]][None].float()
        return nwm.plan(start, goal, start_latent, fit_to_size(goal, world.image_size)[0], query_seed(seed, queries.ids[row]))

    def result(row, seed):
        if (row, seed) not in results:
            results[row, seed] = plan(planner, row, seed)
        return results[row, seed]

    ranking = "LPIPS" if lpips is not None else "1 - SSIM (no LPIPS weights)"
    note = {"planner": f"candidates from nomad, rolled out by {world_model} ({world.sampler}, {world.num_steps} steps), ranked by {ranking} of the last frame to the goal"}
    report(NAME, f"{NWM}: {note['planner']}")
    if args.sequential_timing > 0:
        # The paper's timing: its x2..x16 times grow in proportion to N, so its rollouts run one after another.
        one_by_one = NWMPlanner(nomad, world, distance, rollout_batch=1)
        count, timed = max(CANDIDATE_COUNTS), range(min(args.sequential_timing, len(queries)))
        seconds = []
        for row in tqdm(timed, desc=f"baselines: {NWM} rollouts one after another", unit="query", leave=False):
            seconds.append(plan(one_by_one, row, 0).seconds[count] / count)
        note |= {"sequential_seconds_per_candidate": f"{float(np.mean(seconds)):.6f}", "sequential_queries": str(len(seconds))}
        report(NAME, f"{NWM}: rollouts one after another take {np.mean(seconds):.3f} s per candidate ({len(seconds)} queries): x{count} {count * np.mean(seconds):.2f} s")
    seeds = list(range(args.seeds))
    planners = {f"{METHOD_PREFIX}{n}": (seeds, lambda row, seed, n=n: (result(row, seed).waypoints[n], result(row, seed).seconds[n])) for n in CANDIDATE_COUNTS}
    return planners, note


def _load_world_model(folder: pathlib.Path):
    from swam_pipeline.planner import Planner

    if not (folder / "model" / "config.json").is_file():
        raise InputError(folder, "no world model for nwm_nomad: train it with `swam train --run-dir RUN --world-model` (or leave nwm_nomad out of --methods)")
    world = Planner.from_pretrained(folder)
    if world.model.condition_encoder is not None or world.model.config.use_vgar:
        raise InputError(folder, "this is a SWAM checkpoint, not a world model (`swam train --world-model` writes one)")
    return world


def _load_mean_path(models: pathlib.Path):
    import numpy as np

    path = models / "mean_path" / MEAN_PATH_FILE
    try:
        return np.array(json.loads(path.read_text())["waypoints_units"], np.float64)
    except (OSError, ValueError, KeyError) as error:
        raise InputError(path, f"no mean path of a trained run ({type(error).__name__}); run `swam baselines` on that run first") from None


def _load_model(model_class, folder: pathlib.Path):
    if not (folder / "config.json").is_file():
        raise InputError(folder, f"no trained {folder.name} model here; run `swam baselines` on that run first")
    return model_class.from_pretrained(folder)
