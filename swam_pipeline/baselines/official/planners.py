"""The released GNM, ViNT and NoMaD as query planners, with their own preprocessing.

    weights = "~/released"                        # gnm_large.pth, vint.pth, nomad.pth as their authors published them
    policy = load_released_policy("nomad", weights)
    queries = load_planning_set(decoded, "test", policy.image_size)
    waypoints = policy.plan(queries, row, seed=0)   # [8, 2], waypoint units, the query's start frame

Each takes what its reference code takes: the start frame with the frames before it (GNM and ViNT 5, NoMaD 3; an
episode's first frames repeat its first frame, as a robot's context queue does not exist yet), the goal frame, each
centre-cropped to 4:3 and resized to the model's input (GNM, ViNT 85x64; NoMaD 96x96), scaled to [0, 1] and
normalised with ImageNet's mean and std. Outputs are in units of the dataset's metric waypoint spacing, as the
models were trained (GNM and ViNT divide positions by it; NoMaD also normalises its deltas with action_stats, which
`unnormalize_deltas` undoes). GNM and ViNT predict 5 waypoints: the 3 after them continue the last step, so that
every method is scored on the protocol's 8 (docs/evaluation.md says so beside their rows).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import Callable

import numpy as np
import torch
from diffusers import DDPMScheduler

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.official.checkpoints import load_strictly, released_state_dict
from swam_pipeline.baselines.official.visualnav import GNM, NoMaD, ViNT
from swam_pipeline.datasets.actions import HORIZON, deltas_to_waypoints, unnormalize_deltas
from swam_pipeline.errors import InputError

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
# A released model's rows: <method>_released.
RELEASED_SUFFIX = "_released"
VISUALNAV_WEIGHTS = "https://drive.google.com/drive/folders/1a9yWR2iooXFAqjQHetz263--4_2FFggg (visualnav-transformer)"


@dataclasses.dataclass(frozen=True)
class ReleasedModel:
    """A released checkpoint: the file names it goes by, how it was saved, the class it fits, its input size."""

    files: tuple[str, ...]
    form: str
    build: Callable[[], torch.nn.Module]
    image_size: tuple[int, int]  # (height, width)
    source: str = VISUALNAV_WEIGHTS


RELEASED_POLICIES = {
    "gnm": ReleasedModel(("gnm_large.pth", "gnm.pth"), "pickled_module", GNM, (64, 85)),
    "vint": ReleasedModel(("vint.pth",), "pickled_module", ViNT, (64, 85)),
    "nomad": ReleasedModel(("nomad.pth",), "state_dict", NoMaD, (96, 96)),
}


def released_file(name: str, folder: str | os.PathLike, released: ReleasedModel) -> pathlib.Path:
    """The file of `name` in `folder`, or an InputError saying which file goes where and where it is published."""
    folder = pathlib.Path(folder)
    for file in released.files:
        if (folder / file).is_file():
            return folder / file
    files = " or ".join(released.files)
    raise InputError(folder, f"no released {name} checkpoint: put {files} here ({released.source})")


def load_released_model(name: str, folder: str | os.PathLike) -> torch.nn.Module:
    """The released `name` ("gnm", "vint", "nomad") from `folder`, loaded strictly, in eval mode."""
    released = RELEASED_POLICIES[name]
    path = released_file(name, folder, released)
    return load_strictly(released.build(), released_state_dict(path, released.form), path)


def nomad_noise_scheduler(model: torch.nn.Module) -> DDPMScheduler:
    """NoMaD's training and sampling schedule (nomad.yaml: 10 steps, squaredcos_cap_v2, clipped samples)."""
    return DDPMScheduler(
        num_train_timesteps=model.config.num_diffusion_iters,
        beta_schedule="squaredcos_cap_v2",
        clip_sample=True,
        prediction_type="epsilon",
    )


def to_model_input(frames: np.ndarray, device: torch.device | str = "cpu") -> torch.Tensor:
    """uint8 frames [N, H, W, 3] at the model's size -> [1, 3 * N, H, W], ImageNet-normalised, oldest first."""
    unit = (frames[..., :3].astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    stacked = torch.from_numpy(np.ascontiguousarray(unit.transpose(0, 3, 1, 2)))
    return stacked.reshape(1, -1, *frames.shape[1:3]).to(device)


def context_rows(queries: PlanningSet, row: int, context_size: int) -> np.ndarray:
    """The frame rows of a query's context, oldest first, ending at its start frame; before the episode's first
    frame, its first frame again."""
    if queries.first_rows is None:
        raise ValueError("the released policies need each query's episode start (load_planning_set records it)")
    start, first = int(queries.start_rows[row]), int(queries.first_rows[row])
    return np.maximum(np.arange(start - context_size, start + 1), first)


def extended_to_horizon(waypoints: np.ndarray, horizon: int = HORIZON) -> np.ndarray:
    """[T, 2] waypoints continued to `horizon` by repeating the last step (GNM's and ViNT's 5 -> the protocol's 8)."""
    if len(waypoints) >= horizon:
        return waypoints[:horizon]
    last_step = waypoints[-1] - (waypoints[-2] if len(waypoints) > 1 else 0.0)
    extra = waypoints[-1] + last_step * np.arange(1, horizon - len(waypoints) + 1)[:, None]
    return np.concatenate([waypoints, extra])


class ReleasedPolicy:
    """A released model with its preprocessing: plan(queries, row, seed) -> waypoints [8, 2], waypoint units."""

    def __init__(self, name: str, model: torch.nn.Module, device: torch.device | str = "cpu"):
        self.name, self.model, self.device = name, model.to(device).eval(), device
        self.image_size = RELEASED_POLICIES[name].image_size
        self.context_size = model.config.context_size
        if name == "nomad":
            self.scheduler = nomad_noise_scheduler(model)

    @property
    def stochastic(self) -> bool:
        return self.name == "nomad"

    def frames(self, queries: PlanningSet, row: int) -> tuple[np.ndarray, np.ndarray]:
        """(the context frames [context_size + 1, H, W, 3], oldest first; the goal frame [1, H, W, 3]) of `row`."""
        frames = np.asarray(queries.frames[context_rows(queries, row, self.context_size)])
        goal = np.asarray(queries.frames[queries.goal_rows[row : row + 1]])
        if frames.shape[1:3] != self.image_size:
            raise ValueError(f"{self.name}: frames of {frames.shape[1:3]}, the released model takes {self.image_size}")
        return frames, goal

    @torch.no_grad()
    def plan(self, queries: PlanningSet, row: int, seed: int = 0) -> np.ndarray:
        context, goal = self.frames(queries, row)
        if not self.stochastic:
            _, actions = self.model(to_model_input(context, self.device), to_model_input(goal, self.device))
            return extended_to_horizon(actions[0, :, :2].double().cpu().numpy())
        return self.samples(context, goal, 1, seed)[0]

    @torch.no_grad()
    def samples(self, context: np.ndarray, goal: np.ndarray, count: int, seed: int) -> np.ndarray:
        """NoMaD's `count` paths [count, 8, 2] (waypoint units) from its context frames and goal (uint8, oldest
        first), the noise of all of them from one generator seeded by `seed`."""
        config = self.model.config
        context, goal = to_model_input(context, self.device), to_model_input(goal, self.device)
        encoding = self.model.vision_encoder(context, goal, torch.zeros(1, dtype=torch.long, device=self.device))
        encoding = encoding.expand(count, -1)
        generator = torch.Generator().manual_seed(int(seed))  # on the CPU: the same samples on every device
        actions = torch.randn((count, config.len_traj_pred, 2), generator=generator).to(self.device)
        self.scheduler.set_timesteps(config.num_diffusion_iters)
        for t in self.scheduler.timesteps:
            noise = self.model.noise_pred_net(actions, t.to(self.device), global_cond=encoding)
            actions = self.scheduler.step(noise, t, actions, generator=generator).prev_sample
        return deltas_to_waypoints(unnormalize_deltas(actions.double().cpu().numpy()))
