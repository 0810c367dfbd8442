"""The run-folder side of `swam baselines`: each baseline trained into <run>/baselines/<method>, the choices made on
val saved with it (nomad's temperature, nwm_nomad's candidate temperature), the CEM prior fitted and kept, and a
trained run's read back (--models-from)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch
from tqdm import tqdm

from stages.progress import budget_progress, kept_weights, report, step_progress
from stages.run_folder import (
    BASELINE_KIND,
    BASELINE_MODELS,
    DECODED,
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
from swam_pipeline.model.training import TRAIN_REPORT_FILE
from swam_pipeline.errors import InputError

from stages.baselines_arguments import CEM, NAME, REGRESSOR, training_config


def condition_regressor(args, trained_models, queries, presets_name: str):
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
        config = training_config(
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
        with atomic_folder(args.run_dir / BASELINE_MODELS / REGRESSOR, BASELINE_KIND) as folder:
            model.save_pretrained(folder)
            (folder / TRAIN_REPORT_FILE).write_text(json.dumps({**result, "seed": config.seed}, indent=2))
            stamp_folder(folder, NAME, {"method": REGRESSOR}, "")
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


def train_into_run(args, name: str, train_config, training, val):
    rule = train_config.stop_rule
    steps = rule.steps(train_config.batch_size) if rule.active else train_config.steps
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
        )
    with atomic_folder(args.run_dir / BASELINE_MODELS / name, BASELINE_KIND) as folder:
        save_baseline(folder, model, result)
        stamp_folder(folder, NAME, {"method": name}, "")
    # the queries are planned with the weights as saved: what a run planning with --models-from (or a torchrun rank)
    # loads, to the last bit (the trained copy in memory sums in another order: 1e-8 apart)
    model = load_baseline(name, args.run_dir / BASELINE_MODELS / name, args.device)
    stop = kept_weights(result)
    report(
        NAME,
        f"{name}: {result['steps']} steps of {train_config.batch_size} in {result['seconds']:.0f} s{stop}; final loss "
        f"{result['final_loss']:.4f}",
    )
    return model


def choose_temperature(args, nomad: NoMaDPolicy, val, fixed: float | None) -> None:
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
    save_nomad_choice(args, nomad, {"temperature": float(fixed), **choice})


def save_nomad_choice(args, nomad: NoMaDPolicy, chosen: dict) -> None:
    """nomad's folder written again with its training report extended by what was chosen on val."""
    folder = args.run_dir / BASELINE_MODELS / "nomad"
    trained = read_train_report(folder)
    with atomic_folder(folder, BASELINE_KIND) as staging:
        save_baseline(staging, nomad, {**trained, **chosen})
        stamp_folder(staging, NAME, {"method": "nomad"}, "")


def candidate_temperature(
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
    save_nomad_choice(
        args,
        nwm.policy,
        {
            "candidate_temperature": chosen,
            "candidate_temperature_val_ate": {f"{t:g}": round(v, 4) for t, v in scores.items()},
            "candidate_temperature_val_queries": queries,
        },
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
