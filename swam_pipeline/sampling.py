"""The reverse process over the joint state (RGB latents, depth latents, actions), in one pass.

Samplers: the paper's DDPM ancestral sampler over all training steps, and diffusers' DDIM and
DPM-Solver++ with few steps. Each modality gets its own scheduler instance, since multistep
solvers keep a history of model outputs per state.
"""

from __future__ import annotations

import copy
import time
import zlib
from dataclasses import dataclass

import numpy as np
import torch
from diffusers import CogVideoXDDIMScheduler, DDIMScheduler, DDPMScheduler, DPMSolverMultistepScheduler

from swam_pipeline.errors import InputError
from swam_pipeline.model.schedules import COGVIDEOX_SCHEDULERS
from swam_pipeline.model.transformer import SWAMTransformer
from swam_pipeline.precision import compute

SAMPLERS = ("ddpm", "ddim", "dpm++")
# How a planner drawing several samples of one query picks the one it plans with: "goal", the sample whose predicted
# last frame lies nearest the goal's latent (NWM ranks its candidates by the goal image, with a separate world model);
# "medoid", the sample whose path lies nearest the others' (uses no frames: what ranking by frames must beat).
RANKINGS = ("goal", "medoid")
# diffusers' timestep spacings: with "leading", 5 DDIM steps of 1,000 start at t = 800, short of pure noise;
# "trailing" starts at t = 999 (Lin et al. 2024, "Common diffusion noise schedules and sample steps are flawed").
TIMESTEP_SPACINGS = ("leading", "trailing", "linspace")


def query_seed(seed: int, query_id: str) -> int:
    """The noise seed of one query in sampling run `seed`: each query draws its own noise (one seed for every query
    would give all queries the same initial noise, and a run's mean would rest on that one draw)."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(query_id.encode())]).generate_state(1)[0])


def make_sampler(name: str, training_scheduler: DDPMScheduler, steps: int | None, spacing: str = "leading"):
    """A scheduler for `name` with the training scheduler's betas and the given timestep spacing, set to `steps`
    steps (DDPM: all of them by default)."""
    config = training_scheduler.config
    if spacing not in TIMESTEP_SPACINGS:
        raise InputError(
            f"--timestep-spacing {spacing}", f"unknown spacing; choose one of {', '.join(TIMESTEP_SPACINGS)}"
        )
    if isinstance(training_scheduler, COGVIDEOX_SCHEDULERS):
        # The SNR-shifted schedule of a pretrained CogVideoX exists in diffusers' CogVideoX schedulers only; of those,
        # CogVideoXDDIMScheduler steps as every sampler here does (CogVideoXDPMScheduler's step carries its own state).
        if name != "ddim":
            raise InputError(
                f"--sampler {name}", "a model trained under CogVideoX's noise schedule samples with ddim here"
            )
        scheduler = CogVideoXDDIMScheduler.from_config(config, timestep_spacing=spacing)
    elif name == "ddpm":
        scheduler = DDPMScheduler.from_config(config, timestep_spacing=spacing)
        steps = steps or config.num_train_timesteps
    elif name == "ddim":
        scheduler = DDIMScheduler.from_config(
            config, clip_sample=False, set_alpha_to_one=True, timestep_spacing=spacing
        )
    elif name == "dpm++":
        scheduler = DPMSolverMultistepScheduler.from_config(
            config, algorithm_type="dpmsolver++", solver_order=2, timestep_spacing=spacing
        )
    else:
        raise InputError(f"--sampler {name}", f"unknown sampler; choose one of {', '.join(SAMPLERS)}")
    scheduler.set_timesteps(steps or 10)
    return scheduler


@dataclass
class Denoised:
    rgb: torch.Tensor  # [B, F, C, h, w] clean RGB latents (scaled)
    depth: torch.Tensor | None
    actions: torch.Tensor  # [B, N, 2] clean NWM-normalised actions, as the diffusion leaves them
    visual_tokens: torch.Tensor  # X_v [B, L, D] of a final forward pass on the clean state (t = 0)
    action_tokens: torch.Tensor  # X_a [B, N, D]
    seconds: float  # the reverse process
    token_seconds: float = 0.0  # the forward pass for VGAR's tokens, after it

    def select(self, index: int | slice) -> "Denoised":
        """Sample `index` of the batch alone (a batch of 1), or the samples of a slice."""
        rows = index if isinstance(index, slice) else slice(index, index + 1)
        pick = lambda tensor: None if tensor is None else tensor[rows]
        return Denoised(
            pick(self.rgb),
            pick(self.depth),
            pick(self.actions),
            pick(self.visual_tokens),
            pick(self.action_tokens),
            self.seconds,
            self.token_seconds,
        )


def sample_scores(denoised: Denoised, goal_rgb: torch.Tensor, ranking: str) -> torch.Tensor:
    """One score per sample of a query [K] (lower is better) under `ranking` (RANKINGS); goal_rgb [1, C, h, w]."""
    if ranking == "goal":
        return (denoised.rgb[:, -1] - goal_rgb).pow(2).flatten(1).mean(dim=1)
    if ranking == "medoid":
        from swam_pipeline.model.training import unnormalize

        paths = unnormalize(denoised.actions.clamp(-1.0, 1.0)).cumsum(dim=1)
        return (paths[:, None] - paths[None]).norm(dim=-1).mean(dim=-1).sum(dim=1)
    raise InputError(f"ranking {ranking!r}", f"expected one of {', '.join(RANKINGS)}")


def denoise(
    model: SWAMTransformer,
    scheduler,
    start_rgb: torch.Tensor,
    goal_rgb: torch.Tensor | None,
    start_depth: torch.Tensor | None,
    goal_depth: torch.Tensor | None,
    num_frames: int,
    horizon: int,
    generator: torch.Generator,
    given_actions: torch.Tensor | None = None,
    noise_scale: float = 1.0,
    trace: list | None = None,
    final_tokens: bool = True,
    grad: bool = False,
    precision: str = "fp32",
) -> Denoised:
    """Run the reverse process once from Gaussian noise, conditioned on start and goal latents [B, C, h, w].

    given_actions [B, N, 2] (NWM-normalised): an action-conditioned world model's rollout; the actions are held clean
    and only the frames are denoised (goal_rgb None: no goal in the condition). noise_scale: the initial noise's scale
    (sampling temperature); 1 samples the model's distribution, 0 follows the deterministic samplers' path from its
    centre. trace: a list that receives, at every step, (timestep, the model's estimate of the clean NWM-normalised
    actions [B, N, 2]). final_tokens: run the last forward pass on the clean state for VGAR's tokens (without it they
    are None: one network evaluation fewer). grad: keep the graph (distillation trains through the sampler).
    precision: the network's arithmetic (swam_pipeline.precision; bf16 autocasts each evaluation, the sampler's state
    stays float32).
    """
    with torch.set_grad_enabled(grad):
        began = time.perf_counter()
        batch, channels, height, width = start_rgb.shape
        device = start_rgb.device
        noise = lambda *shape: (torch.randn(shape, generator=generator) * noise_scale).to(device)
        priors = {"rgb": model.frame_prior(start_rgb, goal_rgb, num_frames)}
        goal_rgb = torch.zeros_like(start_rgb) if goal_rgb is None else goal_rgb
        actions = (
            noise(batch, horizon, model.config.action_dim)
            if given_actions is None
            else model.standardize_actions(given_actions.to(device, start_rgb.dtype))
        )
        states = {"rgb": noise(batch, num_frames, channels, height, width), "actions": actions}
        conditions = {"rgb": model.conditions(start_rgb, goal_rgb, num_frames)}
        if model.config.use_depth:
            states["depth"] = noise(batch, num_frames, channels, height, width)
            conditions["depth"] = model.conditions(start_depth, goal_depth, num_frames)
            priors["depth"] = model.frame_prior(start_depth, goal_depth, num_frames)
        schedulers = {name: copy.deepcopy(scheduler) for name in states}
        rotary = model.rotary_embedding(num_frames, height, width, device)

        def forward(timestep):
            t = torch.full((batch,), int(timestep), device=device, dtype=torch.long)
            with compute(precision, device):
                out = model(
                    states["rgb"],
                    conditions["rgb"],
                    states["actions"],
                    t,
                    states.get("depth"),
                    conditions.get("depth"),
                    image_rotary_emb=rotary,
                )
            return out.float() if precision == "bf16" else out

        for timestep in scheduler.timesteps:
            out = forward(timestep)
            predictions = {"rgb": out.rgb, "actions": out.actions, "depth": out.depth}
            if trace is not None:
                from swam_pipeline.model.training import clean_estimate

                t = torch.full((batch,), int(timestep), device=device, dtype=torch.long)
                trace.append(
                    (
                        int(timestep),
                        model.unstandardize_actions(clean_estimate(scheduler, states["actions"], out.actions, t)),
                    )
                )
            for name in states:
                if name == "actions" and given_actions is not None:
                    continue
                states[name] = (
                    schedulers[name].step(predictions[name], timestep, states[name], generator=generator).prev_sample
                )
        sampled = time.perf_counter()
        # The final-layer tokens of the clean state, for VGAR; a world model's rollout (given actions) needs no VGAR.
        final = forward(0) if final_tokens and given_actions is None else None
        actions = model.unstandardize_actions(states["actions"])
        latents = {name: states[name] if priors[name] is None else states[name] + priors[name] for name in priors}
        return Denoised(
            latents["rgb"],
            latents.get("depth"),
            actions,
            None if final is None else final.visual_tokens,
            None if final is None else final.action_tokens,
            sampled - began,
            time.perf_counter() - sampled,
        )
