"""Planning and image metrics of the NWM protocol, written out so that they equal evo's and scikit-image's.

Trajectories are the 8 predicted and true waypoints in the start frame, in waypoint units (the
origin is not a waypoint), as evo sees them in NWM's evaluation: z = 0, identity rotations,
timestamps 0..7, no alignment and no scale correction.
"""

from __future__ import annotations

import cv2
import numpy as np

SUCCESS_THRESHOLDS = (1.0, 0.5, 0.25)


def ate(predicted: np.ndarray, true: np.ndarray) -> float:
    """evo APE, translation part, RMSE: sqrt(mean_i ||p_i - q_i||^2)."""
    errors = np.linalg.norm(np.asarray(predicted, np.float64) - np.asarray(true, np.float64), axis=1)
    return float(np.sqrt(np.mean(errors**2)))


def query_ates(planned: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """[R] ATE of each plan [R, N, 2] against truth [R, N, 2]; one path [N, 2] stands for every query (the mean
    path)."""
    return np.array([ate(p, t) for p, t in zip(np.broadcast_to(planned, np.shape(truth)), truth)])


def mean_ate(planned: np.ndarray, truth: np.ndarray) -> float:
    """Mean of query_ates."""
    return float(np.mean(query_ates(planned, truth)))


def rpe(predicted: np.ndarray, true: np.ndarray) -> float:
    """evo RPE, translation part, delta 1 frame, RMSE.

    With identity rotations the relative pose error of a step is the difference of the two steps.
    """
    steps = np.diff(np.asarray(predicted, np.float64), axis=0) - np.diff(np.asarray(true, np.float64), axis=0)
    return float(np.sqrt(np.mean(np.sum(steps**2, axis=1))))


def final_distance(predicted: np.ndarray, true: np.ndarray) -> float:
    """Distance of the last predicted waypoint from the goal position (the last true waypoint)."""
    return float(np.linalg.norm(np.asarray(predicted)[-1] - np.asarray(true)[-1]))


def success_rate(final_distances, tau: float) -> float:
    """success@tau: the share of queries whose final position is within tau of the goal."""
    distances = np.asarray(final_distances, np.float64)
    return float(np.mean(distances <= tau)) if len(distances) else float("nan")


def success_curve(final_distances, taus: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    taus = np.linspace(0.0, 3.0, 61) if taus is None else np.asarray(taus)
    return taus, np.array([success_rate(final_distances, tau) for tau in taus])


def psnr(predicted: np.ndarray, true: np.ndarray, data_range: float) -> float:
    """skimage.metrics.peak_signal_noise_ratio."""
    mse = np.mean((np.asarray(true, np.float64) - np.asarray(predicted, np.float64)) ** 2)
    return float(10.0 * np.log10(data_range**2 / mse)) if mse > 0 else float("inf")


def ssim(predicted: np.ndarray, true: np.ndarray, data_range: float, window: int = 7) -> float:
    """skimage.metrics.structural_similarity with its defaults (7x7 uniform window, sample covariance,
    K1 0.01, K2 0.03), averaged over channels for [H, W, C] images."""
    predicted, true = np.asarray(predicted, np.float64), np.asarray(true, np.float64)
    if predicted.ndim == 3:
        return float(
            np.mean([ssim(predicted[..., c], true[..., c], data_range, window) for c in range(predicted.shape[-1])])
        )

    def mean(image):  # the border is cropped below, so the filter's padding never matters
        return cv2.blur(image, (window, window), borderType=cv2.BORDER_REFLECT)

    covariance_norm = window**2 / (window**2 - 1)
    mx, my = mean(true), mean(predicted)
    vx = covariance_norm * (mean(true * true) - mx * mx)
    vy = covariance_norm * (mean(predicted * predicted) - my * my)
    vxy = covariance_norm * (mean(true * predicted) - mx * my)
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    similarity = ((2 * mx * my + c1) * (2 * vxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    pad = (window - 1) // 2
    return float(similarity[pad:-pad, pad:-pad].mean())
