"""Weights and inputs made from names and shapes alone, so that two implementations of one architecture can be run
on the same numbers without a weight file: the parity tests fill the reference code's modules and ours with these and
compare outputs.

    fill_deterministic(model)            # every state-dict entry from its name and shape, eval mode
    images = deterministic_input((2, 3, 96, 96), seed=1)
"""

from __future__ import annotations

import math
import zlib

import torch

_POSITIVE_BUFFERS = ("running_var",)


def deterministic_tensor(name: str, shape: tuple[int, ...], dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """A tensor drawn from a generator seeded by `name`: a weight scaled by its fan-in so that activations stay of
    order one through a deep network, a norm's scale near one, a running variance positive, an integer zero."""
    shape = tuple(int(s) for s in shape)
    if not dtype.is_floating_point:
        return torch.zeros(shape, dtype=dtype)
    generator = torch.Generator().manual_seed(zlib.crc32(name.encode()))
    if name.endswith(_POSITIVE_BUFFERS):
        return (0.5 + torch.rand(shape, generator=generator)).to(dtype)
    if len(shape) <= 1:
        values = 0.1 * torch.randn(shape, generator=generator)
        return (values + 1.0 if name.endswith("weight") else values).to(dtype)
    fan_in = math.prod(shape[1:])
    return (torch.randn(shape, generator=generator) * math.sqrt(2.0 / fan_in)).to(dtype)


def deterministic_state_dict(shapes: dict[str, tuple[tuple[int, ...], torch.dtype]]) -> dict[str, torch.Tensor]:
    """{name: tensor} for {name: (shape, dtype)}, each filled by `deterministic_tensor`."""
    return {name: deterministic_tensor(name, shape, dtype) for name, (shape, dtype) in shapes.items()}


def fill_deterministic(module: torch.nn.Module) -> torch.nn.Module:
    """`module` with every parameter and buffer of its state dict replaced by `deterministic_tensor`; returned in
    eval mode."""
    shapes = {name: (tuple(t.shape), t.dtype) for name, t in module.state_dict().items()}
    module.load_state_dict(deterministic_state_dict(shapes), strict=True)
    return module.eval()


def deterministic_input(shape: tuple[int, ...], seed: int) -> torch.Tensor:
    """Uniform values in [0, 1) of `shape` from a generator seeded by `seed`."""
    return torch.rand(tuple(shape), generator=torch.Generator().manual_seed(seed))


# sd-vae-ft-ema's layout (4 blocks: 1/8 of the frame, 4 latent channels) at a width the parity tests run in seconds.
SMALL_SD_VAE = dict(
    in_channels=3,
    out_channels=3,
    down_block_types=["DownEncoderBlock2D"] * 4,
    up_block_types=["UpDecoderBlock2D"] * 4,
    block_out_channels=[32] * 4,
    layers_per_block=1,
    latent_channels=4,
    sample_size=64,
    scaling_factor=0.18215,
)


def small_sd_vae():
    """A diffusers AutoencoderKL of SMALL_SD_VAE, filled by `fill_deterministic`."""
    from diffusers import AutoencoderKL

    return fill_deterministic(AutoencoderKL(**SMALL_SD_VAE))


def quiet_output(cdit: torch.nn.Module, factor: float = 0.05) -> torch.nn.Module:
    """A filled CDiT whose output layer is scaled by `factor`: the noise it predicts of order one and its variance
    within the learned range, as a trained model's are, so that a sampler's steps stay well-conditioned (filled
    weights predict a noise of order 10 and a variance far outside the range, which the sampler's float32 rounding then
    amplifies)."""
    with torch.no_grad():
        cdit.final_layer.linear.weight.mul_(factor)
        cdit.final_layer.linear.bias.mul_(factor)
    return cdit
