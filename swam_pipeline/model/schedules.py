"""The training noise schedule: SWAM's own DDPM schedule, or the one a pretrained CogVideoX model was trained with.

CogVideoX was trained with v-prediction on a scaled_linear schedule whose SNR is shifted (`snr_shift_scale`) and
rescaled to zero at the last step, and is sampled with trailing timesteps: its `scheduler/scheduler_config.json`
(`CogVideoXDDIMScheduler` or `CogVideoXDPMScheduler`). Fine-tuning it under another schedule throws away what it
learned, so `swam train --init-from DIR` trains under DIR's schedule, with diffusers' own CogVideoX schedulers, and
sampling follows it.
"""

from __future__ import annotations

import json
import pathlib

from diffusers import CogVideoXDDIMScheduler, CogVideoXDPMScheduler, DDPMScheduler

from swam_pipeline.errors import InputError

SCHEDULER_CONFIG = "scheduler_config.json"
TRAINING_SCHEDULERS = {cls.__name__: cls for cls in (DDPMScheduler, CogVideoXDDIMScheduler, CogVideoXDPMScheduler)}
COGVIDEOX_SCHEDULERS = (CogVideoXDDIMScheduler, CogVideoXDPMScheduler)


def scheduler_from_config(config: dict, source="a noise schedule"):
    """The training scheduler a saved config describes (its `_class_name`, one of TRAINING_SCHEDULERS)."""
    name = config.get("_class_name", DDPMScheduler.__name__)
    if name not in TRAINING_SCHEDULERS:
        raise InputError(source, f"scheduler {name}: expected one of {', '.join(TRAINING_SCHEDULERS)}")
    return TRAINING_SCHEDULERS[name].from_config(config)


def load_scheduler(folder: str | pathlib.Path):
    """A checkpoint's training scheduler (its scheduler/ folder)."""
    path = pathlib.Path(folder) / SCHEDULER_CONFIG
    return scheduler_from_config(json.loads(path.read_text()), path)


def pretrained_noise_schedule(init_from: str | pathlib.Path) -> dict | None:
    """The scheduler config of a pretrained CogVideoX folder (the model folder, or its transformer/ beside
    scheduler/), None when it has none."""
    folder = pathlib.Path(init_from)
    for candidate in (folder / "scheduler", folder.parent / "scheduler"):
        path = candidate / SCHEDULER_CONFIG
        if path.is_file():
            try:
                config = json.loads(path.read_text())
            except ValueError as error:
                raise InputError(path, f"not a scheduler config ({error})") from None
            scheduler_from_config(config, path)  # refused here, before anything is trained, if it is not one
            return config
    return None
