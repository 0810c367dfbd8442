"""The frozen video VAE: diffusers' AutoencoderKLCogVideoX, fitted here or loaded pretrained.

RGB clips and depth clips go through the same VAE, separately (as in the paper): depth is the
normalised inverse depth in [-1, 1] repeated on three channels. Layouts: the VAE works in
(B, C, F, H, W); this module takes and returns frames as (B, F, H, W, C) arrays and latents in
the transformer's (B, F, C, h, w), multiplied by the VAE's scaling factor.

GroupNorm in the CogVideoX VAE normalises over all frames of a clip, so a frame's latent depends on
the clip it was encoded with. Conditioning frames (start, goal) are therefore always encoded
alone, as one-frame clips, exactly as a planner sees them.
"""

from __future__ import annotations

import math
import pathlib
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from diffusers import AutoencoderKLCogVideoX
from diffusers.models.autoencoders.autoencoder_kl_cogvideox import CogVideoXCausalConv3d

from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.optim import take_step
from swam_pipeline.stamps import check_stamped


@dataclass(frozen=True)
class VAEConfig:
    """A VAE to build from scratch and how to fit it."""

    block_out_channels: tuple[int, ...] = (16, 32, 64, 64)
    layers_per_block: int = 1
    latent_channels: int = 16
    norm_num_groups: int = 8
    temporal_compression_ratio: int = 1
    sample_size: tuple[int, int] = (64, 64)
    # Fitting.
    steps: int = 2000
    batch_size: int = 16
    clip_frames: int = 1
    learning_rate: float = 1e-3
    kl_weight: float = 1e-6
    depth_fraction: float = 0.5  # share of each batch that is depth clips
    held_out_frames: int = 256
    seed: int = 0

    def build(self) -> AutoencoderKLCogVideoX:
        levels = len(self.block_out_channels)
        torch.manual_seed(self.seed)
        return AutoencoderKLCogVideoX(
            down_block_types=("CogVideoXDownBlock3D",) * levels,
            up_block_types=("CogVideoXUpBlock3D",) * levels,
            block_out_channels=self.block_out_channels,
            layers_per_block=self.layers_per_block,
            latent_channels=self.latent_channels,
            norm_num_groups=self.norm_num_groups,
            temporal_compression_ratio=self.temporal_compression_ratio,
            sample_height=self.sample_size[0],
            sample_width=self.sample_size[1],
        ).apply(single_frame_fast_path)


def _single_frame_forward(self: CogVideoXCausalConv3d, inputs: torch.Tensor, conv_cache: torch.Tensor | None = None):
    """CogVideoXCausalConv3d.forward for one-frame clips as a 2D convolution: the same result, a third of the work.

    A one-frame clip is padded causally with copies of its own frame, [x, x, x], so the 3D
    convolution equals a 2D one with the kernel summed over time. Every other case (longer clips,
    a cache, replicate padding, a temporal stride) runs diffusers' own forward.
    """
    conv = self.conv
    if inputs.shape[2] != 1 or conv_cache is not None or self.pad_mode == "replicate" or conv.stride[0] != 1:
        return CogVideoXCausalConv3d.forward(self, inputs, conv_cache)
    output = F.conv2d(
        inputs[:, :, 0],
        conv.weight.sum(dim=2),
        conv.bias,
        stride=conv.stride[1:],
        padding=conv.padding[1:],
        dilation=conv.dilation[1:],
    )
    # The cache (the clip's last frames for a next chunk: copies of this one) as a view, not a copy: nothing writes
    # into a layer's input in place, and a copy took an eighth of encoding's time
    cache = inputs.expand(-1, -1, self.time_kernel_size - 1, -1, -1) if self.time_kernel_size > 1 else inputs
    return output[:, :, None], cache


def single_frame_fast_path(module: torch.nn.Module) -> None:
    """Give a CogVideoX VAE's causal convolutions the one-frame fast path (use with `vae.apply`)."""
    if isinstance(module, CogVideoXCausalConv3d):
        module.forward = _single_frame_forward.__get__(module)


VAE_PRESETS: dict[str, VAEConfig] = {
    # 32x32 frames -> 4 x 8 x 8 latents: seconds per step on 2 cores, for tests and smoke runs.
    "micro": VAEConfig(
        block_out_channels=(8, 16, 16),
        latent_channels=4,
        norm_num_groups=4,
        sample_size=(32, 32),
        steps=30,
        batch_size=8,
        held_out_frames=32,
    ),
    # 64x64 frames -> 8 x 16 x 16 latents (4x spatial compression): many small batches beat fewer large ones in equal
    # time (the trials: docs/results.md, "The VAE preset"); 1,600 steps keep the default pipeline within its 45
    # minutes.
    "tiny": VAEConfig(
        block_out_channels=(8, 16, 32),
        latent_channels=8,
        steps=1600,
        batch_size=8,
        learning_rate=6e-3,
        depth_fraction=0.15,
    ),
}


def load_vae(folder: str | pathlib.Path) -> AutoencoderKLCogVideoX:
    """A VAE saved with save_pretrained: a folder with config.json, or a CogVideoX model folder with vae/."""
    folder = pathlib.Path(folder)
    if (folder / "vae" / "config.json").is_file():
        folder = folder / "vae"
    if not (folder / "config.json").is_file():
        raise MissingResourceError(
            f"no VAE at {folder}: expected a diffusers AutoencoderKLCogVideoX folder (config.json + "
            f"diffusion_pytorch_model.safetensors), "
            "e.g. the vae/ folder of THUDM/CogVideoX-2b, or fit one with `swam fit-vae`"
        )
    check_stamped(folder)
    try:
        return AutoencoderKLCogVideoX.from_pretrained(folder).eval().apply(single_frame_fast_path)
    except (OSError, ValueError, RuntimeError) as error:
        raise InputError(folder, f"not a loadable AutoencoderKLCogVideoX ({error})") from None


def temporal_compression(vae: AutoencoderKLCogVideoX) -> int:
    return int(vae.config.temporal_compression_ratio)


def check_frame_count(vae: AutoencoderKLCogVideoX, num_frames: int) -> int:
    """The latent frame count for a clip of `num_frames`; refuses counts the VAE would get wrong.

    With 4x temporal compression the CogVideoX VAE encodes in batches of 8 frames after the first,
    and returns the wrong number of frames for anything but 8k + 1 (measured: 5 frames decode to 8).
    """
    ratio = temporal_compression(vae)
    if ratio == 1:
        return num_frames
    if num_frames < 1 or (num_frames - 1) % 8 != 0:
        raise InputError(
            f"a clip of {num_frames} frames",
            f"a VAE with {ratio}x temporal compression needs 8k + 1 frames (1, 9, 17, 33, 65)",
        )
    return 1 + (num_frames - 1) // ratio


def frames_to_tensor(frames: np.ndarray) -> torch.Tensor:
    """(B, F, H, W, 3) uint8 RGB, or (B, F, H, W) float depth in [-1, 1] -> (B, 3, F, H, W) in [-1, 1]."""
    frames = np.asarray(frames)
    if frames.dtype == np.uint8:
        tensor = torch.from_numpy(frames).float().div_(127.5).sub_(1.0)
    else:
        tensor = torch.from_numpy(np.repeat(frames[..., None], 3, axis=-1).astype(np.float32))
    return tensor.permute(0, 4, 1, 2, 3).contiguous()


def tensor_to_rgb(tensor: torch.Tensor) -> np.ndarray:
    """(B, 3, F, H, W) in [-1, 1] -> (B, F, H, W, 3) uint8."""
    return ((tensor.clamp(-1, 1) + 1.0) * 127.5).round().byte().permute(0, 2, 3, 4, 1).cpu().numpy()


def tensor_to_depth(tensor: torch.Tensor) -> np.ndarray:
    """(B, 3, F, H, W) -> (B, F, H, W) normalised depth, the mean of the three channels."""
    return tensor.clamp(-1, 1).mean(dim=1).cpu().numpy()


@torch.no_grad()
def encode(vae: AutoencoderKLCogVideoX, frames: np.ndarray) -> torch.Tensor:
    """Clips -> scaled latents (B, F', C, h, w), the posterior mean (deterministic)."""
    check_frame_count(vae, np.asarray(frames).shape[1])
    param = next(vae.parameters())
    latents = vae.encode(frames_to_tensor(frames).to(param.device, param.dtype)).latent_dist.mode()
    return (latents * vae.config.scaling_factor).permute(0, 2, 1, 3, 4).float()


@torch.no_grad()
def decode(vae: AutoencoderKLCogVideoX, latents: torch.Tensor) -> torch.Tensor:
    """Scaled latents (B, F', C, h, w) -> (B, 3, F, H, W) in [-1, 1]."""
    param = next(vae.parameters())
    return vae.decode(
        (latents / vae.config.scaling_factor).permute(0, 2, 1, 3, 4).to(param.device, param.dtype)
    ).sample.float()


def psnr(prediction: np.ndarray, target: np.ndarray, data_range: float) -> float:
    """Peak signal-to-noise ratio over the whole arrays, in dB."""
    mse = float(np.mean((np.asarray(prediction, np.float64) - np.asarray(target, np.float64)) ** 2))
    return math.inf if mse == 0 else 10.0 * math.log10(data_range**2 / mse)


@dataclass
class FitReport:
    steps: int
    seconds: float
    rgb_psnr_db: float
    depth_psnr_db: float
    scaling_factor: float
    losses: list[float] = field(default_factory=list)


def fit_vae(
    config: VAEConfig,
    rgb: list[np.ndarray],
    depth: list[np.ndarray],
    held_out_rgb: np.ndarray,
    held_out_depth: np.ndarray,
    on_step: Callable[[int, float], None] | None = None,
) -> tuple[AutoencoderKLCogVideoX, FitReport]:
    """Train the preset's VAE on RGB episodes [T, H, W, 3] uint8 and depth episodes [T, H, W] in [-1, 1].

    Clips of `clip_frames` consecutive frames are drawn from random episodes; a `depth_fraction`
    share of every batch are depth clips. Held-out frames (one-frame clips) give the PSNR.
    """
    vae = config.build().train()
    rng = np.random.default_rng(config.seed)
    optimizer = torch.optim.Adam(vae.parameters(), lr=config.learning_rate)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=config.learning_rate, total_steps=config.steps, pct_start=0.05
    )
    usable = [i for i, episode in enumerate(rgb) if len(episode) >= config.clip_frames]
    if not usable:
        raise InputError("fit-vae", f"no training episode has {config.clip_frames} frames")
    n_depth = int(round(config.batch_size * config.depth_fraction))
    report = FitReport(0, 0.0, math.nan, math.nan, 1.0)
    start = time.perf_counter()
    for step in range(config.steps):
        picks = rng.choice(usable, size=config.batch_size)
        starts = [rng.integers(0, len(rgb[i]) - config.clip_frames + 1) for i in picks]
        rgb_batch = (
            np.stack([rgb[i][s : s + config.clip_frames] for i, s in zip(picks[n_depth:], starts[n_depth:])])
            if n_depth < config.batch_size
            else None
        )
        depth_batch = (
            np.stack([depth[i][s : s + config.clip_frames] for i, s in zip(picks[:n_depth], starts[:n_depth])])
            if n_depth
            else None
        )
        x = torch.cat([frames_to_tensor(b) for b in (rgb_batch, depth_batch) if b is not None])
        posterior = vae.encode(x).latent_dist
        reconstruction = vae.decode(posterior.sample()).sample
        loss = torch.nn.functional.mse_loss(reconstruction, x) + config.kl_weight * posterior.kl().mean()
        take_step(optimizer, loss, step, "reconstruction + kl", vae.parameters(), 1.0)
        schedule.step()
        report.losses.append(loss.item())
        if on_step:
            on_step(step, report.losses[-1])
    report.steps, report.seconds = config.steps, time.perf_counter() - start
    vae.eval()
    report.rgb_psnr_db, report.depth_psnr_db, latent_std = evaluate_vae(vae, held_out_rgb, held_out_depth)
    # As Stable Diffusion and CogVideoX do: scale latents to unit variance for the diffusion model.
    report.scaling_factor = float(1.0 / max(latent_std, 1e-6))
    vae.register_to_config(scaling_factor=report.scaling_factor)
    return vae, report


@torch.no_grad()
def evaluate_vae(
    vae: AutoencoderKLCogVideoX, rgb: np.ndarray, depth: np.ndarray, batch: int = 64
) -> tuple[float, float, float]:
    """(RGB PSNR, depth PSNR, unscaled latent std) over held-out frames, each encoded as a one-frame clip."""
    rgb_out, depth_out, stds = [], [], []
    for i in range(0, len(rgb), batch):
        chunk = rgb[i : i + batch, None]
        latents = vae.encode(frames_to_tensor(chunk)).latent_dist.mode()
        stds.append(latents.flatten())
        rgb_out.append(tensor_to_rgb(vae.decode(latents).sample))
    for i in range(0, len(depth), batch):
        latents = vae.encode(frames_to_tensor(depth[i : i + batch, None])).latent_dist.mode()
        stds.append(latents.flatten())
        depth_out.append(tensor_to_depth(vae.decode(latents).sample))
    rgb_psnr = psnr(np.concatenate(rgb_out)[:, 0], rgb, 255.0)
    depth_psnr = psnr(np.concatenate(depth_out)[:, 0], depth, 2.0)
    return rgb_psnr, depth_psnr, float(torch.cat(stds).std())
