"""NWM's planners with the released CDiT and Stability's sd-vae-ft-ema, computed as NWM's own code computes them.

    world = load_released_world("~/released")       # cdit_xl_100000.pth.tar and sd-vae-ft-ema/ in that folder
    frames, latents = world.rollout(context, nwm_actions(deltas), generator)   # [B, 8, 3, 224, 224] in [-1, 1]

- One frame is predicted as NWM's `model_forward_wrapper` (isolated_nwm_infer.py) predicts it: the context frames
  (4, in [-1, 1]) encoded by the VAE (a sample of its posterior, times 0.18215), a noise of the latent's shape
  denoised by the CDiT over `diffusion_steps` of its 1,000-step linear schedule with the variance learned within its
  range (IDDPM's respacing; diffusers' DDPMScheduler with "learned_range" and "linspace" spacing takes the same
  steps), decoded and clipped; the predicted frame's offset in time is its frames ahead over 128.
- A rollout is NWM's `autoregressive_rollout` (planning_eval.py): one frame a step, each from one step's action,
  the predicted frame appended to the context and the oldest dropped.
- NWM's actions are the normalised (dx, dy) of each step and the change of its direction's heading (radians, not
  normalised) as a third component (`nwm_actions`).
- nwm_cem_released: NWM's CEM (`generate_actions`): straight lines of one (dx, dy, yaw) drawn per sample around
  the dataset's mu with std var_scale (data_hyperparams_plan.yaml), the yaw times pi added to the last step, each
  sample's rollout scored `repeats` times by the distance of its last frame to the goal (LPIPS), the top k refit;
  the plan is the final mean. NWM's README plans with 120 samples, top 5, one iteration, 3 repeats, 250 steps.
- nwm_nomad_xN_released: N of the released NoMaD's samples, each rolled out, the one whose last frame is nearest the
  goal (the NWM paper's NoMaD + NWM ranking).

One generator, drawn in the reference's order (the posterior sample, the initial noise, then one noise a step with
the last step's too, which IDDPM draws and does not use), gives for a seed the sample NWM's code gives after
torch.manual_seed of it: tests/test_official_parity.py compares both on deterministic weights.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re
import time
from typing import Callable

import numpy as np
import torch
from diffusers import AutoencoderKL, DDPMScheduler
from diffusers.models.autoencoders.vae import DiagonalGaussianDistribution

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.nwm import (
    CANDIDATE_COUNTS,
    CEM_METHOD,
    METHOD_PREFIX,
    CEMResult,
    NWMPlanner,
    Rollouts,
    ssim_distance,
)
from swam_pipeline.baselines.official.cdit import CDIT_SIZES, SD_VAE_SCALING, CDiT
from swam_pipeline.baselines.official.checkpoints import load_strictly, released_state_dict
from swam_pipeline.baselines.official.planners import (
    RELEASED_POLICIES,
    RELEASED_SUFFIX,
    ReleasedModel,
    context_rows,
    released_file,
)
from swam_pipeline.datasets.actions import ACTION_MAX, ACTION_MIN, HORIZON
from swam_pipeline.errors import InputError
from swam_pipeline.sampling import query_seed

NWM_CHECKPOINT = ReleasedModel(
    ("cdit_xl_100000.pth.tar",), "ema", CDiT, (224, 224), "https://huggingface.co/facebook/nwm (CC-BY-NC)"
)
# NWM's planners with the released CDiT: NoMaD's candidates ranked by it, and its CEM.
RELEASED_WORLD_PLANNERS = ("nwm_nomad", "nwm_cem")
OFFICIAL_MODELS = (*RELEASED_POLICIES, *RELEASED_WORLD_PLANNERS)
SD_VAE_FOLDER = "sd-vae-ft-ema"
SD_VAE_SOURCE = "https://huggingface.co/stabilityai/sd-vae-ft-ema"
NWM_DIFFUSION_STEPS = 250
# rel_t = frames ahead / 128 (isolated_nwm_infer.py)
FRAMES_PER_UNIT_TIME = 128.0
# (mu, var_scale) of the CEM's (dx, dy, yaw) per dataset, from NWM's config/data_hyperparams_plan.yaml.
NWM_CEM_PRIORS = {
    "recon": ((-0.1, 0.0, 0.0), (0.02, 0.1, 0.1)),
    "tartan_drive": ((0.5, 0.0, 0.0), (0.07, 0.1, 0.1)),
    "scand": ((-0.25, 0.0, 0.0), (0.04, 0.1, 0.1)),
    "sacson": ((-0.33, 0.0, 0.0), (0.03, 0.1, 0.1)),
}
# The GNM mix's names of NWM's datasets (swam_pipeline.datasets.specs).
NWM_PRIOR_OF = {"berkeley_gnm_recon": "recon", "berkeley_gnm_sac_son": "sacson"}
# Where a run's dataset has no NWM prior: the training paths' (dx, dy) with NWM's yaw mu and scale.
YAW_PRIOR = (0.0, 0.1)


@dataclasses.dataclass(frozen=True)
class NWMCEMSettings:
    """NWM's CEM as its README runs it (planning_eval.py --num_samples 120 --topk 5 --opt_steps 1
    --num_repeat_eval 3)."""

    samples: int = 120
    top_k: int = 5
    iterations: int = 1
    repeats: int = 3
    # planning_eval.py rolls the repeats out together up to this many rollouts, one repeat after another above it
    batch_limit: int = 120


def nwm_scheduler(steps: int = NWM_DIFFUSION_STEPS) -> DDPMScheduler:
    """NWM's sampler (create_diffusion(str(steps))): 1,000 linear steps respaced to `steps`, learned variance."""
    scheduler = DDPMScheduler(
        num_train_timesteps=1000,
        beta_schedule="linear",
        beta_start=1e-4,
        beta_end=0.02,
        variance_type="learned_range",
        clip_sample=False,
        prediction_type="epsilon",
        timestep_spacing="linspace",
    )
    scheduler.set_timesteps(steps)
    return scheduler


def cdit_for_weights(weights: dict[str, torch.Tensor], path: str | os.PathLike) -> CDiT:
    """The CDiT whose state dict `weights` is, its size read from the shapes (NWM's sizes only: the heads are not in
    the shapes)."""
    try:
        embed, pos_embed = weights["x_embedder.proj.weight"], weights["pos_embed"]
        final = weights["final_layer.linear.weight"]
        hidden_size, in_channels, patch_size = embed.shape[0], embed.shape[1], embed.shape[2]
        depth = 1 + max(int(m.group(1)) for key in weights if (m := re.match(r"blocks\.(\d+)\.", key)))
        mlp_ratio = weights["blocks.0.mlp.fc1.weight"].shape[0] / hidden_size
    except (KeyError, IndexError, ValueError) as error:
        raise InputError(path, f"not a CDiT state dict (no {error})") from None
    sizes = {shape: name for name, shape in CDIT_SIZES.items()}
    heads = [h for (d, w, p, h) in CDIT_SIZES.values() if (d, w, p) == (depth, hidden_size, patch_size)]
    if not heads:
        known = ", ".join(f"{n} ({d} blocks of {w})" for (d, w, _, _), n in sizes.items())
        raise InputError(path, f"a CDiT of {depth} blocks of width {hidden_size} is none of NWM's sizes: {known}")
    side = round((pos_embed.shape[1]) ** 0.5) * patch_size
    return CDiT(
        input_size=side,
        context_size=pos_embed.shape[0] - 1,
        patch_size=patch_size,
        in_channels=in_channels,
        hidden_size=hidden_size,
        depth=depth,
        num_heads=heads[0],
        mlp_ratio=mlp_ratio,
        learn_sigma=final.shape[0] == patch_size * patch_size * in_channels * 2,
    )


def load_released_cdit(folder: str | os.PathLike) -> CDiT:
    """NWM's released CDiT from `folder` (ckp["ema"] of cdit_xl_100000.pth.tar), loaded strictly, in eval mode."""
    path = released_file("nwm", folder, NWM_CHECKPOINT)
    weights = released_state_dict(path, NWM_CHECKPOINT.form)
    return load_strictly(cdit_for_weights(weights, path), weights, path)


def sd_vae_folder(folder: str | os.PathLike) -> pathlib.Path:
    """`folder`/sd-vae-ft-ema, or an InputError saying what to put there."""
    vae = pathlib.Path(folder) / SD_VAE_FOLDER
    if not (vae / "config.json").is_file():
        raise InputError(
            vae,
            f"no VAE: put stabilityai/sd-vae-ft-ema here in diffusers layout (config.json and "
            f"diffusion_pytorch_model.safetensors; {SD_VAE_SOURCE})",
        )
    return vae


def official_files(names: list[str] | tuple[str, ...], folder: str | os.PathLike) -> list[pathlib.Path]:
    """The files the released `names` (of OFFICIAL_MODELS) read from `folder`; a missing one is an InputError naming
    it and where it is published."""
    files = []
    for name in names:
        if name in RELEASED_POLICIES:
            files.append(released_file(name, folder, RELEASED_POLICIES[name]))
            continue
        vae = sd_vae_folder(folder)
        files += [released_file("nwm", folder, NWM_CHECKPOINT), vae / "config.json"]
        files += sorted(vae.glob("diffusion_pytorch_model.*"))
        if name == "nwm_nomad":
            files.append(released_file("nomad", folder, RELEASED_POLICIES["nomad"]))
    return list(dict.fromkeys(files))


def load_sd_vae(folder: str | os.PathLike) -> AutoencoderKL:
    """Stability's sd-vae-ft-ema from `folder`/sd-vae-ft-ema (diffusers layout), as NWM loads it."""
    path = sd_vae_folder(folder)
    try:
        vae = AutoencoderKL.from_pretrained(path)
    except (OSError, ValueError, RuntimeError) as error:
        raise InputError(
            path, f"not an AutoencoderKL in diffusers layout ({str(error).splitlines()[0][:160]})"
        ) from None
    config = vae.config
    if config.latent_channels != 4 or len(config.block_out_channels) != 4:
        raise InputError(
            path,
            f"NWM's CDiT takes 4 latent channels at 1/8 of the frame; this VAE has {config.latent_channels} at "
            f"1/{2 ** (len(config.block_out_channels) - 1)}",
        )
    return vae.eval().requires_grad_(False)


def unnormalize_torch(deltas: torch.Tensor) -> torch.Tensor:
    """misc.unnormalize_data with NWM's action_stats, in the tensor's own dtype (as the reference computes it)."""
    low, high = (torch.tensor(v.tolist()).to(deltas) for v in (ACTION_MIN, ACTION_MAX))
    return (deltas + 1) / 2 * (high - low) + low


def heading_changes(deltas: torch.Tensor) -> torch.Tensor:
    """misc.calculate_delta_yaw: [K, T, 2] unnormalised deltas -> [K, T, 1] the change of each step's heading."""
    heading = torch.atan2(deltas[..., 1], deltas[..., 0]).unsqueeze(-1)
    heading = torch.cat((torch.zeros(heading.shape[0], 1, 1).to(heading), heading), dim=1)
    return heading[:, 1:] - heading[:, :-1]


def nwm_actions(normalized_deltas: torch.Tensor) -> torch.Tensor:
    """[K, T, 2] normalised deltas -> [K, T, 3], NWM's actions: the deltas and the change of heading."""
    return torch.cat((normalized_deltas, heading_changes(unnormalize_torch(normalized_deltas))), dim=-1)


def frames_to_input(frames: np.ndarray) -> torch.Tensor:
    """uint8 frames [..., H, W, 3] -> [..., 3, H, W] in [-1, 1] (NWM's transform after its crop and resize)."""
    unit = torch.from_numpy(np.ascontiguousarray(frames[..., :3])).float() / 255.0
    return (unit.movedim(-1, -3) - 0.5) / 0.5


def input_to_frames(images: torch.Tensor) -> np.ndarray:
    """[..., 3, H, W] in [-1, 1] -> uint8 [..., H, W, 3]."""
    unit = ((images.float().cpu() + 1) / 2).clamp(0, 1).movedim(-3, -1)
    return (unit * 255).round().to(torch.uint8).numpy()


class ReleasedWorldModel:
    """The released CDiT with the VAE and NWM's sampler: predict(context, action) and rollout(context, actions)."""

    def __init__(
        self,
        cdit: CDiT,
        vae: AutoencoderKL,
        diffusion_steps: int = NWM_DIFFUSION_STEPS,
        device: torch.device | str = "cpu",
        vae_batch: int = 32,
    ):
        """vae_batch: frames the VAE encodes or decodes at once (NWM's CEM encodes 480 context frames a step)."""
        self.cdit, self.vae, self.device = cdit.to(device).eval(), vae.to(device).eval(), device
        self.diffusion_steps, self.vae_batch = diffusion_steps, vae_batch
        self.scheduler = nwm_scheduler(diffusion_steps)
        side = cdit.config.input_size * 8
        self.image_size, self.context_size = (side, side), cdit.config.context_size

    @torch.no_grad()
    def predict(
        self, context: torch.Tensor, action: torch.Tensor, frames_ahead: int, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """context [B, T >= context_size, 3, H, W] in [-1, 1], action [B, 3] -> (the frame `frames_ahead` after the
        context's last, [B, 3, H, W] in [-1, 1]; its latent [B, 4, h, w])."""
        batch, count = context.shape[:2]
        device = self.device
        rel_t = (torch.ones(batch) * (1.0 / FRAMES_PER_UNIT_TIME) * frames_ahead).to(device)
        # encoded (and decoded) in chunks, the posterior sampled once for all: the same draws as one batch
        chunks = context.flatten(0, 1).to(device).split(self.vae_batch)
        posterior = DiagonalGaussianDistribution(
            torch.cat([self.vae.encode(c).latent_dist.parameters for c in chunks])
        )
        latents = posterior.sample(generator).mul_(SD_VAE_SCALING).unflatten(0, (batch, count))
        x_cond = latents[:, : self.context_size]
        x = torch.randn((batch, *latents.shape[2:]), generator=generator).to(device)
        action = action.to(device)
        for t in self.scheduler.timesteps:
            out = self.cdit(x, t.expand(batch).to(device), action, x_cond, rel_t)
            x = self.scheduler.step(out, t, x, generator=generator).prev_sample
        torch.randn(x.shape, generator=generator)  # IDDPM's last step draws a noise it does not use
        frames = torch.cat([self.vae.decode(c / SD_VAE_SCALING).sample for c in x.split(self.vae_batch)])
        return torch.clip(frames, -1.0, 1.0), x

    def rollout(
        self, context: torch.Tensor, actions: torch.Tensor, generator: torch.Generator, stride: int = 1
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """context [B, context_size, 3, H, W], actions [B, T, 3] (NWM's, one a frame) -> the predicted frames
        [B, T / stride, 3, H, W] and their latents, `stride` frames a step."""
        actions = actions.unflatten(1, (-1, stride)).sum(2)
        frames, latents = [], []
        for step in range(actions.shape[1]):
            frame, latent = self.predict(context, actions[:, step], stride, generator)
            context = torch.cat((context.to(frame), frame.unsqueeze(1)), dim=1)[:, 1:]
            frames.append(frame)
            latents.append(latent)
        return torch.stack(frames, 1), torch.stack(latents, 1)


def load_released_world(
    folder: str | os.PathLike, diffusion_steps: int = NWM_DIFFUSION_STEPS, device: torch.device | str = "cpu"
) -> ReleasedWorldModel:
    """The released CDiT and sd-vae-ft-ema from `folder`, each missing file named with where it is published."""
    vae_folder = sd_vae_folder(folder)  # both named before the large file is read
    cdit = load_released_cdit(folder)
    return ReleasedWorldModel(cdit, load_sd_vae(vae_folder.parent), diffusion_steps, device)


class ReleasedRollouts:
    """The released world model as NWMPlanner's rollouts: encode(context) and (context, deltas, seed) -> Rollouts."""

    def __init__(self, world: ReleasedWorldModel):
        self.world = world

    def encode(self, context_frames: np.ndarray) -> torch.Tensor:
        """uint8 context frames [context_size + ..., H, W, 3] at the world model's size -> [1, T, 3, H, W]."""
        return frames_to_input(context_frames[-self.world.context_size :])[None]

    def __call__(self, context: torch.Tensor, actions: torch.Tensor, seed: int) -> Rollouts:
        """Roll out normalised deltas [K, T, 2] from the context; last frames [K, 3, H, W] in [-1, 1]."""
        began = time.perf_counter()
        generator = torch.Generator().manual_seed(int(seed))
        frames, latents = self.world.rollout(
            context.expand(len(actions), -1, -1, -1, -1), nwm_actions(actions.float()), generator
        )
        return Rollouts(frames[:, -1].cpu(), latents.cpu(), time.perf_counter() - began)


class ReleasedNoMaDCandidates:
    """The released NoMaD as NWMPlanner's candidate policy: plan(contexts, goals, seed, temperature) -> [K, 8, 2],
    K samples for the first context and goal (K rows of one query, as NWMPlanner repeats them)."""

    def __init__(self, policy):
        self.policy = policy

    def plan(self, contexts: np.ndarray, goals: np.ndarray, seed: int, temperature: float = 1.0) -> np.ndarray:
        if temperature != 1.0:
            raise ValueError("the released NoMaD samples at its own noise scale (temperature 1)")
        return self.policy.samples(contexts[0], goals[:1], len(contexts), seed)


def cem_prior(dataset: str, fitted: Callable[[], tuple[np.ndarray, np.ndarray]]):
    """NWM's (mu, var_scale) of `dataset` (its name or the GNM mix's name of it), else the training paths' mean
    normalised delta and its std (`fitted()`) with NWM's yaw terms; and which it is."""
    name = NWM_PRIOR_OF.get(dataset, dataset)
    if name in NWM_CEM_PRIORS:
        mu, scale = NWM_CEM_PRIORS[name]
        return np.array(mu), np.array(scale), f"NWM's {name} prior"
    mean, std = fitted()
    mu = np.append(np.asarray(mean, np.float64), YAW_PRIOR[0])
    scale = np.append(np.asarray(std, np.float64), YAW_PRIOR[1])
    return mu, scale, "the training paths' straight-line prior (NWM has none for this dataset) with NWM's yaw terms"


@dataclasses.dataclass
class NWMCEMResult(CEMResult):
    heading: float = 0.0  # the plan's final heading, radians (NWM's pred_yaw)


class ReleasedCEMPlanner:
    """nwm_cem_released: NWM's generate_actions for one query with the released world model."""

    def __init__(
        self,
        world: ReleasedWorldModel,
        mu: np.ndarray,
        var_scale: np.ndarray,
        distance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        settings: NWMCEMSettings = NWMCEMSettings(),
        horizon: int = HORIZON,
    ):
        """distance(frames [N, 3, H, W], goals [N, 3, H, W], both in [-1, 1]) -> [N] (NWM: LPIPS with AlexNet)."""
        self.world, self.distance, self.settings, self.horizon = world, distance, settings, horizon
        self.mu, self.var_scale = torch.tensor(mu, dtype=torch.float32), torch.tensor(var_scale, dtype=torch.float32)

    def lines(self, sample: torch.Tensor) -> torch.Tensor:
        """[N, 3] (dx, dy, yaw) -> NWM's actions [N, horizon, 3] of straight lines, the yaw times pi on the last."""
        deltas = sample[:, :2].unsqueeze(1).repeat(1, self.horizon, 1)
        deltas = torch.cat((deltas, heading_changes(unnormalize_torch(deltas))), dim=-1)
        deltas[:, -1, -1] += sample[:, -1] * np.pi
        return deltas

    def scores(self, context: torch.Tensor, goal: torch.Tensor, actions: torch.Tensor, generator) -> torch.Tensor:
        """Each action sequence's distance of its last frame to the goal, the mean of `repeats` rollouts."""
        settings, count = self.settings, len(actions)
        if settings.repeats * count > settings.batch_limit:
            repeated = []
            for _ in range(settings.repeats):
                frames, _ = self.world.rollout(context.expand(count, -1, -1, -1, -1), actions, generator)
                repeated.append(self.distance(frames[:, -1], goal.expand(count, -1, -1, -1)).flatten())
            return torch.stack(repeated).mean(dim=0)
        expanded = actions.repeat(settings.repeats, 1, 1)
        frames, _ = self.world.rollout(context.expand(len(expanded), -1, -1, -1, -1), expanded, generator)
        distances = self.distance(frames[:, -1], goal.expand(len(expanded), -1, -1, -1)).flatten()
        return distances.view(settings.repeats, -1).mean(dim=0)

    @torch.no_grad()
    def plan(self, context: torch.Tensor, goal: torch.Tensor, seed: int) -> CEMResult:
        """context [1, context_size, 3, H, W], goal [1, 3, H, W] in [-1, 1] -> the final mean's path (waypoint
        units)."""
        settings = self.settings
        generator = torch.Generator().manual_seed(int(seed))
        mu, sigma = self.mu.clone(), self.var_scale.clone()
        parts = {"sample": 0.0, "rollouts": 0.0, "rank": 0.0}
        for _ in range(settings.iterations):
            began = time.perf_counter()
            sample = torch.randn((settings.samples, 3), generator=generator) * sigma + mu
            actions = self.lines(sample)
            rolled = time.perf_counter()
            scores = self.scores(context, goal, actions, generator).cpu()
            ranked = time.perf_counter()
            top = actions[torch.argsort(scores)[: settings.top_k]][:, -1]
            mu, sigma = top.mean(dim=0), top.std(dim=0)
            done = time.perf_counter()
            parts["sample"] += rolled - began
            parts["rollouts"] += ranked - rolled
            parts["rank"] += done - ranked
        final = self.lines(mu[None])
        waypoints = torch.cumsum(unnormalize_torch(final[:, :, :2]), dim=1)[0]
        rollouts = settings.samples * settings.repeats * settings.iterations
        return NWMCEMResult(waypoints.double().numpy(), torch.empty(0), parts, rollouts, float(final[0, :, -1].sum()))


def frame_distance(lpips=None) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """distance(frames [N, 3, H, W], goals [N or 1, 3, H, W] in [-1, 1]) -> [N]: LPIPS with its model `lpips`, as
    NWM ranks, else 1 - SSIM of the uint8 frames."""
    if lpips is not None:
        return lambda frames, goals: lpips(frames.float().cpu(), goals.float().cpu().expand_as(frames))
    return lambda frames, goals: torch.from_numpy(
        ssim_distance(input_to_frames(frames), input_to_frames(goals.expand_as(frames))[0])
    )


def released_world_planners(
    world: ReleasedWorldModel,
    world_queries: PlanningSet,
    nomad=None,
    nomad_queries: PlanningSet | None = None,
    cem: ReleasedCEMPlanner | None = None,
    distance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    seeds: int = 1,
    cem_seeds: int = 1,
) -> dict:
    """{method: (seeds, plan(row, seed) -> (waypoints [8, 2], time breakdown))} of nwm_nomad_x2..x16_released (the
    released NoMaD's candidates, `nomad` a ReleasedPolicy on `nomad_queries`) and nwm_cem_released (`cem`), each
    left out when its part is None; `world_queries` and `nomad_queries` are the same queries at each model's size."""
    distance = distance or frame_distance()
    context_of = lambda row: world_queries.frames[context_rows(world_queries, row, world.context_size - 1)]  # noqa: E731

    def goal_of(row: int) -> torch.Tensor:
        return frames_to_input(np.asarray(world_queries.frames[world_queries.goal_rows[row : row + 1]]))

    planners = {}
    if nomad is not None:
        ranking = NWMPlanner(
            ReleasedNoMaDCandidates(nomad),
            None,
            lambda frames, goal: distance(frames, goal).numpy(),
            rollouts=ReleasedRollouts(world),
        )
        results = {}  # (row, seed) -> (waypoints, time breakdown) of each count: one set of rollouts serves all

        def ranked(row: int, seed: int, count: int):
            if (row, seed) not in results:
                context, goal = nomad.frames(nomad_queries, row)
                result = ranking.plan(
                    context[None],
                    goal,
                    np.asarray(context_of(row)),
                    goal_of(row),
                    query_seed(seed, world_queries.ids[row]),
                )
                results[row, seed] = result.waypoints, result.time_breakdown
            waypoints, breakdown = results[row, seed]
            return waypoints[count], breakdown[count]

        planners |= {
            f"{METHOD_PREFIX}{n}{RELEASED_SUFFIX}": (list(range(seeds)), lambda row, seed, n=n: ranked(row, seed, n))
            for n in CANDIDATE_COUNTS
        }
    if cem is not None:

        def plan_cem(row: int, seed: int):
            began = time.perf_counter()
            context = ReleasedRollouts(world).encode(np.asarray(context_of(row)))
            encoded = time.perf_counter() - began
            result = cem.plan(context, goal_of(row), query_seed(seed, world_queries.ids[row]))
            return result.waypoints, {"encode": encoded, **result.time_breakdown}

        planners[f"{CEM_METHOD}{RELEASED_SUFFIX}"] = (list(range(cem_seeds)), plan_cem)
    return planners
