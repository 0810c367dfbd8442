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

import torch

from stages.arguments import (
    method_list,
)
from stages.progress import report
from stages.run_folder import (
    BASELINES,
    BASELINE_KIND,
    BASELINE_MODELS,
    DECODED,
    LATENTS,
    NWM_METADATA,
    WORLD_MODEL,
    record_provenance,
    read_run_file,
)
from stages.shards import Shard, ShardedOutput, owned_queries
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.baselines import (
    GNM_PRESETS,
    GNMPolicy,
    load_planning_set,
    mean_path,
)
from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.query_planners import (
    mean_path_planner,
    plan_queries,
    plan_record,
    policy_planner,
    released_planner,
    rollout_record,
)
from swam_pipeline.baselines.official.planners import (
    RELEASED_POLICIES,
    RELEASED_SUFFIX,
    ReleasedPolicy,
    load_released_model,
)
from swam_pipeline.baselines.official.recipes import RECIPE_SUFFIX, TRAINABLE_RECIPES
from swam_pipeline.baselines.official.world import OFFICIAL_MODELS, RELEASED_WORLD_PLANNERS, official_files
from swam_pipeline.baselines.world_planners import world_model_planners
from swam_pipeline.lpips import load_lpips
from swam_pipeline.baselines.pretrained import (
    load_baseline,
    load_mean_path,
    load_world_model,
    save_mean_path,
)
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelWriter
from stages.arguments import stop_rule_from_args
from stages.baselines_arguments import (
    CEM,
    METHODS,
    NAME,
    NWM,
    REGRESSOR,
    TRAINED,
    add_arguments,
    temperature_option,
    training_config,
)
from stages.baselines_parts import (
    candidate_temperature,
    cem_prior,
    choose_temperature,
    condition_regressor,
    recipe_model,
    released_world_planners,
    train_into_run,
)

__all__ = ["NAME", "add_arguments", "run"]


def _settings(train) -> dict:
    """A baseline's training settings as its fingerprint holds them: without the study's rule when it is off, as
    before the rule existed."""
    settings = dataclasses.asdict(train)
    if not train.stop_rule.active:
        del settings["stop_rule"]
    return settings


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
    presets = {name: (kwargs, training_config(train, args)) for name, (kwargs, train) in presets.items()}
    temperature_option(args.nomad_temperature)
    temperature_option(args.candidate_temperature, "--candidate-temperature")
    config = {
        "methods": methods,
        "preset": args.preset,
        "max_episodes": args.max_episodes,
        "seeds": args.seeds,
        "noise": "per query",
        "nomad_temperature": args.nomad_temperature,
        "queries": args.split,
        # the study's rule reaches the condition regressor too, whose settings are not listed here
        "early_stop": dataclasses.asdict(rule) if (rule := stop_rule_from_args(args)).active else "val loss",
        **{name: {"model": kwargs, "train": _settings(train)} for name, (kwargs, train) in presets.items()},
    }
    trained_models = args.models_from / BASELINE_MODELS if args.models_from else None
    if trained_models is not None:
        config["models_from"] = str(trained_models.resolve())
    inputs = [decoded_path] + (
        [trained_models / m for m in methods if m in (*TRAINED, "mean_path", CEM, REGRESSOR)] if trained_models else []
    )
    if REGRESSOR in methods:
        inputs.append(args.run_dir / LATENTS)
    if args.official_weights:
        released = method_list(args.official, OFFICIAL_MODELS)
        # a missing file is named before anything is trained
        inputs += official_files(released, args.official_weights)
        config["official"] = {"weights": str(args.official_weights.resolve()), "models": released}
        if set(released) & set(RELEASED_WORLD_PLANNERS):
            config["official"] |= {
                "diffusion_steps": args.official_diffusion_steps,
                "cem_samples": args.official_cem_samples,
                "cem_seeds": args.cem_seeds,
                "lpips": str(args.lpips_weights.resolve()) if args.lpips_weights else None,
            }
    if args.official_train:
        recipes = method_list(args.official_train, TRAINABLE_RECIPES)
        config["official_train"] = {"models": recipes}
        if trained_models:  # trained there: its folders are the inputs, not these settings
            inputs += [trained_models / (name + RECIPE_SUFFIX) for name in recipes]
        else:
            config["official_train"] |= {
                "steps": args.official_train_steps,
                "batch": args.official_train_batch,
                "seed": args.seed,
            }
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
    shard = Shard.parse(args.shard)
    out = ShardedOutput(shard, output, NAME, config, inputs, whole={})
    if not args.force and out.whole_up_to_date():
        report(NAME, f"{output} is up to date")
        return 0
    if args.threads:
        torch.set_num_threads(args.threads)
    # under torchrun rank 0 trains every model (and makes every choice on val) before any rank plans its share
    trains_first = shard.merges and not args.models_from
    part_done = not args.force and out.part_up_to_date()
    if trains_first and not shard.is_main:
        shard.barrier()
    if not part_done:
        models_from = args.run_dir if trains_first and not shard.is_main else args.models_from
        ready = shard.barrier if trains_first and shard.is_main else lambda: None
        _plan(args, shard, out, methods, presets, world_model, models_from, ready)
    elif trains_first and shard.is_main:
        shard.barrier()
    out.finish(None)
    return 0


def _plan(args, shard, out, methods, presets, world_model, models_from, ready) -> None:
    """Train (or load, from `models_from`) the methods, then plan this shard's queries into its output; `ready()` once
    every model is in the run folder."""
    decoded_path, output, config, digest = args.run_dir / DECODED, out.path, out.config, out.digest
    device = shard.device(args.device)
    uses_world = NWM in methods or CEM in methods
    nomad_temperature = temperature_option(args.nomad_temperature)
    given_candidate_temperature = temperature_option(args.candidate_temperature, "--candidate-temperature")
    trained_models = models_from / BASELINE_MODELS if models_from else None
    world = (
        load_world_model(world_model, device) if uses_world else None
    )  # a missing or wrong one is refused before anything is trained

    decoded = read_run_file(decoded_path)
    size = tuple(GNM_PRESETS[args.preset][0].get("image_size", GNMPolicy().config.image_size))
    queries = load_planning_set(decoded, args.split, size)
    owned = owned_queries(shard, decoded, queries.segments, list(range(len(queries))))
    queries = queries.subset(owned)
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
    planners, rollouts, world_note, released_note = {}, {}, {}, {}
    if "mean_path" in methods:
        path = load_mean_path(trained_models) if trained_models else mean_path(training.waypoints)
        if trained_models is None:
            with atomic_folder(args.run_dir / BASELINE_MODELS / "mean_path", BASELINE_KIND) as folder:
                save_mean_path(folder, path, len(training))
        planners["mean_path"] = mean_path_planner(path)
    models = {}
    for name, (_, train_config) in presets.items():
        models[name] = model = (
            load_baseline(name, trained_models / name, device)
            if trained_models
            else train_into_run(
                args, name, train_config, training_goals.with_goal_steps(train_config.goal_steps), val, digest
            )
        )
        if name == "nomad" and trained_models is None:
            choose_temperature(args, model, val, nomad_temperature, digest)
        planners[name] = policy_planner(model, queries, args.seeds, stochastic=name == "nomad")
    if REGRESSOR in methods:
        planners[REGRESSOR] = condition_regressor(args, trained_models, queries, args.preset, digest)
    at_size = {}  # the same queries in the same order at a released model's input size (GNM's and ViNT's is one)

    def queries_at(size: tuple[int, int]) -> PlanningSet:
        if size not in at_size:
            at_size[size] = load_planning_set(decoded, args.split, size).subset(owned)
        return at_size[size]

    released = config.get("official", {}).get("models", [])
    for name in [n for n in released if n in RELEASED_POLICIES]:
        policy = ReleasedPolicy(name, load_released_model(name, args.official_weights), device)
        planners[name + RELEASED_SUFFIX] = released_planner(policy, queries_at(policy.image_size), args.seeds)
    for name in config.get("official_train", {}).get("models", []):
        model = recipe_model(args, name, decoded, trained_models, digest, device)
        policy = ReleasedPolicy(name, model, device)
        planners[name + RECIPE_SUFFIX] = released_planner(policy, queries_at(policy.image_size), args.seeds)
    world_names = [n for n in released if n in RELEASED_WORLD_PLANNERS]
    lpips = load_lpips(args.lpips_weights)[0] if world_names or uses_world else None
    if world_names:
        released_planners, released_note = released_world_planners(
            args, decoded, world_names, queries_at, training, trained_models, lpips, device
        )
        planners.update(released_planners)
    if uses_world:
        world_planners, rollouts, world_note = world_model_planners(
            world,
            queries,
            world_model,
            models.get("nomad") if NWM in methods else None,
            cem_prior(args, training, trained_models) if CEM in methods else None,
            lambda nwm: candidate_temperature(
                args, nwm, val, trained_models, given_candidate_temperature, world.image_size, digest
            ),
            args.seeds,
            args.cem_seeds,
            args.sequential_timing,
            lpips,
            lambda text: report(NAME, text),
        )
        planners.update(world_planners)
    ready()

    with ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for method, row, seed, waypoints, breakdown in plan_queries(planners, queries):
            writer.write(*plan_record(queries, row, seed, method, waypoints, breakdown))
            if (method, row, seed) in rollouts:
                writer.write(*rollout_record(queries, row, seed, method, rollouts[method, row, seed], world))
        if world_note or released_note:  # after planning: world_note holds the batched times the plans took
            writer.add_metadata(NWM_METADATA, world_note | released_note)
    trained_on = f"the models of {models_from}" if trained_models else f"trained on {len(training)} segments"
    report(NAME, f"wrote {output}: {', '.join(planners)} on {len(queries)} {args.split} queries ({trained_on})")
