"""The training loop the trained baselines share: seeded batches of segments, AdamW, one-cycle learning rate."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from swam_pipeline.baselines.data import PlanningSet


@dataclass(frozen=True)
class BaselineTrainConfig:
    steps: int = 600
    batch_size: int = 64
    learning_rate: float = 2e-3
    seed: int = 0


def fit(model: torch.nn.Module, data: PlanningSet, config: BaselineTrainConfig, to_input: Callable[[np.ndarray], torch.Tensor],
        batch_loss: Callable[[torch.Tensor, torch.Tensor, np.ndarray, torch.Generator], torch.Tensor],
        on_step: Callable[[int, float], None] | None = None) -> dict:
    """Minimise batch_loss(start, goal, rows, generator) over random batches; returns the final loss and the time taken."""
    if not len(data):
        raise ValueError("no training segments")
    generator = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, config.learning_rate, total_steps=config.steps, pct_start=0.1)
    model.train()
    began, loss_value = time.perf_counter(), float("nan")
    for step in range(config.steps):
        rows = torch.randint(len(data), (config.batch_size,), generator=generator).numpy()
        start, goal = to_input(data.frames[data.start_rows[rows]]), to_input(data.frames[data.goal_rows[rows]])
        loss = batch_loss(start, goal, rows, generator)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        loss_value = float(loss.detach())
        if on_step is not None:
            on_step(step, loss_value)
    model.eval()
    return {"final_loss": loss_value, "seconds": time.perf_counter() - began, "steps": config.steps, "batch_size": config.batch_size}
