"""The arithmetic a model runs in: float32, float32 with TF32 matrix products, or bf16 autocast.

"auto" is bf16 on CUDA (5B planning is several times faster in bf16 than in float32) and float32 elsewhere (these CPUs
have no bf16 units). bf16 also turns TF32 on for whatever autocast leaves in float32. Tensors that come out of a
model under autocast are made float32 again by their caller, so that schedulers and losses stay in float32.
"""

from __future__ import annotations

import contextlib
import os

import torch

from swam_pipeline.errors import InputError

PRECISIONS = ("auto", "fp32", "tf32", "bf16")


def resolve_precision(precision: str, device: torch.device | str) -> str:
    """`precision` with "auto" made concrete for `device`; TF32 exists on CUDA only."""
    if precision not in PRECISIONS:
        raise InputError(f"precision {precision!r}", f"expected one of {', '.join(PRECISIONS)}")
    cuda = torch.device(device).type == "cuda"
    if precision == "auto":
        return "bf16" if cuda else "fp32"
    return "fp32" if precision == "tf32" and not cuda else precision


def enable_tf32(precision: str, device: torch.device | str) -> None:
    """TF32 matrix products and convolutions on CUDA for the tf32 and bf16 precisions (process-wide settings)."""
    if torch.device(device).type == "cuda" and precision in ("tf32", "bf16"):
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True


def autocast(precision: str, device: torch.device | str):
    """bf16 autocast on `device` for the bf16 precision, else nothing."""
    if precision == "bf16":
        return torch.autocast(torch.device(device).type, torch.bfloat16)
    return contextlib.nullcontext()


def make_deterministic() -> None:
    """The deterministic kernels where PyTorch has them (cuDNN without autotuning, cuBLAS with a fixed workspace),
    with a warning naming each op that has none on CUDA (adaptive average pooling's backward, fused attention's):
    process-wide, for bitwise resumption on a GPU at some cost in speed. The CPU kernels used here are deterministic
    already."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # read when cuBLAS starts
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False
