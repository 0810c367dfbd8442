"""The arithmetic a model runs in: float32, float32 with TF32 matrix products, or bf16 autocast.

"auto" is bf16 on CUDA (tensor cores; scripts/gpu_check.sh measures its time and its plans' difference from
float32) and float32 elsewhere (these CPUs have no bf16 units). bf16 also turns TF32 on for whatever autocast leaves
in float32. Tensors that come out of a model under autocast are made float32 again by their caller, so that
schedulers and losses stay in float32.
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


@contextlib.contextmanager
def compute(precision: str, device: torch.device | str):
    """The arithmetic of `precision` on `device` for what runs inside: TF32 matrix products and convolutions on CUDA
    for tf32 and bf16 (restored after: they are process-wide), bf16 autocast for bf16."""
    device = torch.device(device)
    autocasting = torch.autocast(device.type, torch.bfloat16) if precision == "bf16" else contextlib.nullcontext()
    if device.type != "cuda":
        with autocasting:
            yield
        return
    matmul, cudnn = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = precision in ("tf32", "bf16")
    try:
        with autocasting:
            yield
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = matmul, cudnn


def make_deterministic() -> None:
    """The deterministic kernels where PyTorch has them (cuDNN without autotuning, cuBLAS with a fixed workspace),
    with a warning naming each op that has none on CUDA (adaptive average pooling's backward, fused attention's):
    process-wide, for bitwise resumption on a GPU at some cost in speed. The CPU kernels used here are deterministic
    already."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # read when cuBLAS starts
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False
