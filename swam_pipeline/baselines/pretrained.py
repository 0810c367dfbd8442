"""Each baseline trained, saved to a folder and loaded back to plan, the way a Planner is: from a folder, then plan.

    from swam_pipeline.baselines import load_planning_set
    from swam_pipeline.baselines.pretrained import load_baseline, save_baseline, train_baseline

    training = load_planning_set(decoded, "train", (64, 64))
    gnm, report = train_baseline("gnm", "micro", training, load_planning_set(decoded, "val", (64, 64)))
    save_baseline("models/gnm", gnm, report)
    waypoints = load_baseline("gnm", "models/gnm").plan(start_rgb, goal_rgb)   # [N, 8, 2], waypoint units

A folder holds the model's config and weights (diffusers' save_pretrained) and train_report.json
(steps, seconds, the kept step, the segments and goals it trained on, what was chosen on val); the
mean path and NWM's CEM prior keep their arrays in JSON beside it.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from typing import Callable

import numpy as np
import torch

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.gnm import GNM_PRESETS, GNMPolicy, train_gnm
from swam_pipeline.baselines.nomad import NOMAD_PRESETS, TEMPERATURES, NoMaDPolicy, train_nomad
from swam_pipeline.baselines.training import BaselineTrainConfig
from swam_pipeline.errors import InputError
from swam_pipeline.metrics import ate
from swam_pipeline.model.training import TRAIN_REPORT_FILE
from swam_pipeline.stamps import check_stamped

# The trained direct baselines: name -> (presets, model class, training function).
TRAINED_BASELINES = {"gnm": (GNM_PRESETS, GNMPolicy, train_gnm), "nomad": (NOMAD_PRESETS, NoMaDPolicy, train_nomad)}
MEAN_PATH_FILE = "mean_path.json"
PRIOR_FILE = "prior.json"


def train_baseline(
    name: str,
    preset: str,
    training: PlanningSet,
    val: PlanningSet | None = None,
    config: BaselineTrainConfig | None = None,
    device: str = "cpu",
    on_step: Callable | None = None,
    on_budget: Callable | None = None,
    progress=None,
) -> tuple[torch.nn.Module, dict]:
    """(model, training report): `name` ("gnm" or "nomad") of `preset` trained on `training` (its goals as loaded),
    keeping the weights of the best val loss; `config` defaults to the preset's; `progress` (training.FitProgress):
    where its state is kept at each check, to go on from."""
    presets, model_class, train_function = TRAINED_BASELINES[name]
    kwargs, preset_config = presets[preset]
    config = preset_config if config is None else config
    # Seeded here, not only in the training loop: the initial weights would otherwise depend on whatever drew from
    # torch's generator before (the earlier stages, under `swam chain`).
    torch.manual_seed(config.seed)
    model = model_class(**kwargs).to(device)
    result = train_function(model, training, config, on_step=on_step, val=val, on_budget=on_budget, progress=progress)
    return model, {**result, "segments": len(training), "goal_steps": list(config.goal_steps), "seed": config.seed}


def save_baseline(folder: str | pathlib.Path, model, report: dict) -> None:
    folder = pathlib.Path(folder)
    model.save_pretrained(folder)
    (folder / TRAIN_REPORT_FILE).write_text(json.dumps(report, indent=2))


def load_baseline(name_or_class, folder: str | pathlib.Path, device: str = "cpu"):
    """A trained baseline's model from its folder: a name of TRAINED_BASELINES or a model class."""
    folder = pathlib.Path(folder)
    model_class = TRAINED_BASELINES[name_or_class][1] if isinstance(name_or_class, str) else name_or_class
    if not (folder / "config.json").is_file():
        raise InputError(folder, f"no trained {folder.name} model here; run `swam baselines` on that run first")
    check_stamped(folder)
    return model_class.from_pretrained(folder).to(device)


def read_train_report(folder: pathlib.Path) -> dict:
    return json.loads((folder / TRAIN_REPORT_FILE).read_text())


def choose_nomad_temperature(nomad: NoMaDPolicy, val: PlanningSet) -> tuple[float, dict[float, float]]:
    """(temperature, val ATE of each of TEMPERATURES): the best on the val queries, one sampling run."""
    start, goal = val.frames[val.start_rows], val.frames[val.goal_rows]
    scores = {
        t: float(np.mean([ate(p, g) for p, g in zip(nomad.plan(start, goal, seed=0, temperature=t), val.waypoints)]))
        for t in TEMPERATURES
    }
    return min(scores, key=scores.get), scores


def timed(plan: Callable[[], np.ndarray]) -> tuple[np.ndarray, dict[str, float]]:
    """(waypoints, time breakdown) of one call of a policy's plan."""
    began = time.perf_counter()
    waypoints = plan()
    return waypoints, {"policy": time.perf_counter() - began}


def save_mean_path(folder: pathlib.Path, path: np.ndarray, segments: int) -> None:
    (folder / MEAN_PATH_FILE).write_text(json.dumps({"waypoints_units": path.tolist(), "segments": segments}))


def load_mean_path(models: pathlib.Path) -> np.ndarray:
    """The mean path `swam baselines` saved under `models` (<run>/baselines)."""
    path = models / "mean_path" / MEAN_PATH_FILE
    try:
        return np.array(json.loads(path.read_text())["waypoints_units"], np.float64)
    except (OSError, ValueError, KeyError) as error:
        raise InputError(
            path, f"no mean path of a trained run ({type(error).__name__}); run `swam baselines` on that run first"
        ) from None


def save_cem_prior(folder: pathlib.Path, prior: tuple[np.ndarray, np.ndarray], settings) -> None:
    (folder / PRIOR_FILE).write_text(
        json.dumps({"mean": prior[0].tolist(), "std": prior[1].tolist(), "settings": dataclasses.asdict(settings)})
    )


def load_cem_prior(models: pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    """The nwm_cem prior (mean and std of the straight lines' normalised delta) `swam baselines` saved in `models`."""
    path = models / "nwm_cem" / PRIOR_FILE
    try:
        saved = json.loads(path.read_text())
        return np.array(saved["mean"], np.float64), np.array(saved["std"], np.float64)
    except (OSError, ValueError, KeyError) as error:
        raise InputError(
            path,
            f"no nwm_cem prior of a trained run ({type(error).__name__}); run `swam baselines` on that run first",
        ) from None


def load_world_model(folder: pathlib.Path, device: str = "cpu"):
    """The action-conditioned world model of nwm_nomad and nwm_cem (`swam train --world-model`), as a Planner."""
    from swam_pipeline.planner import Planner

    if not (folder / "model" / "config.json").is_file():
        raise InputError(
            folder,
            "no world model for nwm_nomad and nwm_cem: train it with `swam train --run-dir RUN --world-model` (or "
            "leave them out of --methods)",
        )
    world = Planner.from_pretrained(folder, world_model=True, device=device)
    if world.model.condition_encoder is not None or world.model.config.use_vgar:
        raise InputError(
            folder, "this is a SWAM checkpoint, not a world model (`swam train --world-model` writes one)"
        )
    return world
