"""swam baselines: train the baselines on the run's training split and plan every test query -> 05_baselines.mcap.

Methods: mean_path (the training set's mean path, whatever the images), gnm (a direct policy,
start and goal images -> 8 waypoints), nomad (a goal-conditioned diffusion policy over the 8
deltas, sampled with --seeds seeds at a temperature chosen on the val queries), nwm_nomad (the SWAM
paper's NWM+NoMaD: nomad's candidates rolled out by the action-conditioned world model of `swam
train --world-model`, ranked against the goal; scored as nwm_nomad_x2, _x4, _x8 and _x16) and
nwm_cem (NWM's own planner: the cross-entropy method over straight-line paths with the same world
model and ranking). gnm and nomad train for their preset's step counts (what SWAM's wall-clock budget bought
each, swam_pipeline.budget) and keep the weights of their best val loss; so does the world model
(`swam train --world-model`).

Each query's /plan (swam.Plan) carries the method's name, the seed of the sampling run (each query's
noise is seeded by sampling.query_seed(seed, query id)) and its planning time in parts; for the
world-model planners, with the rollouts one after another as the paper times them (measured on
--sequential-timing queries). /baselines/rollout holds the world model's predicted latents of the
path nwm_nomad_x16 and nwm_cem chose, which `swam score` decodes into Table 1's world-model rows.
The trained models go to <run>/baselines/<method> (from_pretrained folders, train_report.json).
With --models-from RUN nothing is trained: RUN's models (and its mean path) plan this run's queries,
which is how the report scores models on an unseen scene style (zero-shot), and with --split val on the run's val
queries (make val).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib

import numpy as np
import torch
from tqdm import tqdm

from stages.arguments import (
    add_device_argument,
    add_split_argument,
    goal_steps_argument,
    method_list,
    add_budget_argument,
    budget_seconds,
    non_negative_int,
    positive_int,
)
from stages.progress import budget_progress, report, step_progress
from stages.run_folder import (
    BASELINES,
    BASELINE_MODELS,
    DECODED,
    LATENTS,
    NWM_METADATA,
    WORLD_MODEL,
    fingerprint,
    record_provenance,
    up_to_date,
    read_run_file,
)
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.baselines import (
    GNM_PRESETS,
    TRAINED_BASELINES,
    GNMPolicy,
    NoMaDPolicy,
    load_planning_set,
    mean_path,
)
from swam_pipeline.baselines.nomad import TEMPERATURES
from swam_pipeline.baselines.world_planners import world_model_planners
from swam_pipeline.lpips import load_lpips
from swam_pipeline.baselines.pretrained import (
    choose_nomad_temperature,
    load_baseline,
    load_cem_prior,
    load_mean_path,
    load_world_model,
    read_train_report,
    save_baseline,
    save_cem_prior,
    save_mean_path,
    timed,
    train_baseline,
)
from swam_pipeline.model.training import TRAIN_REPORT_FILE
from swam_pipeline.datasets.actions import normalize_deltas, waypoints_to_deltas
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelWriter, to_timestamp
from swam_pipeline.messages import plan_message
from swam_pipeline.proto.swam.denoised_pb2 import DenoisedSample
from swam_pipeline.sampling import query_seed
from swam_pipeline.tensors import to_tensor

NAME = "baselines"
# Trained methods: presets (model kwargs, training config), model class, training function.
TRAINED = TRAINED_BASELINES
NWM, CEM = "nwm_nomad", "nwm_cem"
# SWAM's condition encoder trained alone on the latent cache: an ablation (`make ablation`), not one of the default
# methods.
REGRESSOR = "condition_encoder_only"
DEFAULT_METHODS = ("mean_path", *TRAINED, NWM, CEM)
METHODS = (*DEFAULT_METHODS, REGRESSOR)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument("--preset", choices=sorted(GNM_PRESETS), default="tiny")
    parser.add_argument(
        "--methods",
        default=",".join(DEFAULT_METHODS),
        help=f"comma-separated, from {', '.join(METHODS)} (default: all but {REGRESSOR})",
    )
    parser.add_argument(
        "--steps",
        type=positive_int,
        help="training steps of each trained baseline (default: the preset's, one count per method)",
    )
    add_budget_argument(parser, "none: the preset's step counts, swam_pipeline.budget.PRESET_STEPS")
    parser.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="training seed of gnm and nomad (batches, noise, initial weights)",
    )
    parser.add_argument(
        "--seeds", type=positive_int, default=3, help="sampling seeds of the stochastic baselines (nomad, nwm_nomad)"
    )
    parser.add_argument(
        "--nomad-temperature",
        default="auto",
        help=f"nomad's sampling temperature, or auto: the best of {', '.join(map(str, TEMPERATURES))} on the val "
        f"queries",
    )
    parser.add_argument(
        "--candidate-temperature",
        default="auto",
        help="nomad's temperature for nwm_nomad's candidates, or auto: the best of the x16 planner on "
        "the first val queries (swam_pipeline.baselines.nwm.CANDIDATE_TEMPERATURES)",
    )
    parser.add_argument(
        "--cem-seeds", type=positive_int, default=1, help="sampling seeds of nwm_cem (each query costs 32 rollouts)"
    )
    parser.add_argument(
        "--goal-steps",
        type=goal_steps_argument,
        help="gnm's and nomad's extra training goals, comma-separated frames ahead (the path to each at 8 steps), or "
        "none (default: each preset's)",
    )
    parser.add_argument("--max-episodes", type=positive_int, default=1000, help="training episodes held in memory")
    parser.add_argument(
        "--world-model",
        type=pathlib.Path,
        help="the world model of nwm_nomad and nwm_cem (default: <run-dir>/world_model, or that of --models-from)",
    )
    parser.add_argument(
        "--lpips-weights",
        type=pathlib.Path,
        help="rank world-model rollouts by LPIPS (NWM's choice) with these weights; without them by 1 - SSIM",
    )
    parser.add_argument(
        "--sequential-timing",
        type=non_negative_int,
        default=10,
        metavar="Q",
        help="time the world model's rollouts one after another, as the paper does, on the first Q queries (0: charge "
        "the batched time)",
    )
    parser.add_argument(
        "--models-from",
        type=pathlib.Path,
        help="plan with the models another run trained (zero-shot: its mean path too); train nothing",
    )
    add_device_argument(parser)
    add_split_argument(parser)
    parser.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--force", action="store_true")


def _training_config(train, args):
    if (budget := budget_seconds(args)) is not None:
        train = dataclasses.replace(train, budget_s=budget)
    elif args.steps is not None:
        train = dataclasses.replace(train, steps=args.steps, budget_s=0.0)
    if getattr(args, "goal_steps", None) is not None and hasattr(train, "goal_steps"):
        train = dataclasses.replace(train, goal_steps=args.goal_steps)
    return dataclasses.replace(train, seed=args.seed)


def _temperature(text: str, option: str = "--nomad-temperature") -> float | None:
    if text == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.0 <= value <= 10.0:
        raise InputError(f"{option} {text}", "expected auto or a temperature between 0 and 10")
    return value


def run(args: argparse.Namespace) -> int:
    methods = method_list(args.methods, METHODS)
    decoded_path, output = args.run_dir / DECODED, args.run_dir / BASELINES
    if NWM in methods and "nomad" not in methods:
        raise InputError(f"--methods {args.methods}", "nwm_nomad samples its candidates from nomad: list nomad too")
    if args.seeds < 1 or args.cem_seeds < 1:
        raise InputError(f"--seeds {args.seeds} --cem-seeds {args.cem_seeds}", "need at least one sampling seed each")
    uses_world = NWM in methods or CEM in methods
    world_model = args.world_model or (args.models_from or args.run_dir) / WORLD_MODEL
    presets = {name: TRAINED[name][0][args.preset] for name in methods if name in TRAINED}
    presets = {name: (kwargs, _training_config(train, args)) for name, (kwargs, train) in presets.items()}
    nomad_temperature = _temperature(args.nomad_temperature)
    candidate_temperature = _temperature(args.candidate_temperature, "--candidate-temperature")
    config = {
        "methods": methods,
        "preset": args.preset,
        "max_episodes": args.max_episodes,
        "seeds": args.seeds,
        "noise": "per query",
        "nomad_temperature": args.nomad_temperature,
        "queries": args.split,
        "early_stop": "val loss",
        **{name: {"model": kwargs, "train": dataclasses.asdict(train)} for name, (kwargs, train) in presets.items()},
    }
    trained_models = args.models_from / BASELINE_MODELS if args.models_from else None
    if trained_models is not None:
        config["models_from"] = str(trained_models.resolve())
    inputs = [decoded_path] + (
        [trained_models / m for m in methods if m in (*TRAINED, "mean_path", CEM, REGRESSOR)] if trained_models else []
    )
    if REGRESSOR in methods:
        inputs.append(args.run_dir / LATENTS)
    if uses_world:
        from swam_pipeline.planner import DEFAULT_SAMPLER, DEFAULT_STEPS, DEFAULT_TIMESTEP_SPACING

        config["world"] = {
            "world_model": str(world_model.resolve()),
            "lpips": str(args.lpips_weights.resolve()) if args.lpips_weights else None,
            "sampler": [DEFAULT_SAMPLER, DEFAULT_STEPS, DEFAULT_TIMESTEP_SPACING],
            "sequential_timing": args.sequential_timing,
            "candidate_temperature": args.candidate_temperature,
            "cem_seeds": args.cem_seeds,
        }
        inputs += [world_model / "model"]
    digest = fingerprint(NAME, config, inputs)
    if not args.force and up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    world = (
        load_world_model(world_model, args.device) if uses_world else None
    )  # a missing or wrong one is refused before anything is trained

    decoded = read_run_file(decoded_path)
    size = tuple(GNM_PRESETS[args.preset][0].get("image_size", GNMPolicy().config.image_size))
    queries = load_planning_set(decoded, args.split, size)
    goal_steps = tuple(sorted({steps for _, train in presets.values() for steps in train.goal_steps}))
    training_goals = (
        None if trained_models else load_planning_set(decoded, "train", size, args.max_episodes, goal_steps)
    )
    training = None if trained_models else training_goals.with_goal_steps()
    val = None if trained_models else load_planning_set(decoded, "val", size)
    if not len(queries) or (training is not None and not len(training)):
        raise InputError(
            decoded_path,
            f"the baselines need training segments and test queries ({len(training)} and {len(queries)} found)",
        )
    # method -> (seeds, plan(row, seed) -> (waypoints [8, 2], time breakdown)); rollouts: (method, row, seed) ->
    # latents
    planners, rollouts, world_note = {}, {}, {}
    if "mean_path" in methods:
        path = load_mean_path(trained_models) if trained_models else mean_path(training.waypoints)
        if trained_models is None:
            with atomic_folder(args.run_dir / BASELINE_MODELS / "mean_path") as folder:
                save_mean_path(folder, path, len(training))
        planners["mean_path"] = ([0], lambda row, seed: (path, {}))
    models = {}
    for name, (_, train_config) in presets.items():
        models[name] = model = (
            load_baseline(name, trained_models / name, args.device)
            if trained_models
            else _train(args, name, train_config, training_goals.with_goal_steps(train_config.goal_steps), val)
        )
        if name == "nomad":
            if trained_models is None:
                _choose_temperature(args, model, val, nomad_temperature)
            planners[name] = (
                list(range(args.seeds)),
                lambda row, seed, model=model: timed(
                    lambda: model.plan(*queries.images(row), seed=query_seed(seed, queries.ids[row]))[0]
                ),
            )
        else:
            planners[name] = ([0], lambda row, seed, model=model: timed(lambda: model.plan(*queries.images(row))[0]))
    if REGRESSOR in methods:
        planners[REGRESSOR] = _condition_regressor(args, trained_models, queries, presets_name=args.preset)
    if uses_world:
        lpips, _ = load_lpips(args.lpips_weights)
        world_planners, rollouts, world_note = world_model_planners(
            world,
            queries,
            world_model,
            models.get("nomad") if NWM in methods else None,
            _cem_prior(args, training, trained_models) if CEM in methods else None,
            lambda nwm: _candidate_temperature(
                args, nwm, val, trained_models, candidate_temperature, world.image_size
            ),
            args.seeds,
            args.cem_seeds,
            args.sequential_timing,
            lpips,
            lambda text: report(NAME, text),
        )
        planners.update(world_planners)

    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        if world_note:
            writer.add_metadata(NWM_METADATA, world_note)
        for method, (seeds, plan) in planners.items():
            for row, seed in tqdm(
                [(r, s) for r in range(len(queries)) for s in seeds],
                desc=f"baselines: plan ({method})",
                unit="sample",
                leave=False,
            ):
                waypoints, breakdown = plan(row, seed)
                spacing, time_ns = float(queries.spacing[row]), int(queries.start_ns[row])
                writer.write(
                    channels.PLAN,
                    plan_message(
                        time_ns,
                        queries.ids[row],
                        time_ns,
                        seed,
                        normalize_deltas(waypoints_to_deltas(waypoints)),
                        waypoints,
                        waypoints * spacing,
                        spacing,
                        sum(breakdown.values()),
                        method=method,
                        time_breakdown=breakdown,
                    ),
                    time_ns,
                )
                if (method, row, seed) in rollouts:
                    writer.write(
                        channels.WORLD_MODEL_ROLLOUT,
                        DenoisedSample(
                            timestamp=to_timestamp(time_ns),
                            segment=queries.segments[row],
                            sampler=world.sampler,
                            steps=world.num_steps,
                            seed=seed,
                            rgb=to_tensor(rollouts[method, row, seed], "rgb"),
                            metric_waypoint_spacing=spacing,
                            method=method,
                            frame_stamps=[to_timestamp(t) for t in queries.frame_stamps[row][1:]],
                            timestep_spacing=world.timestep_spacing,
                        ),
                        time_ns,
                    )
    trained_on = f"the models of {args.models_from}" if trained_models else f"trained on {len(training)} segments"
    report(NAME, f"wrote {output}: {', '.join(planners)} on {len(queries)} {args.split} queries ({trained_on})")
    return 0


def _condition_regressor(args, trained_models, queries, presets_name: str):
    """condition_encoder_only: trained (or loaded) on the run's latent cache; plans each test query from its cached
    latents."""
    from swam_pipeline.baselines.condition_regressor import ConditionRegressor, train_condition_regressor
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.budget import preset_steps
    from swam_pipeline.model.training import TRAIN_PRESETS

    reader = read_run_file(args.run_dir / LATENTS)
    if trained_models:
        model = load_baseline(ConditionRegressor, trained_models / REGRESSOR, args.device)
    else:
        preset = TRAIN_PRESETS[presets_name]
        config = _training_config(
            dataclasses.replace(preset, steps=preset_steps(presets_name, REGRESSOR, preset.steps)), args
        )
        with tqdm(desc=f"baselines: {REGRESSOR}", unit="step") as bar:
            model, result = train_condition_regressor(
                load_segments(reader),
                load_segments(reader, "val"),
                presets_name,
                config,
                on_step=step_progress(bar, 1),
                device=args.device,
            )
        with atomic_folder(args.run_dir / BASELINE_MODELS / REGRESSOR) as folder:
            model.save_pretrained(folder)
            (folder / TRAIN_REPORT_FILE).write_text(json.dumps({**result, "seed": config.seed}, indent=2))
        report(
            NAME,
            f"{REGRESSOR}: {result['steps']} steps of {result['batch_size']} in {result['seconds']:.0f} s, weights of "
            f"step {result['kept_step']}",
        )
    latents = load_segments(reader, args.split)
    row_of = {segment_id: row for row, segment_id in enumerate(latents.ids)}
    return [0], lambda row, seed: timed(
        lambda: model.plan(latents.batch(torch.tensor([row_of[queries.ids[row]]]), model.device))[0]
    )


def _train(args, name: str, train_config, training, val):
    with tqdm(total=train_config.steps, desc=f"baselines: {name}", unit="step") as bar:
        model, result = train_baseline(
            name,
            args.preset,
            training,
            val,
            train_config,
            args.device,
            on_step=step_progress(bar, 1),
            on_budget=budget_progress(bar),
        )
    with atomic_folder(args.run_dir / BASELINE_MODELS / name) as folder:
        save_baseline(folder, model, result)
    stop = (
        f", stopped early on the val loss (weights of step {result['kept_step']})"
        if result["stopped_early"]
        else f", weights of step {result['kept_step']} (best val loss)"
    )
    report(
        NAME,
        f"{name}: {result['steps']} steps of {train_config.batch_size} in {result['seconds']:.0f} s{stop}; final loss "
        f"{result['final_loss']:.4f}",
    )
    return model


def _choose_temperature(args, nomad: NoMaDPolicy, val, fixed: float | None) -> None:
    """nomad's sampling temperature: the given one, or the best on the val queries (one sampling run); saved with
    the model."""
    if fixed is None:
        if val is None or not len(val):
            raise InputError(
                args.run_dir / DECODED, "choosing nomad's temperature needs val queries: give --nomad-temperature T"
            )
        fixed, scores = choose_nomad_temperature(nomad, val)
        report(
            NAME,
            f"nomad: temperature {fixed} chosen on {len(val)} val queries (ATE "
            + ", ".join(f"{t}: {v:.3f}" for t, v in scores.items())
            + ")",
        )
        choice = {"temperature_val_ate": {str(t): round(v, 4) for t, v in scores.items()}}
    else:
        choice = {}
    nomad.register_to_config(temperature=float(fixed))
    _save_nomad(args, nomad, {"temperature": float(fixed), **choice})


def _save_nomad(args, nomad: NoMaDPolicy, chosen: dict) -> None:
    """nomad's folder written again with its training report extended by what was chosen on val."""
    folder = args.run_dir / BASELINE_MODELS / "nomad"
    trained = read_train_report(folder)
    with atomic_folder(folder) as staging:
        save_baseline(staging, nomad, {**trained, **chosen})


def _candidate_temperature(
    args, nwm, val, trained_models, fixed: float | None, world_size: tuple[int, int]
) -> tuple[float, str]:
    """nwm_nomad's candidate temperature and how it was set: given, chosen now on the val queries (and saved with
    nomad's training report), or the trained run's (--models-from)."""
    from swam_pipeline.baselines.nwm import CANDIDATE_CHOICE_QUERIES, choose_candidate_temperature
    from swam_pipeline.imaging import fit_to_size

    if fixed is not None:
        return fixed, " (given)"
    if trained_models is not None:
        trained = read_train_report(trained_models / "nomad")
        if "candidate_temperature" not in trained:
            raise InputError(
                trained_models / "nomad" / TRAIN_REPORT_FILE,
                "no candidate_temperature chosen on val: re-run that run's `swam baselines`, or give "
                "--candidate-temperature",
            )
        return trained["candidate_temperature"], f" (chosen on the val queries of {trained_models.parent})"
    if val is None or not len(val):
        raise InputError(
            args.run_dir / DECODED, "choosing nwm_nomad's candidate temperature needs val queries: give one"
        )

    def inputs(row):
        start, goal = val.frames[val.start_rows[row : row + 1]], val.frames[val.goal_rows[row : row + 1]]
        return start, goal, fit_to_size(start, world_size)[0], fit_to_size(goal, world_size)[0]

    with tqdm(desc="baselines: nwm_nomad's candidate temperature on val", total=1, leave=False) as bar:
        chosen, scores = choose_candidate_temperature(nwm, inputs, val.waypoints)
        bar.update()
    text = ", ".join(f"{t:g}: {v:.3f}" for t, v in scores.items())
    queries = min(len(val), CANDIDATE_CHOICE_QUERIES)
    report(NAME, f"nwm_nomad: candidate temperature {chosen:g} chosen on {queries} val queries (x16 ATE {text})")
    _save_nomad(
        args,
        nwm.policy,
        {
            "candidate_temperature": chosen,
            "candidate_temperature_val_ate": {f"{t:g}": round(v, 4) for t, v in scores.items()},
            "candidate_temperature_val_queries": queries,
        },
    )
    return chosen, f" (chosen on {queries} val queries: x16 ATE {text})"


def _cem_prior(args, training, trained_models) -> tuple[np.ndarray, np.ndarray]:
    """nwm_cem's prior: fitted on the training paths and saved, or a trained run's (--models-from)."""
    from swam_pipeline.baselines.nwm import CEM_SETTINGS, straight_line_prior

    if trained_models is not None:
        return load_cem_prior(trained_models)
    prior = straight_line_prior(training.waypoints)
    with atomic_folder(args.run_dir / BASELINE_MODELS / CEM) as folder:
        save_cem_prior(folder, prior, CEM_SETTINGS)
    return prior
