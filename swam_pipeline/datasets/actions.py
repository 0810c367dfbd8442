"""The NWM / NoMaD action convention: local frames, waypoint units, normalised deltas."""

from __future__ import annotations

import numpy as np
import torch

# NoMaD's action_stats (waypoint units, x forward, y left), used to map deltas to [-1, 1].
ACTION_MIN = np.array([-2.5, -4.0])
ACTION_MAX = np.array([5.0, 4.0])
HORIZON = 8
# Plan horizons (steps): the protocol's 8 and the paper's long rollouts (a model trained with --variable-length).
HORIZONS = (8, 16, 32, 64)
# The training goals' other distances, frames ahead, besides HORIZON: with every goal HORIZON frames after its start,
# the start image alone tells how far the robot goes (rescaled_waypoints; chosen on val, docs/results.md).
GOAL_STEPS = (5, 6, 7, 9, 10, 11, 12)


def to_local(points: np.ndarray, origin: np.ndarray, yaw: float) -> np.ndarray:
    """World-frame points [..., 2] in the frame of a robot at `origin` with heading `yaw` (x forward, y left)."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.asarray(points, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def segment_waypoints(position: np.ndarray, yaw: np.ndarray, start: int, horizon: int, spacing: float) -> np.ndarray:
    """The `horizon` waypoints after frame `start`, in its local frame, in waypoint units [horizon, 2]."""
    local = to_local(position[start + 1 : start + 1 + horizon], position[start], float(yaw[start]))
    return local / spacing


def rescaled_waypoints(position: np.ndarray, yaw: np.ndarray, spacing: float, horizon: int = HORIZON) -> np.ndarray:
    """The path through the poses of consecutive frames 0..K ([K + 1, 2], [K + 1]) at `horizon` equal steps of time,
    in frame 0's frame, waypoint units [horizon, 2]: the waypoints of a robot that covered the same ground in `horizon`
    steps (K / horizon times as fast), linear between frames. K = horizon gives segment_waypoints'."""
    steps = len(position) - 1
    times = steps * np.arange(1, horizon + 1) / horizon
    frames = np.arange(steps + 1)
    points = np.stack([np.interp(times, frames, position[:, 0]), np.interp(times, frames, position[:, 1])], axis=-1)
    return to_local(points, position[0], float(yaw[0])) / spacing


# No plan of HORIZON steps reaches further from the robot, in waypoint units: a normalised step is at most 5 units.
PLAN_REACH_UNITS = 64.0


def plan_problem(waypoints: np.ndarray) -> str | None:
    """Why a plan (waypoints [N, 2], robot frame, waypoint units) may not be driven, or None: empty, non-finite, or
    reaching beyond PLAN_REACH_UNITS (whatever a planner answers, a pose never integrates it)."""
    waypoints = np.asarray(waypoints, dtype=np.float64)
    if waypoints.size == 0:
        return "a plan without waypoints"
    if not np.isfinite(waypoints).all():
        return "a plan with non-finite waypoints"
    if np.abs(waypoints).max() > PLAN_REACH_UNITS:
        return f"a plan reaching {np.abs(waypoints).max():.3g} waypoint units away (at most {PLAN_REACH_UNITS:g})"
    return None


def waypoints_to_deltas(waypoints: np.ndarray) -> np.ndarray:
    """Per-step displacements [..., N, 2] of cumulative waypoints (the origin is the implicit first point)."""
    padded = np.concatenate([np.zeros_like(waypoints[..., :1, :]), waypoints], axis=-2)
    return np.diff(padded, axis=-2)


def deltas_to_waypoints(deltas: np.ndarray) -> np.ndarray:
    return np.cumsum(deltas, axis=-2)


def normalize_deltas(deltas: np.ndarray) -> np.ndarray:
    """Waypoint-unit deltas -> [-1, 1] with action_stats (NoMaD's normalize_data)."""
    return 2.0 * (deltas - ACTION_MIN) / (ACTION_MAX - ACTION_MIN) - 1.0


def unnormalize_deltas(normalized: np.ndarray) -> np.ndarray:
    return (np.asarray(normalized) + 1.0) / 2.0 * (ACTION_MAX - ACTION_MIN) + ACTION_MIN


def normalized_to_waypoints(normalized: torch.Tensor) -> np.ndarray:
    """Normalised deltas [..., N, 2] (a model's output) -> waypoints in waypoint units, clipped to [-1, 1] first as the
    planner clips its plans."""
    return deltas_to_waypoints(unnormalize_deltas(normalized.clamp(-1.0, 1.0).double().cpu().numpy()))


def standardize_actions(actions: torch.Tensor, mean, std) -> torch.Tensor:
    """Normalised actions -> standardised by the training set's per-dimension `mean` and `std` (what the diffusion
    models diffuse), on the actions' device."""
    like = dict(dtype=actions.dtype, device=actions.device)
    return (actions - torch.as_tensor(mean, **like)) / torch.as_tensor(std, **like)


def unstandardize_actions(standardized: torch.Tensor, mean, std) -> torch.Tensor:
    like = dict(dtype=standardized.dtype, device=standardized.device)
    return standardized * torch.as_tensor(std, **like) + torch.as_tensor(mean, **like)
