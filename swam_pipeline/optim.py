"""The one optimizer step every training loop takes: nothing non-finite reaches the weights."""

from __future__ import annotations

import torch

from swam_pipeline.errors import check_finite_step


def take_step(
    optimizer: torch.optim.Optimizer,
    loss: torch.Tensor,
    step: int,
    term: str = "loss",
    parameters=None,
    grad_clip: float | None = None,
) -> float:
    """Backpropagate `loss` and step `optimizer` (clipping the gradient norm of `parameters` at `grad_clip` when
    given), once the loss and the gradient norm are finite (TrainingDiverged otherwise, naming the step and `term`).
    Returns the loss."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    value = float(loss.detach())
    norm = float(torch.nn.utils.clip_grad_norm_(parameters, grad_clip)) if grad_clip is not None else None
    check_finite_step(step, {term: value}, norm)
    optimizer.step()
    return value
