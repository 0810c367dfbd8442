"""Planner: start and goal images in, a Plan out (actions, trajectory, predicted RGB-D frames, timings).

    planner = Planner.from_pretrained("runs/synthetic/ckpt")
    plan = planner.plan(start_rgb, goal_rgb, seed=0)

A checkpoint trained on estimated depth (`swam depth --backend learned`, Depth Anything) names its
depth estimator in planner.json, and the planner estimates the start and goal depth from the RGB
images with it; a model trained on a dataset's own depth (the oracle) needs the depth given.
It runs exactly what the denoise and refine stages run, so the same seed gives the same numbers;
plan.timings holds what a robot pays, in parts (depth, encode, denoise, vgar; decode apart).
"""

from __future__ import annotations

import json
import pathlib
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from diffusers import DDPMScheduler

from swam_pipeline.datasets.actions import HORIZON, HORIZONS, deltas_to_waypoints, unnormalize_deltas
from swam_pipeline.depth import DepthBackend, load_backend, to_model_depth
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.model.schedules import load_scheduler
from swam_pipeline.model.training import CONFIG_FILE as TRAIN_CONFIG_FILE
from swam_pipeline.model.transformer import SWAMTransformer
from swam_pipeline.precision import compute, resolve_precision
from swam_pipeline.sampling import (
    RANKINGS,
    SAMPLERS,
    TIMESTEP_SPACINGS,
    Denoised,
    denoise,
    make_sampler,
    sample_scores,
)
from swam_pipeline.vae import decode, encode, load_vae, tensor_to_depth, tensor_to_rgb, temporal_compression
from swam_pipeline.stamps import check_stamped

PLANNER_FILE = "planner.json"
# Sampler, steps, timestep spacing and temperature (the initial noise's scale; 1 samples the model, as the paper does),
# each chosen on the val queries by bench/bench_samplers.py and bench/bench_temperature.py (README, "Planning").
DEFAULT_SAMPLER, DEFAULT_STEPS, DEFAULT_TIMESTEP_SPACING = "ddim", 5, "trailing"
DEFAULT_NOISE_SCALE = 0.25
# Samples drawn per query, and how the plan is picked among them (sampling.RANKINGS); one sample needs no ranking.
DEFAULT_SAMPLES, DEFAULT_RANKING = 1, "goal"
# Where a plan's actions come from: the diffusion's own denoised actions, or VGAR's refinement of the final-layer
# tokens (the paper's). Each checkpoint's is chosen on its val queries after training (planner.json's "sampling":
# evaluation.choose_action_source); the diffusion's where none was chosen (no VGAR, no val queries).
ACTION_SOURCES = ("diffusion", "vgar")
DEFAULT_ACTION_SOURCE = "diffusion"
SAMPLING_KEYS = ("sampler", "steps", "timestep_spacing", "noise_scale", "samples", "ranking", "action_source")
# The part of a stored sample's time spent on the forward pass for VGAR's tokens: a plan pays it only with VGAR's
# actions.
VGAR_TOKENS = "vgar_tokens"


# The ranges planner.json's numbers must lie in (beyond them a setting is a typo or an attack, not a choice).
MAX_SAMPLING_STEPS, MAX_SAMPLES, MAX_NOISE_SCALE, MAX_SPACING_M = 1000, 256, 10.0, 100.0


def check_spacing(value, where: str) -> float:
    """A waypoint spacing (metres per unit): a finite number in (0, MAX_SPACING_M], else InputError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value <= MAX_SPACING_M:
        raise InputError(where, f"expected metres per waypoint unit in (0, {MAX_SPACING_M:g}], not {value!r}")
    return float(value)


def check_sampling(sampling, where: str) -> dict:
    """A "sampling" document (planner.json's, or the options given): each key known, each value of its type and in
    its range, else InputError naming `where` and the key."""
    if not isinstance(sampling, dict):
        raise InputError(where, f"expected an object of sampling settings, not {type(sampling).__name__}")
    choices = {
        "sampler": SAMPLERS,
        "timestep_spacing": TIMESTEP_SPACINGS,
        "ranking": RANKINGS,
        "action_source": ACTION_SOURCES,
    }
    counts = {"steps": MAX_SAMPLING_STEPS, "samples": MAX_SAMPLES}
    for key, value in sampling.items():
        if key in choices and value not in choices[key]:
            raise InputError(f"{where} {key}", f"expected one of {', '.join(choices[key])}, not {value!r}")
        if key in counts and value is not None:
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= counts[key]:
                raise InputError(f"{where} {key}", f"expected an integer from 1 to {counts[key]}, not {value!r}")
        if key == "noise_scale" and (
            isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= MAX_NOISE_SCALE
        ):
            raise InputError(f"{where} {key}", f"expected a number from 0 to {MAX_NOISE_SCALE:g}, not {value!r}")
    return sampling


def read_planner_info(checkpoint: str | pathlib.Path, missing_ok: bool = False) -> dict:
    """A checkpoint's planner.json, validated where it is read (every number finite and in range, each setting
    known): InputError naming the file and the field; {} for a missing file when `missing_ok`."""
    path = pathlib.Path(checkpoint) / PLANNER_FILE
    try:
        info = json.loads(path.read_text())
    except FileNotFoundError:
        if missing_ok:
            return {}
        raise InputError(path, "missing") from None
    except (OSError, ValueError) as error:
        raise InputError(path, f"unreadable ({type(error).__name__})") from None
    if not isinstance(info, dict):
        raise InputError(path, "expected a JSON object")
    if "metric_waypoint_spacing" in info:
        check_spacing(info["metric_waypoint_spacing"], f"{path} metric_waypoint_spacing")
    spacings = info.get("metric_waypoint_spacings")
    if spacings is not None:
        if not isinstance(spacings, list) or not spacings:
            raise InputError(f"{path} metric_waypoint_spacings", "expected a list of spacings")
        for value in spacings:
            check_spacing(value, f"{path} metric_waypoint_spacings")
    check_sampling(info.get("sampling") or {}, f"{path} sampling")
    return info


def sampling_defaults(checkpoint: str | pathlib.Path) -> dict:
    """The sampler a checkpoint plans with unless told otherwise: its planner.json's "sampling" (a distilled
    student's steps, the action source chosen on val), else the planner's defaults."""
    return _sampling_of(read_planner_info(checkpoint, missing_ok=True))


def trained_spacings(checkpoint: str | pathlib.Path) -> list[float]:
    """The waypoint spacings (metres per unit) a checkpoint was trained on: several for a mix of datasets."""
    info = read_planner_info(checkpoint, missing_ok=True)
    if not info:
        return []
    return [float(s) for s in info.get("metric_waypoint_spacings") or [info.get("metric_waypoint_spacing", 0.0)]]


def _sampling_of(info) -> dict:
    """planner.json's "sampling" over the planner's defaults."""
    defaults = dict(
        zip(
            SAMPLING_KEYS,
            (
                DEFAULT_SAMPLER,
                DEFAULT_STEPS,
                DEFAULT_TIMESTEP_SPACING,
                DEFAULT_NOISE_SCALE,
                DEFAULT_SAMPLES,
                DEFAULT_RANKING,
                DEFAULT_ACTION_SOURCE,
            ),
        )
    )
    own = (info.get("sampling") if isinstance(info, dict) else None) or {}
    return {**defaults, **{key: value for key, value in own.items() if key in defaults}}


@dataclass
class Plan:
    actions: np.ndarray  # [N, 2] normalised deltas
    deltas_units: np.ndarray  # [N, 2] waypoint units, start frame (x forward, y left)
    waypoints_units: np.ndarray  # [N, 2] cumulative; the origin is not included
    waypoints_m: np.ndarray  # [N, 2] metres
    rgb: np.ndarray | None  # [F, H, W, 3] uint8 predicted frames after the start
    depth: np.ndarray | None  # [F, H, W] predicted normalised inverse depth
    seed: int
    # seconds: depth (estimating the start and goal depth), encode, denoise, vgar; total (their sum: what a robot
    # pays); decode (the predicted frames, apart)
    timings: dict[str, float] = field(default_factory=dict)
    denoised: Denoised | None = None  # the reverse process's output: latents, tokens


@dataclass
class Conditions:
    """Start and goal latents [1, C, h, w] (depth ones None for a model without depth)."""

    start_rgb: torch.Tensor
    goal_rgb: torch.Tensor
    start_depth: torch.Tensor | None
    goal_depth: torch.Tensor | None


def actions_to_plan_arrays(actions: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised deltas -> (deltas, waypoints in waypoint units, waypoints in metres)."""
    deltas = unnormalize_deltas(np.asarray(actions, np.float64))
    waypoints = deltas_to_waypoints(deltas)
    return deltas, waypoints, waypoints * spacing


def check_horizon(model: SWAMTransformer, horizon: int) -> None:
    """Refuse a plan horizon the model cannot produce: the protocol's 8 steps always; 16, 32 or 64 (the paper's long
    rollouts) only from a model with rotary positions interpolated in time (`swam train --variable-length`, which
    trains on the segment lengths of `swam latents --segment-lengths 9,17,33,65`)."""
    if horizon not in HORIZONS:
        raise InputError(f"horizon {horizon}", f"expected one of {', '.join(map(str, HORIZONS))} steps")
    if horizon == HORIZON:
        return
    config = model.config
    if not config.use_rotary_positional_embeddings:
        raise InputError(
            f"horizon {horizon}",
            "this model has sincos positional embeddings (as CogVideoX-2b), fixed per frame index and never "
            "interpolated: frames past the 8 it was trained on would sit at positions it never saw; plan 8 steps, or "
            "train a rotary model with --variable-length",
        )
    if not config.rope_base_frames:
        raise InputError(
            f"horizon {horizon}",
            "this model was trained on 8-step segments only: train it with --variable-length on a cache of several "
            "segment lengths (swam latents --segment-lengths 9,17,33,65), whose rotary positions are interpolated to "
            "the longer rollouts",
        )
    if config.longest_horizon and horizon > config.longest_horizon:
        raise InputError(
            f"horizon {horizon}",
            f"this model was trained on segments of up to {config.longest_horizon} steps: plan at most that far, or "
            f"cache and train on longer segments (swam latents --segment-lengths ...,{horizon + 1})",
        )


class Planner:
    r"""
    Plans from two RGB frames with a trained SWAM model: depth estimated, start and goal encoded, one reverse pass over
    frames and actions, the plan's actions taken from the diffusion (or VGAR), the predicted frames decoded if asked.

    Parameters:
        model (`SWAMTransformer`): the trained model (`Planner.from_pretrained` loads a `swam train` checkpoint).
        vae (`AutoencoderKLCogVideoX`): the VAE whose latents the model was trained on.
        training_scheduler (`DDPMScheduler` or a CogVideoX scheduler): the model's training schedule; the sampler
            takes its noise levels and target.
        spacing (`float`): metres per waypoint unit of the training data (the plan's metric scale).
        sampler (`str`, defaults to `"ddim"`): `"ddim"`, `"dpm++"` or `"ddpm"`.
        steps (`int`, defaults to 5): sampling steps (DDPM: None for all of them).
        device (`str`, defaults to `"cpu"`): where the model runs.
        noise_scale (`float`, defaults to 0.25): scale of the initial noise (the sampling temperature, chosen on val).
        timestep_spacing (`str`, defaults to `"trailing"`): diffusers' timestep spacing, `"leading"`, `"trailing"` or
            `"linspace"`.
        depth_backend (`DepthBackend`, *optional*): estimates start and goal depth from RGB; without one, a model
            that uses depth must be given it.
        action_source (`str`, defaults to `"diffusion"`): the plan's actions: the diffusion's own, or `"vgar"`'s
            (`from_pretrained`: the checkpoint's, chosen on val after training).
        samples (`int`, defaults to 1): samples drawn per plan, in one batch; the plan is the best under `ranking`.
        ranking (`str`, defaults to `"goal"`): `"goal"` (the predicted last frame nearest the goal's latent) or
            `"medoid"` (the path nearest the other samples' paths).
        horizon (`int`, defaults to 8): actions per plan, and frames predicted (the goal `horizon` steps ahead): 8, 16,
            32 or 64, more than 8 only from a model trained on several segment lengths (`check_horizon`).
    """

    def __init__(
        self,
        model: SWAMTransformer,
        vae,
        training_scheduler: DDPMScheduler,
        spacing: float,
        sampler: str = DEFAULT_SAMPLER,
        steps: int | None = DEFAULT_STEPS,
        device: str = "cpu",
        noise_scale: float = DEFAULT_NOISE_SCALE,
        timestep_spacing: str = DEFAULT_TIMESTEP_SPACING,
        depth_backend: DepthBackend | None = None,
        action_source: str = DEFAULT_ACTION_SOURCE,
        samples: int = DEFAULT_SAMPLES,
        ranking: str = DEFAULT_RANKING,
        horizon: int = HORIZON,
        precision: str = "auto",
    ):
        if model.config.latent_channels != vae.config.latent_channels:
            raise InputError(
                "checkpoint",
                f"the model expects {model.config.latent_channels}-channel latents but the VAE makes "
                f"{vae.config.latent_channels}-channel ones",
            )
        self.model, self.vae = model.to(device).eval(), vae.to(device).eval()
        self.training_scheduler, self.spacing = training_scheduler, spacing
        self.sampler, self.steps, self.device, self.noise_scale, self.timestep_spacing = (
            sampler,
            steps,
            device,
            noise_scale,
            timestep_spacing,
        )
        if action_source not in ACTION_SOURCES:
            raise InputError(f"action source {action_source!r}", f"expected one of {', '.join(ACTION_SOURCES)}")
        self.action_source = action_source
        if int(samples) < 1:
            raise InputError(f"samples {samples}", "expected at least 1")
        if ranking not in RANKINGS:
            raise InputError(f"ranking {ranking!r}", f"expected one of {', '.join(RANKINGS)}")
        self.samples, self.ranking = int(samples), ranking
        # the denoiser's arithmetic (swam_pipeline.precision): bf16 autocast on CUDA unless told, float32 elsewhere
        self.precision = resolve_precision(precision, device)
        # Estimates start and goal depth from RGB; None, or a backend that reads shipped depth: depth must be given.
        self.depth_backend = (
            depth_backend if depth_backend is not None and not depth_backend.uses_shipped_depth else None
        )
        self.image_size = (int(vae.config.sample_height), int(vae.config.sample_width))
        check_horizon(model, horizon)
        self.horizon = int(horizon)
        self.latent_frames = self.horizon // temporal_compression(vae)
        if model.learned_position_frames not in (None, self.latent_frames):
            raise InputError(
                "checkpoint",
                f"the model's learned positional embeddings cover {model.learned_position_frames} latent frames; a "
                f"{self.horizon}-step plan has {self.latent_frames}",
            )
        self.make_sampler()  # refuse an unknown sampler or spacing now

    def make_sampler(self):
        return make_sampler(self.sampler, self.training_scheduler, self.steps, self.timestep_spacing)

    @property
    def num_steps(self) -> int:
        return len(self.make_sampler().timesteps)

    @classmethod
    def from_pretrained(
        cls,
        checkpoint: str | pathlib.Path,
        vae: str | pathlib.Path | None = None,
        world_model: bool = False,
        spacing: float | None = None,
        **kwargs,
    ) -> "Planner":
        """A planner from a `swam train` checkpoint folder; its planner.json names the VAE (unless `vae` is given)
        and the depth estimator the model was trained with (unless `depth_backend` is given). `world_model`: the
        checkpoint must be the action-conditioned world model of `swam train --world-model` (otherwise it must be a
        SWAM planner's). `spacing`: metres per waypoint unit of the robot planned for (default: the training data's;
        a model trained on a mix of datasets records each one's in planner.json's "metric_waypoint_spacings", and
        plans in metres only for the robot whose spacing is given)."""
        checkpoint = pathlib.Path(checkpoint)
        info_path = checkpoint / PLANNER_FILE
        if not (checkpoint / "model" / "config.json").is_file() or not info_path.is_file():
            raise MissingResourceError(
                f"no SWAM checkpoint at {checkpoint}: expected model/, scheduler/ and {PLANNER_FILE} as `swam train` "
                f"writes them"
            )
        check_stamped(checkpoint)
        try:
            trained_as_world_model = (
                bool(json.loads((checkpoint / TRAIN_CONFIG_FILE).read_text()).get("world_model", False))
                if (checkpoint / TRAIN_CONFIG_FILE).is_file()
                else False
            )
            if trained_as_world_model != world_model:
                raise InputError(
                    checkpoint,
                    "a world model's checkpoint (`swam train --world-model`), not a SWAM planner's"
                    if trained_as_world_model
                    else "a SWAM planner's checkpoint, not a world model's (`swam train --world-model`)",
                )
            info = read_planner_info(checkpoint)
            model = SWAMTransformer.from_pretrained(checkpoint / "model")
            scheduler = load_scheduler(checkpoint / "scheduler")
        except (OSError, ValueError, RuntimeError, KeyError) as error:
            raise InputError(
                checkpoint,
                f"corrupt or incomplete checkpoint ({type(error).__name__}: {str(error).splitlines()[0][:200]})",
            ) from None
        if "depth_backend" not in kwargs and info.get("depth_backend") not in (None, "dataset"):
            kwargs["depth_backend"] = load_backend(
                info["depth_backend"], info.get("depth_weights"), kwargs.get("device", "cpu")
            )
        kwargs = {**_sampling_of(info), **kwargs}  # planner.json, read once above
        spacing = float(info["metric_waypoint_spacing"]) if spacing is None else check_spacing(spacing, "spacing")
        return cls(model, load_vae(vae or info["vae"]), scheduler, spacing, **kwargs)

    def estimate_depth(self, *rgb: np.ndarray) -> list[np.ndarray]:
        """The normalised inverse depth of each RGB frame [H, W, 3], from the planner's depth estimator, in one
        batch."""
        if self.depth_backend is None:
            raise InputError(
                "plan",
                "this model was trained with depth and its checkpoint names no depth estimator (trained on a "
                "dataset's own "
                "depth): give start_depth and goal_depth (normalised inverse depth, Planner.depth_from_metric for "
                "metric maps)",
            )
        if len({frame.shape for frame in rgb}) == 1:
            return list(self.depth_backend.estimate(np.stack(rgb)))
        return [self.depth_backend.estimate(frame[None])[0] for frame in rgb]

    def encode_observations(
        self, rgb: list[np.ndarray], depth: list[np.ndarray] | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """RGB frames [H, W, 3] uint8 (and their normalised inverse depth [H, W]) -> latents [N, C, h, w], encoded in
        one batch (one VAE pass for start and goal)."""

        def latents(frames: list[np.ndarray]) -> torch.Tensor:
            resized = np.concatenate([fit_to_size(np.asarray(frame)[None], self.image_size) for frame in frames])
            return encode(self.vae, resized[:, None])[:, 0].to(self.device)

        depths = None if depth is None else latents([np.asarray(d, np.float32) for d in depth])
        return latents(rgb), depths

    def encode_observation(
        self, rgb: np.ndarray, depth: np.ndarray | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One RGB frame [H, W, 3] uint8 (and its normalised inverse depth [H, W]) -> latents [1, C, h, w]."""
        return self.encode_observations([rgb], None if depth is None else [depth])

    @property
    def uses_vgar(self) -> bool:
        """Whether plans take VGAR's actions, which read the final-layer tokens of one more forward pass."""
        return self.model.vgar is not None and self.action_source == "vgar"

    def denoise_latents(
        self, start_rgb, goal_rgb, start_depth, goal_depth, seed: int, final_tokens: bool = True
    ) -> Denoised:
        if self.model.config.use_depth and (start_depth is None or goal_depth is None):
            raise InputError(
                "plan",
                "this model was trained with depth: give start_depth and goal_depth (normalised inverse depth, "
                "Planner.depth_from_metric for metric maps, or a depth backend's estimate)",
            )
        scheduler = self.make_sampler()
        generator = torch.Generator().manual_seed(int(seed))
        conditions = [start_rgb, goal_rgb, start_depth, goal_depth]
        if self.samples > 1:
            conditions = [None if c is None else c.expand(self.samples, *c.shape[1:]) for c in conditions]
        denoised = denoise(
            self.model,
            scheduler,
            *conditions,
            self.latent_frames,
            self.horizon,
            generator,
            noise_scale=self.noise_scale,
            final_tokens=final_tokens,
            precision=self.precision,
        )
        if self.samples == 1:
            return denoised
        began = time.perf_counter()
        best = int(sample_scores(denoised, goal_rgb, self.ranking).argmin())
        chosen = denoised.select(best)
        chosen.seconds += time.perf_counter() - began
        return chosen

    @torch.no_grad()
    def refine(
        self,
        denoised_actions: torch.Tensor,
        action_tokens: torch.Tensor,
        visual_tokens: torch.Tensor,
        source: str | None = None,
    ) -> np.ndarray:
        """The plan's actions from `source` (default: the planner's action_source): VGAR and its action head on the
        final-layer tokens, or (also for a model without VGAR) the diffusion's own actions."""
        if self.model.vgar is None or (source or self.action_source) == "diffusion":
            return (
                denoised_actions[0].clamp(-1.0, 1.0).cpu().numpy()
            )  # the normalised actions' range, as NoMaD clips its samples
        with compute(self.precision, action_tokens.device):
            refined = self.model.refine_actions(action_tokens, visual_tokens).float()
        return self.model.unstandardize_actions(refined)[0].cpu().numpy()

    @torch.no_grad()
    def decode_frames(
        self,
        rgb_latents: torch.Tensor,
        depth_latents: torch.Tensor | None,
        start_rgb: torch.Tensor,
        start_depth: torch.Tensor | None,
    ):
        """Predicted latents [1, F, C, h, w] -> frames after the start: RGB [horizon, H, W, 3] uint8 and depth
        [horizon, H, W]."""

        def frames(latents, start):
            if temporal_compression(self.vae) == 1:
                return decode(self.vae, latents[0][:, None])  # every latent frame alone, as it was encoded
            return decode(self.vae, torch.cat([start[:, None], latents], dim=1))[
                :, :, 1:
            ]  # causal VAE: the start opens the clip

        rgb = tensor_to_rgb(frames(rgb_latents, start_rgb)).reshape(-1, *self.image_size, 3)
        depth = (
            None
            if depth_latents is None
            else tensor_to_depth(frames(depth_latents, start_depth)).reshape(-1, *self.image_size)
        )
        return rgb, depth

    def conditions(
        self,
        start_rgb: np.ndarray,
        goal_rgb: np.ndarray,
        start_depth: np.ndarray | None = None,
        goal_depth: np.ndarray | None = None,
    ) -> tuple[Conditions, dict[str, float]]:
        """The model's conditions from two RGB frames [H, W, 3] uint8, the depth (normalised inverse, [H, W]) estimated
        when not given and the model uses it; and the seconds spent on depth and on encoding."""
        began = time.perf_counter()
        if self.model.config.use_depth and (start_depth is None or goal_depth is None):
            start_depth, goal_depth = self.estimate_depth(np.asarray(start_rgb), np.asarray(goal_rgb))
        if not self.model.config.use_depth:
            start_depth = goal_depth = None
        estimated = time.perf_counter()
        rgb, depth = self.encode_observations(
            [start_rgb, goal_rgb], None if start_depth is None else [start_depth, goal_depth]
        )
        start_depth_latent, goal_depth_latent = (None, None) if depth is None else (depth[:1], depth[1:])
        return Conditions(rgb[:1], rgb[1:], start_depth_latent, goal_depth_latent), {
            "depth": estimated - began,
            "encode": time.perf_counter() - estimated,
        }

    def plan(
        self,
        start_rgb: np.ndarray,
        goal_rgb: np.ndarray,
        start_depth: np.ndarray | None = None,
        goal_depth: np.ndarray | None = None,
        seed: int = 0,
        decode_frames: bool = True,
    ) -> Plan:
        """Plan from two RGB frames [H, W, 3] uint8; depth (normalised inverse, [H, W]) is estimated when not given
        and the model uses it."""
        conditions, timings = self.conditions(start_rgb, goal_rgb, start_depth, goal_depth)
        encoded = time.perf_counter()
        denoised = self.denoise_latents(
            conditions.start_rgb,
            conditions.goal_rgb,
            conditions.start_depth,
            conditions.goal_depth,
            seed,
            final_tokens=self.uses_vgar,
        )
        refined_at = time.perf_counter()
        actions = self.refine(denoised.actions, denoised.action_tokens, denoised.visual_tokens)
        refined = time.perf_counter()
        rgb = depth = None
        if decode_frames:
            rgb, depth = self.decode_frames(denoised.rgb, denoised.depth, conditions.start_rgb, conditions.start_depth)
        timings |= {"denoise": refined_at - encoded, "vgar": refined - refined_at}
        timings |= {"total": sum(timings.values()), "decode": time.perf_counter() - refined}
        deltas, waypoints, metres = actions_to_plan_arrays(actions, self.spacing)
        return Plan(actions, deltas, waypoints, metres, rgb, depth, int(seed), timings, denoised)

    @staticmethod
    def depth_from_metric(depth: np.ndarray) -> np.ndarray:
        """Metric depth [H, W] (inf: no return) -> the normalised inverse depth the model sees."""
        return to_model_depth(np.asarray(depth, np.float32)[None], "metric_depth")[0]
