"""Planner: start and goal images in, a Plan out (actions, trajectory, predicted RGB-D frames, timings).

    planner = Planner.from_pretrained("runs/synthetic/ckpt")
    plan = planner.plan(start_rgb, goal_rgb, start_depth=..., goal_depth=..., seed=0)

It runs exactly what the denoise and refine stages run, so the same seed gives the same numbers.
"""

from __future__ import annotations

import json
import pathlib
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from diffusers import DDPMScheduler

from swam_pipeline.datasets.actions import deltas_to_waypoints, unnormalize_deltas
from swam_pipeline.depth import to_model_depth
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.model.transformer import SWAMTransformer
from swam_pipeline.sampling import Denoised, denoise, make_sampler
from swam_pipeline.vae import decode, encode, load_vae, tensor_to_depth, tensor_to_rgb, temporal_compression

PLANNER_FILE = "planner.json"
# Chosen by bench/bench_samplers.py on the tiny preset: DDIM with 5 steps planned as well as 10 or 25 (ATE 1.71 vs
# 1.78 and 1.82 on 50 queries) in half the time; DDPM with 100 steps was slightly better (1.67) at 17x the time.
DEFAULT_SAMPLER, DEFAULT_STEPS = "ddim", 5
# The initial noise's scale (sampling temperature; 1 samples the model, as the paper does). Chosen by
# bench/bench_temperature.py on 100 TRAINING segments of the tiny run (the test queries unused): ATE 0.73 at 0 and
# 0.25, 0.76 at 0.5, 0.80 at 0.75, 0.85 at 1; 0.25 ties with 0 and keeps the samples, and the seeds, apart.
DEFAULT_NOISE_SCALE = 0.25


@dataclass
class Plan:
    actions: np.ndarray  # [N, 2] normalised deltas
    deltas_units: np.ndarray  # [N, 2] waypoint units, start frame (x forward, y left)
    waypoints_units: np.ndarray  # [N, 2] cumulative; the origin is not included
    waypoints_m: np.ndarray  # [N, 2] metres
    rgb: np.ndarray | None  # [F, H, W, 3] uint8 predicted frames after the start
    depth: np.ndarray | None  # [F, H, W] predicted normalised inverse depth
    seed: int
    timings: dict[str, float] = field(default_factory=dict)  # seconds: encode, denoise, vgar, decode, total


def actions_to_plan_arrays(actions: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised deltas -> (deltas, waypoints in waypoint units, waypoints in metres)."""
    deltas = unnormalize_deltas(np.asarray(actions, np.float64))
    waypoints = deltas_to_waypoints(deltas)
    return deltas, waypoints, waypoints * spacing


class Planner:
    def __init__(self, model: SWAMTransformer, vae, training_scheduler: DDPMScheduler, spacing: float, sampler: str = DEFAULT_SAMPLER,
                 steps: int | None = DEFAULT_STEPS, device: str = "cpu", noise_scale: float = DEFAULT_NOISE_SCALE):
        if model.config.latent_channels != vae.config.latent_channels:
            raise InputError("checkpoint", f"the model expects {model.config.latent_channels}-channel latents but the VAE makes {vae.config.latent_channels}-channel ones")
        self.model, self.vae = model.to(device).eval(), vae.to(device).eval()
        self.training_scheduler, self.spacing = training_scheduler, spacing
        self.sampler, self.steps, self.device, self.noise_scale = sampler, steps, device, noise_scale
        self.image_size = (int(vae.config.sample_height), int(vae.config.sample_width))
        self.latent_frames = 8 // temporal_compression(vae)
        make_sampler(sampler, training_scheduler, steps)  # refuse an unknown sampler now

    @property
    def num_steps(self) -> int:
        return len(make_sampler(self.sampler, self.training_scheduler, self.steps).timesteps)

    @classmethod
    def from_pretrained(cls, checkpoint: str | pathlib.Path, vae: str | pathlib.Path | None = None, **kwargs) -> "Planner":
        """A planner from a `swam train` checkpoint folder; its planner.json names the VAE unless `vae` is given."""
        checkpoint = pathlib.Path(checkpoint)
        info_path = checkpoint / PLANNER_FILE
        if not (checkpoint / "model" / "config.json").is_file() or not info_path.is_file():
            raise MissingResourceError(f"no SWAM checkpoint at {checkpoint}: expected model/, scheduler/ and {PLANNER_FILE} as `swam train` writes them")
        try:
            info = json.loads(info_path.read_text())
            model = SWAMTransformer.from_pretrained(checkpoint / "model")
            scheduler = DDPMScheduler.from_pretrained(checkpoint / "scheduler")
        except (OSError, ValueError, RuntimeError, KeyError) as error:
            raise InputError(checkpoint, f"corrupt or incomplete checkpoint ({type(error).__name__}: {str(error).splitlines()[0][:200]})") from None
        return cls(model, load_vae(vae or info["vae"]), scheduler, float(info["metric_waypoint_spacing"]), **kwargs)

    def encode_observation(self, rgb: np.ndarray, depth: np.ndarray | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One RGB frame [H, W, 3] uint8 (and its normalised inverse depth [H, W]) -> latents [1, C, h, w], each encoded alone."""
        rgb_latent = encode(self.vae, fit_to_size(np.asarray(rgb)[None], self.image_size)[None])[:, 0]
        depth_latent = None
        if depth is not None:
            depth_latent = encode(self.vae, fit_to_size(np.asarray(depth, np.float32)[None], self.image_size)[None])[:, 0]
        return rgb_latent.to(self.device), None if depth_latent is None else depth_latent.to(self.device)

    def denoise_latents(self, start_rgb, goal_rgb, start_depth, goal_depth, seed: int) -> Denoised:
        if self.model.config.use_depth and (start_depth is None or goal_depth is None):
            raise InputError("plan", "this model was trained with depth: give start_depth and goal_depth (normalised inverse depth, "
                                     "Planner.depth_from_metric for metric maps, or a depth backend's estimate)")
        scheduler = make_sampler(self.sampler, self.training_scheduler, self.steps)
        generator = torch.Generator().manual_seed(int(seed))
        return denoise(self.model, scheduler, start_rgb, goal_rgb, start_depth, goal_depth, self.latent_frames, 8, generator, noise_scale=self.noise_scale)

    @torch.no_grad()
    def refine(self, denoised_actions: torch.Tensor, action_tokens: torch.Tensor, visual_tokens: torch.Tensor) -> np.ndarray:
        """VGAR and its action head on the final-layer tokens; without VGAR, the diffusion's own actions."""
        if self.model.vgar is None:
            return denoised_actions[0].cpu().numpy()
        return self.model.unstandardize_actions(self.model.refine_actions(action_tokens, visual_tokens))[0].cpu().numpy()

    @torch.no_grad()
    def decode_frames(self, rgb_latents: torch.Tensor, depth_latents: torch.Tensor | None, start_rgb: torch.Tensor, start_depth: torch.Tensor | None):
        """Predicted latents [1, F, C, h, w] -> frames after the start: RGB [8, H, W, 3] uint8 and depth [8, H, W]."""
        def frames(latents, start):
            if temporal_compression(self.vae) == 1:
                return decode(self.vae, latents[0][:, None])  # every latent frame alone, as it was encoded
            return decode(self.vae, torch.cat([start[:, None], latents], dim=1))[:, :, 1:]  # causal VAE: the start opens the clip
        rgb = tensor_to_rgb(frames(rgb_latents, start_rgb)).reshape(-1, *self.image_size, 3)
        depth = None if depth_latents is None else tensor_to_depth(frames(depth_latents, start_depth)).reshape(-1, *self.image_size)
        return rgb, depth

    def plan(self, start_rgb: np.ndarray, goal_rgb: np.ndarray, start_depth: np.ndarray | None = None, goal_depth: np.ndarray | None = None,
             seed: int = 0, decode_frames: bool = True) -> Plan:
        began = time.perf_counter()
        start_rgb_latent, start_depth_latent = self.encode_observation(start_rgb, start_depth)
        goal_rgb_latent, goal_depth_latent = self.encode_observation(goal_rgb, goal_depth)
        encoded = time.perf_counter()
        denoised = self.denoise_latents(start_rgb_latent, goal_rgb_latent, start_depth_latent, goal_depth_latent, seed)
        refined_at = time.perf_counter()
        actions = self.refine(denoised.actions, denoised.action_tokens, denoised.visual_tokens)
        refined = time.perf_counter()
        rgb = depth = None
        if decode_frames:
            rgb, depth = self.decode_frames(denoised.rgb, denoised.depth, start_rgb_latent, start_depth_latent)
        done = time.perf_counter()
        deltas, waypoints, metres = actions_to_plan_arrays(actions, self.spacing)
        timings = {"encode": encoded - began, "denoise": refined_at - encoded, "vgar": refined - refined_at, "decode": done - refined, "total": done - began}
        return Plan(actions, deltas, waypoints, metres, rgb, depth, int(seed), timings)

    @staticmethod
    def depth_from_metric(depth: np.ndarray) -> np.ndarray:
        """Metric depth [H, W] (inf: no return) -> the normalised inverse depth the model sees."""
        return to_model_depth(np.asarray(depth, np.float32)[None], "metric_depth")[0]
