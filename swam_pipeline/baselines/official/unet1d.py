"""diffusion_policy's ConditionalUnet1D (MIT licence) with the module names NoMaD's checkpoint holds.

diffusion_policy is not a package, so its U-Net is written here, layer for layer: 1-D residual blocks with FiLM from
the diffusion step's sinusoidal embedding concatenated with a global condition, downsampled twice and upsampled back.
The up path upsamples at every stage, as the reference does (its `is_last` test never holds on the way up), because
the released weights were trained so; the reference's local-condition branch, unused by NoMaD, is left out.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalPosEmb(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        frequencies = torch.exp(torch.arange(half, device=x.device) * -(math.log(10000) / (half - 1)))
        angles = x[:, None] * frequencies[None, :]
        return torch.cat((angles.sin(), angles.cos()), dim=-1)


class Conv1dBlock(nn.Module):
    """Conv1d, GroupNorm, Mish."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, n_groups: int = 8):
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv1d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.GroupNorm(n_groups, out_channels),
            nn.Mish(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class Downsample1d(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.conv = nn.Conv1d(dim, dim, 3, 2, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


class Upsample1d(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.conv = nn.ConvTranspose1d(dim, dim, 4, 2, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(x)


class ConditionalResidualBlock1D(nn.Module):
    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        cond_dim: int,
        kernel_size: int = 3,
        n_groups: int = 8,
        cond_predict_scale: bool = False,
    ):
        super().__init__()
        self.blocks = nn.ModuleList(
            [
                Conv1dBlock(in_channels, out_channels, kernel_size, n_groups=n_groups),
                Conv1dBlock(out_channels, out_channels, kernel_size, n_groups=n_groups),
            ]
        )
        self.cond_predict_scale = cond_predict_scale
        self.out_channels = out_channels
        cond_channels = out_channels * 2 if cond_predict_scale else out_channels
        # Index 2 is einops' Rearrange('batch t -> batch t 1') in the reference: no weights, the same numbering.
        self.cond_encoder = nn.Sequential(
            nn.Mish(), nn.Linear(cond_dim, cond_channels), nn.Unflatten(1, (cond_channels, 1))
        )
        self.residual_conv = nn.Conv1d(in_channels, out_channels, 1) if in_channels != out_channels else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        out = self.blocks[0](x)
        embed = self.cond_encoder(cond)
        if self.cond_predict_scale:
            embed = embed.reshape(embed.shape[0], 2, self.out_channels, 1)
            out = embed[:, 0, ...] * out + embed[:, 1, ...]
        else:
            out = out + embed
        return self.blocks[1](out) + self.residual_conv(x)


class ConditionalUnet1D(nn.Module):
    def __init__(
        self,
        input_dim: int,
        global_cond_dim: int | None = None,
        diffusion_step_embed_dim: int = 256,
        down_dims: list[int] = (256, 512, 1024),
        kernel_size: int = 3,
        n_groups: int = 8,
        cond_predict_scale: bool = False,
    ):
        super().__init__()
        all_dims = [input_dim, *down_dims]
        start_dim = down_dims[0]
        step_dim = diffusion_step_embed_dim
        self.diffusion_step_encoder = nn.Sequential(
            SinusoidalPosEmb(step_dim), nn.Linear(step_dim, step_dim * 4), nn.Mish(), nn.Linear(step_dim * 4, step_dim)
        )
        cond_dim = step_dim + (global_cond_dim or 0)
        in_out = list(zip(all_dims[:-1], all_dims[1:]))

        def block(a: int, b: int) -> ConditionalResidualBlock1D:
            return ConditionalResidualBlock1D(a, b, cond_dim, kernel_size, n_groups, cond_predict_scale)

        mid_dim = all_dims[-1]
        self.mid_modules = nn.ModuleList([block(mid_dim, mid_dim), block(mid_dim, mid_dim)])
        self.down_modules = nn.ModuleList(
            nn.ModuleList([block(a, b), block(b, b), Downsample1d(b) if index < len(in_out) - 1 else nn.Identity()])
            for index, (a, b) in enumerate(in_out)
        )
        # As in the reference: `is_last` is never true on the way up, so every up stage upsamples.
        self.up_modules = nn.ModuleList(
            nn.ModuleList([block(b * 2, a), block(a, a), Upsample1d(a)]) for a, b in reversed(in_out[1:])
        )
        self.final_conv = nn.Sequential(
            Conv1dBlock(start_dim, start_dim, kernel_size=kernel_size), nn.Conv1d(start_dim, input_dim, 1)
        )

    def forward(
        self, sample: torch.Tensor, timestep: torch.Tensor | int, global_cond: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The predicted noise [B, T, input_dim] of `sample` [B, T, input_dim] at diffusion step `timestep`."""
        x = sample.transpose(1, 2)
        timesteps = timestep if torch.is_tensor(timestep) else torch.tensor([timestep], dtype=torch.long)
        timesteps = (timesteps[None] if timesteps.dim() == 0 else timesteps).to(sample.device).expand(sample.shape[0])
        feature = self.diffusion_step_encoder(timesteps)
        if global_cond is not None:
            feature = torch.cat([feature, global_cond], dim=-1)
        skips = []
        for first, second, downsample in self.down_modules:
            x = second(first(x, feature), feature)
            skips.append(x)
            x = downsample(x)
        for module in self.mid_modules:
            x = module(x, feature)
        for first, second, upsample in self.up_modules:
            x = upsample(second(first(torch.cat((x, skips.pop()), dim=1), feature), feature))
        return self.final_conv(x).transpose(1, 2)
