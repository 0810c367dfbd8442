"""LPIPS (AlexNet, v0.1) computed exactly as the `lpips` package computes it, from local weight files.

The `lpips` package needs torchvision for the AlexNet trunk, and the torchvision wheels the registry
holds are CUDA builds that cannot be imported beside the CPU torch; so the network is written out
here (torchvision's AlexNet feature layers, lpips' scaling layer, unit-normalised features, 1x1
linear heads, spatial mean, summed over the 5 layers) and loads the same two files lpips loads:

    <folder>/alexnet-owt-7be5be79.pth   torchvision's ImageNet AlexNet
                                        (https://download.pytorch.org/models/alexnet-owt-7be5be79.pth)
    <folder>/alex.pth                   lpips' linear heads, v0.1
                                        (lpips/weights/v0.1/alex.pth in
                                        https://github.com/richzhang/PerceptualSimilarity)

Both are read with torch.load(weights_only=True): plain tensors only, nothing is unpickled.
"""

from __future__ import annotations

import pathlib

import numpy as np
import torch
from torch import nn

from swam_pipeline.errors import InputError, MissingResourceError

ALEXNET_FILE, LINEAR_FILE = "alexnet-owt-7be5be79.pth", "alex.pth"
CHANNELS = (64, 192, 384, 256, 256)
# torchvision AlexNet `features` indices of the convolutions; lpips taps the ReLU after each.
CONV_INDICES = (0, 3, 6, 8, 10)


def missing_weights_message(folder: pathlib.Path | str | None) -> str:
    where = f"in {folder}" if folder else "in a folder given with --lpips-weights"
    return (
        f"LPIPS needs {ALEXNET_FILE} (https://download.pytorch.org/models/{ALEXNET_FILE}) and {LINEAR_FILE} "
        f"(lpips/weights/v0.1/alex.pth of the lpips package) {where}"
    )


class LPIPS(nn.Module):
    def __init__(self):
        super().__init__()
        self.register_buffer("shift", torch.tensor([-0.030, -0.088, -0.188]).view(1, 3, 1, 1))
        self.register_buffer("scale", torch.tensor([0.458, 0.448, 0.450]).view(1, 3, 1, 1))
        self.slices = nn.ModuleList(
            [
                nn.Sequential(nn.Conv2d(3, 64, 11, 4, 2), nn.ReLU()),
                nn.Sequential(nn.MaxPool2d(3, 2), nn.Conv2d(64, 192, 5, padding=2), nn.ReLU()),
                nn.Sequential(nn.MaxPool2d(3, 2), nn.Conv2d(192, 384, 3, padding=1), nn.ReLU()),
                nn.Sequential(nn.Conv2d(384, 256, 3, padding=1), nn.ReLU()),
                nn.Sequential(nn.Conv2d(256, 256, 3, padding=1), nn.ReLU()),
            ]
        )
        self.linear = nn.ModuleList([nn.Conv2d(c, 1, 1, bias=False) for c in CHANNELS])

    @classmethod
    def from_folder(cls, folder: pathlib.Path | str) -> "LPIPS":
        folder = pathlib.Path(folder)
        paths = [folder / ALEXNET_FILE, folder / LINEAR_FILE]
        if not all(p.is_file() for p in paths):
            raise MissingResourceError(missing_weights_message(folder))
        model = cls()
        try:
            trunk = torch.load(paths[0], map_location="cpu", weights_only=True)
            heads = torch.load(paths[1], map_location="cpu", weights_only=True)
            for conv_slice, index in zip(model.slices, CONV_INDICES):
                conv = conv_slice[-2]
                conv.weight.data.copy_(trunk[f"features.{index}.weight"])
                conv.bias.data.copy_(trunk[f"features.{index}.bias"])
            for layer, linear in enumerate(model.linear):
                linear.weight.data.copy_(heads[f"lin{layer}.model.1.weight"])
        except (KeyError, RuntimeError, OSError, ValueError) as error:
            raise InputError(
                folder, f"not the LPIPS AlexNet weights ({type(error).__name__}: {str(error).splitlines()[0][:160]})"
            ) from None
        return model.eval().requires_grad_(False)

    def forward(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """Images [B, 3, H, W] in [-1, 1] -> the LPIPS distance of each pair [B]."""
        a, b = (first - self.shift) / self.scale, (second - self.shift) / self.scale
        total = first.new_zeros(first.shape[0])
        for conv_slice, linear in zip(self.slices, self.linear):
            a, b = conv_slice(a), conv_slice(b)
            difference = (_unit(a) - _unit(b)) ** 2
            total = total + linear(difference).mean(dim=(1, 2, 3))
        return total

    @torch.no_grad()
    def rgb_distance(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """uint8 frames [B, H, W, 3] -> [B] distances."""
        to_input = lambda x: torch.from_numpy(np.ascontiguousarray(x)).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        return self(to_input(first), to_input(second)).numpy()

    @torch.no_grad()
    def depth_distance(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """Normalised depth maps [B, H, W] in [-1, 1], repeated on 3 channels as the VAE sees them -> [B] distances."""
        to_input = lambda x: (
            torch.from_numpy(np.ascontiguousarray(x, np.float32))[:, None].clamp(-1, 1).expand(-1, 3, -1, -1)
        )
        return self(to_input(first), to_input(second)).numpy()


def _unit(features: torch.Tensor, eps: float = 1e-10) -> torch.Tensor:
    return features / (features.pow(2).sum(dim=1, keepdim=True).sqrt() + eps)


def load_lpips(folder: pathlib.Path | str | None) -> tuple[LPIPS | None, str]:
    """(the metric, a note for the report): the metric is None, and the note says what is missing, without the
    files."""
    if folder is None:
        return None, "unavailable (null): " + missing_weights_message(None) + "; it is never reported as 0"
    model = LPIPS.from_folder(folder)
    return model, f"LPIPS AlexNet v0.1 from {folder}"
