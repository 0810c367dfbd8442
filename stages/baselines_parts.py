"""The run-folder side of `swam baselines`: each baseline trained into <run>/baselines/<method>, the choices made on
val saved with it (nomad's temperature, nwm_nomad's candidate temperature), the CEM prior fitted and kept, and a
trained run's read back (--models-from)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib

import numpy as np
import torch
from tqdm import tqdm

from stages.progress import budget_progress, kept_weights, report, step_progress
from stages.run_folder import (
    BASELINE_KIND,
    BASELINE_MODELS,
    DECODED,
    folder_up_to_date,
    stamp_folder,
    LATENTS,
    read_run_file,
)
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.baselines import (
    NoMaDPolicy,
)
from swam_pipeline.baselines.pretrained import (
    choose_nomad_temperature,
    load_baseline,
    load_cem_prior,
    read_train_report,
    save_baseline,
    save_cem_prior,
    timed,
    train_baseline,
)
from swam_pipeline.baselines.training import FitProgress
from swam_pipeline.model.training import TRAIN_REPORT_FILE
from swam_pipeline.errors import InputError

from stages.baselines_arguments import CEM, NAME, REGRESSOR, training_config


def model_fingerprint(digest: str, name: str) -> str:
    """The fingerprint of a model the stage trained: the stage's with the method's name, so that the stage run again
    with the same inputs and settings (after a lost machine) reuses every model it had finished."""
    return hashlib.sha256(f"{digest}:{name}".encode()).hexdigest()


def finished_model(args, name: str, digest: str) -> pathlib.Path | None:
    """The run's trained folder of `name` when this stage's settings wrote it whole (and --force is not given), else
    None."""
    folder = args.run_dir / BASELINE_MODELS / name
    if digest and not args.force and folder_up_to_date(folder, model_fingerprint(digest, name)):
        report(NAME, f"{name}: trained earlier with these inputs and settings: {folder} reused")
        return folder
    return None


def model_progress(args, name: str, digest: str) -> FitProgress | None:
    """Where the training of `name` keeps its state at each check, beside the run's models (a stage cut short goes
    on from there); none without the stage's fingerprint; --force starts it afresh."""
    if not digest:
        return None
    progress = FitProgress(args.run_dir / BASELINE_MODELS / f".{name}.progress.pt", model_fingerprint(digest, name))
    if args.force:
        progress.clear()
    return progress


def condition_regressor(args, trained_models, queries, presets_name: str, digest: str = ""):
    """condition_encoder_only: trained (or loaded) on the run's latent cache; plans each test query from its cached
    latents."""
    from swam_pipeline.baselines.condition_regressor import ConditionRegressor, train_condition_regressor
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.budget import preset_steps
    from swam_pipeline.model.training import TRAIN_PRESETS

    reader = read_run_file(args.run_dir / LATENTS)
    finished = None if trained_models else finished_model(args, REGRESSOR, digest)
    if trained_models or finished:
        model = load_baseline(ConditionRegressor, finished or trained_models / REGRESSOR, args.device)
    else:
        preset = TRAIN_PRESETS[presets_name]
        config = training_config(
            dataclasses.replace(preset, steps=preset_steps(presets_name, REGRESSOR, preset.steps)), args
        )
        progress = model_progress(args, REGRESSOR, digest)
        with tqdm(desc=f"baselines: {REGRESSOR}", unit="step") as bar:
            model, result = train_condition_regressor(
                load_segments(reader),
                load_segments(reader, "val"),
                presets_name,
                config,
                on_step=step_progress(bar, 1),
                device=args.device,
                progress=progress,
            )
        with atomic_folder(args.run_dir / BASELINE_MODELS / REGRESSOR, BASELINE_KIND) as folder:
            model.save_pretrained(folder)
            (folder / TRAIN_REPORT_FILE).write_text(json.dumps({**result, "seed": config.seed}, indent=2))
            stamp_folder(folder, NAME, {"method": REGRESSOR}, model_fingerprint(digest, REGRESSOR))
        if progress is not None:
            progress.clear()
        model = load_baseline(ConditionRegressor, args.run_dir / BASELINE_MODELS / REGRESSOR, args.device)
        report(
            NAME,
            f"{REGRESSOR}: {result['steps']} steps of {result['batch_size']} in {result['seconds']:.0f} s"
            + kept_weights(result),
        )
    latents = load_segments(reader, args.split)
    row_of = {segment_id: row for row, segment_id in enumerate(latents.ids)}
    return [0], lambda row, seed: timed(
        lambda: model.plan(latents.batch(torch.tensor([row_of[queries.ids[row]]]), model.device))[0]
    )


def train_into_run(args, name: str, train_config, training, val, digest: str = ""):
    """`name` trained into the run folder (or the one this stage's settings trained there before), loaded back."""
    if (finished := finished_model(args, name, digest)) is not None:
        return load_baseline(name, finished, args.device)
    rule = train_config.stop_rule
    steps = rule.steps(train_config.batch_size) if rule.active else train_config.steps
    progress = model_progress(args, name, digest)
    with tqdm(total=steps, desc=f"baselines: {name}", unit="step") as bar:
        model, result = train_baseline(
            name,
            args.preset,
            training,
            val,
            train_config,
            args.device,
            on_step=step_progress(bar, 1),
            on_budget=budget_progress(bar),
            progress=progress,
        )
    with atomic_folder(args.run_dir / BASELINE_MODELS / name, BASELINE_KIND) as folder:
        save_baseline(folder, model, result)
        stamp_folder(folder, NAME, {"method": name}, model_fingerprint(digest, name))
    if progress is not None:
        progress.clear()
    # the queries are planned with the weights as saved: what a run planning with --models-from (or a torchrun rank)
    # loads, to the last bit (the trained copy in memory sums in another order: 1e-8 apart)
    model = load_baseline(name, args.run_dir / BASELINE_MODELS / name, args.device)
    stop = kept_weights(result)
    if "resumed_from_step" in result:
        stop += f"; went on from step {result['resumed_from_step']}, its last check before the stage was cut short"
    report(
        NAME,
        f"{name}: {result['steps']} steps of {train_config.batch_size} in {result['seconds']:.0f} s{stop}; final loss "
        f"{result['final_loss']:.4f}",
    )
    return model


def choose_temperature(args, nomad: NoMaDPolicy, val, fixed: float | None, digest: str = "") -> None:
    """nomad's sampling temperature: the given one, or the best on the val queries (one sampling run); saved with
    the model (a reused model keeps the one chosen with it)."""
    if fixed is None and "temperature_val_ate" in read_train_report(args.run_dir / BASELINE_MODELS / "nomad"):
        return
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
    save_nomad_choice(args, nomad, {"temperature": float(fixed), **choice}, digest)


def save_nomad_choice(args, nomad: NoMaDPolicy, chosen: dict, digest: str = "") -> None:
    """nomad's folder written again with its training report extended by what was chosen on val."""
    folder = args.run_dir / BASELINE_MODELS / "nomad"
    trained = read_train_report(folder)
    with atomic_folder(folder, BASELINE_KIND) as staging:
        save_baseline(staging, nomad, {**trained, **chosen})
        stamp_folder(staging, NAME, {"method": "nomad"}, model_fingerprint(digest, "nomad"))


def candidate_temperature(
    args, nwm, val, trained_models, fixed: float | None, world_size: tuple[int, int], digest: str = ""
) -> tuple[float, str]:
    """nwm_nomad's candidate temperature and how it was set: given, chosen now on the val queries (and saved with
    nomad's training report), chosen before with the nomad this stage reused, or the trained run's
    (--models-from)."""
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
    earlier = read_train_report(args.run_dir / BASELINE_MODELS / "nomad")
    if "candidate_temperature" in earlier:  # only a reused nomad's report has it
        return earlier["candidate_temperature"], " (chosen on the val queries with this nomad before)"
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
    save_nomad_choice(
        args,
        nwm.policy,
        {
            "candidate_temperature": chosen,
            "candidate_temperature_val_ate": {f"{t:g}": round(v, 4) for t, v in scores.items()},
            "candidate_temperature_val_queries": queries,
        },
        digest,
    )
    return chosen, f" (chosen on {queries} val queries: x16 ATE {text})"


def cem_prior(args, training, trained_models) -> tuple[np.ndarray, np.ndarray]:
    """nwm_cem's prior: fitted on the training paths and saved, or a trained run's (--models-from)."""
    from swam_pipeline.baselines.nwm import CEM_SETTINGS, straight_line_prior

    if trained_models is not None:
        return load_cem_prior(trained_models)
    prior = straight_line_prior(training.waypoints)
    with atomic_folder(args.run_dir / BASELINE_MODELS / CEM, BASELINE_KIND) as folder:
        save_cem_prior(folder, prior, CEM_SETTINGS)
    return prior


def released_world_planners(args, decoded, names, queries_at, training, trained_models, lpips, device) -> tuple:
    """The rows of NWM's planners with the released CDiT (`names` of nwm_nomad, nwm_cem): NoMaD's candidates ranked
    by it and NWM's CEM, each with NWM's settings (swam_pipeline.baselines.official.world); queries_at(size): the run's
    queries at that size. Returns (planners, a note of how they plan)."""
    from swam_pipeline.baselines.nwm import straight_line_prior
    from swam_pipeline.baselines.official.planners import ReleasedPolicy, load_released_model
    from swam_pipeline.baselines.official.world import (
        NWMCEMSettings,
        ReleasedCEMPlanner,
        frame_distance,
        load_released_world,
        released_world_planners as planners_of,
    )
    from swam_pipeline.baselines.official.world import cem_prior as nwm_cem_prior

    world = load_released_world(args.official_weights, args.official_diffusion_steps, device)
    distance = frame_distance(lpips)
    ranking = "LPIPS" if lpips is not None else "1 - SSIM (no LPIPS weights)"
    steps = f"{world.diffusion_steps} denoising step{'s' if world.diffusion_steps != 1 else ''} a frame"
    note = {
        "released_world_model": f"NWM's CDiT ({world.cdit.config.depth} blocks of {world.cdit.config.hidden_size}, "
        f"{world.image_size[0]} px, context {world.context_size}) with sd-vae-ft-ema, {steps}, autoregressive one "
        f"frame a step, last frame ranked by {ranking}"
    }
    nomad = None
    if "nwm_nomad" in names:
        nomad = ReleasedPolicy("nomad", load_released_model("nomad", args.official_weights), device)
    cem = None
    if "nwm_cem" in names:
        episodes = decoded.episodes()

        def fitted():  # only where NWM has no prior for the dataset
            return straight_line_prior(training.waypoints) if training is not None else load_cem_prior(trained_models)

        mu, scale, which = nwm_cem_prior(episodes[0].dataset if episodes else "", fitted)
        settings = NWMCEMSettings(samples=args.official_cem_samples)
        cem = ReleasedCEMPlanner(world, mu, scale, distance, settings)
        note["nwm_cem_released"] = (
            f"NWM's CEM: {settings.samples} samples, top {settings.top_k}, {settings.iterations} iteration, each "
            f"rolled out {settings.repeats} times; {which}: mu {np.round(mu, 3).tolist()}, "
            f"var_scale {np.round(scale, 3).tolist()}"
        )
    planners = planners_of(
        world,
        queries_at(world.image_size),
        nomad,
        queries_at(nomad.image_size) if nomad is not None else None,
        cem,
        distance,
        args.seeds,
        args.cem_seeds,
    )
    return planners, note


def recipe_model(args, name: str, decoded, trained_models, digest: str, device) -> torch.nn.Module:
    """The released architecture `name` trained on the run's training segments by its released recipe
    (swam_pipeline.baselines.official.recipes), saved as the released file is (<run>/baselines/<name>_recipe/
    <name>.pth, gnm.pth for GNM); reused when this stage's settings trained it before, or another run's
    (--models-from)."""
    from swam_pipeline.baselines import load_planning_set
    from swam_pipeline.baselines.official.checkpoints import load_strictly, released_state_dict
    from swam_pipeline.baselines.official.planners import RELEASED_POLICIES
    from swam_pipeline.baselines.official.recipes import RECIPE_SUFFIX, train_released
    from swam_pipeline.datasets.actions import GOAL_STEPS

    folder_name = name + RECIPE_SUFFIX
    released = RELEASED_POLICIES[name]
    folder = trained_models / folder_name if trained_models else finished_model(args, folder_name, digest)
    if folder is None:
        settings = args.official_train_steps, args.official_train_batch
        training = load_planning_set(
            decoded, "train", released.image_size, args.max_episodes, GOAL_STEPS, with_headings=True
        )
        with tqdm(desc=f"baselines: {folder_name}", unit="step") as bar:
            model, result = train_released(name, training, None, *settings, args.seed, device, step_progress(bar, 1))
        with atomic_folder(args.run_dir / BASELINE_MODELS / folder_name, BASELINE_KIND) as staging:
            # as the reference saves it: NoMaD a state dict, GNM and ViNT the module under "model"
            saved = model.state_dict() if released.form == "state_dict" else {"model": model.cpu()}
            torch.save(saved, staging / released.files[-1])
            (staging / TRAIN_REPORT_FILE).write_text(json.dumps({**result, "seed": args.seed}, indent=2))
            stamp_folder(staging, NAME, {"method": folder_name}, model_fingerprint(digest, folder_name))
        report(
            NAME,
            f"{folder_name}: {result['steps']} steps of {result['batch_size']} in {result['seconds']:.0f} s by "
            f"{result['released_recipe']['recipe']}; final loss {result['final_loss']:.4f}",
        )
        folder = args.run_dir / BASELINE_MODELS / folder_name
    path = folder / released.files[-1]
    return load_strictly(released.build(), released_state_dict(path, released.form), path)
