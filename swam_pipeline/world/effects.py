"""What a real camera does to the rendered frames, so that a network cannot overfit to a perfect one.

Exposure and white balance vary per trajectory (and exposure drifts smoothly along it), the
sensor adds noise, turning smears the image sideways during the exposure time, and the terrain
tilts the camera (pitch and roll, smooth in time). Roll about the optical axis is an in-plane
rotation of the image; small pitch is approximated by the vertical shift f tan(pitch) (exact at
the image centre, within a few pixels at the border for the few degrees a style uses). Depth gets
the same rotation and shift, so that it stays aligned with the image; exposure, white balance,
noise and blur change the colours only. All zero (the default): the frames are left untouched.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CameraEffects:
    """Per-trajectory draws and per-frame processes of a style's camera (std of a normal unless stated)."""

    exposure_stops: float = 0.0  # per trajectory, in stops (log2 of the gain); drifts with a quarter of it per frame
    white_balance: float = 0.0  # per trajectory, log gain of each colour channel
    noise: float = 0.0  # per pixel, in 8-bit grey levels
    exposure_time_s: float = 0.0  # motion blur: the image moves (yaw rate x this) sideways while it is exposed
    pitch_deg: float = 0.0  # per frame, smooth (1 s correlation)
    roll_deg: float = 0.0

    @property
    def active(self) -> bool:
        return any(v > 0 for v in (self.exposure_stops, self.white_balance, self.noise, self.exposure_time_s,
                                   self.pitch_deg, self.roll_deg))  # fmt: skip


def ou_process(rng: np.random.Generator, n: int, dt: float, tau: float, std: float) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck samples at steps `dt` with correlation time `tau`: smooth random variation in
    time (the robot's speed and wander, the camera's exposure and tilt)."""
    a = np.exp(-dt / tau)
    x = np.empty(n)
    x[0] = rng.normal(0, std)
    w = rng.normal(0, std * np.sqrt(1 - a * a), n)
    for i in range(1, n):
        x[i] = a * x[i - 1] + w[i]
    return x


def apply_effects(
    rgb: np.ndarray,
    depth: np.ndarray,
    yaw: np.ndarray,
    effects: CameraEffects,
    focal_px: float,
    rate_hz: float,
    seed: int,
) -> tuple[np.ndarray, np.ndarray]:
    """rgb uint8 [T, H, W, 3] and z-depth float32 [T, H, W] of one trajectory as the style's camera records them."""
    if not effects.active:
        return rgb, depth
    rng = np.random.default_rng([int(seed), 0xCA3E])
    n, height, width = rgb.shape[:3]
    gain = 2.0 ** (
        rng.normal(0, effects.exposure_stops) + ou_process(rng, n, 1.0, rate_hz * 2, effects.exposure_stops / 4)
    )
    balance = np.exp(rng.normal(0, effects.white_balance, 3))
    balance /= balance.mean()
    pitch = np.deg2rad(ou_process(rng, n, 1.0, rate_hz, effects.pitch_deg))
    roll = ou_process(rng, n, 1.0, rate_hz, effects.roll_deg)
    yaw_rate = np.gradient(np.unwrap(np.asarray(yaw, np.float64))) * rate_hz if n > 1 else np.zeros(n)
    out_rgb, out_depth = np.empty_like(rgb), np.empty_like(depth)
    for k in range(n):
        image = rgb[k].astype(np.float32)
        frame_depth = depth[k]
        if effects.pitch_deg > 0 or effects.roll_deg > 0:
            warp = cv2.getRotationMatrix2D((width / 2 - 0.5, height / 2 - 0.5), float(roll[k]), 1.0)
            warp[1, 2] += focal_px * np.tan(pitch[k])  # the camera pitched up: the scene moves down
            image = cv2.warpAffine(image, warp, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            frame_depth = cv2.warpAffine(
                np.ascontiguousarray(frame_depth), warp, (width, height), flags=cv2.INTER_NEAREST,
                borderMode=cv2.BORDER_REFLECT,
            )  # fmt: skip
        blur = abs(yaw_rate[k]) * effects.exposure_time_s * focal_px
        if blur >= 1.0:
            length = int(round(blur)) | 1
            image = cv2.blur(image, (length, 1), borderType=cv2.BORDER_REFLECT)
        image = image * (gain[k] * balance)
        if effects.noise > 0:
            image = image + rng.normal(0, effects.noise, image.shape)
        out_rgb[k] = np.clip(np.rint(image), 0, 255).astype(np.uint8)
        out_depth[k] = frame_depth
    return out_rgb, out_depth
