"""Embedded procedural navigation world: scenes, a unicycle robot and a numpy ray caster."""

from __future__ import annotations

import numpy as np

from .config import CameraConfig, WorldConfig
from .effects import CameraEffects, apply_effects
from .render import focal_px, pixel_offsets, render
from .robot import Trajectory, clearance, drive, make_route
from .scene import Scene, box_segments, build_scene, make_scene, tex


def generate_trajectory(seed: int, config: WorldConfig = WorldConfig()) -> tuple[Trajectory, np.ndarray, np.ndarray]:
    """Scene + drive + render (and the style's camera effects) for one seed: (trajectory, rgb uint8 [T,H,W,3], depth
    float32 [T,H,W])."""
    scene = make_scene(seed, config)
    traj = drive(scene, seed, config)
    rgb, depth = render(scene, traj.position, traj.yaw, config.camera)
    rgb, depth = apply_effects(rgb, depth, traj.yaw, config.effects, focal_px(config.camera), config.rate_hz, seed)
    return traj, rgb, depth


def turn_statistics(yaw: np.ndarray, horizon: int = 8) -> np.ndarray:
    """|yaw change| over `horizon` steps for every start frame of one trajectory."""
    y = np.unwrap(np.asarray(yaw))
    return np.abs(y[horizon:] - y[:-horizon])


__all__ = [
    "CameraConfig",
    "CameraEffects",
    "WorldConfig",
    "Scene",
    "Trajectory",
    "make_scene",
    "build_scene",
    "box_segments",
    "tex",
    "make_route",
    "drive",
    "clearance",
    "render",
    "focal_px",
    "pixel_offsets",
    "generate_trajectory",
    "turn_statistics",
]
