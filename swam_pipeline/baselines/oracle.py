"""Oracle plans from the true path: the benchmark's headroom, beside the mean path it starts from.

A robot has neither: each reads the query's true goal pose or distance travelled, which only the dataset's poses
give. They bound what reading the goal image can buy, since the goal image shows where the robot ended and how far
it went. Waypoints are in the start frame (x forward, y left), waypoint units.
"""

from __future__ import annotations

import numpy as np

# Oracle method -> what it knows; every table that shows them labels them oracle.
ORACLES = {
    "oracle_goal_pose": "a cubic Hermite curve from the start pose to the true goal pose (position and heading)",
    "oracle_distance": "the training mean path's shape scaled to the true distance travelled",
}
# The oracle a method's share of the headroom is measured against: (mean path - method) / (mean path - it).
HEADROOM_ORACLE = "oracle_goal_pose"


def path_length(waypoints: np.ndarray) -> float:
    """Length of the polyline from the origin through the waypoints [N, 2]."""
    points = np.concatenate([np.zeros((1, 2)), np.asarray(waypoints, np.float64)])
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def goal_pose_curve(goal_xy: np.ndarray, goal_heading: float, steps: int) -> np.ndarray:
    """[steps, 2] a cubic Hermite curve from the origin heading along +x to `goal_xy` heading `goal_heading` (radians,
    start frame), both tangents as long as the chord, at `steps` equal steps of its parameter (the last: the goal)."""
    goal = np.asarray(goal_xy, np.float64)
    chord = float(np.linalg.norm(goal))
    m0 = np.array([chord, 0.0])
    m1 = chord * np.array([np.cos(goal_heading), np.sin(goal_heading)])
    s = (np.arange(1, steps + 1) / steps)[:, None]
    h01 = -2 * s**3 + 3 * s**2
    h10 = s**3 - 2 * s**2 + s
    h11 = s**3 - s**2
    return h10 * m0 + h01 * goal + h11 * m1


def distance_scaled_path(mean_path: np.ndarray, true_waypoints: np.ndarray) -> np.ndarray:
    """The mean path's shape scaled to the true path's length (the distance travelled, nothing of the heading)."""
    length = path_length(mean_path)
    if length <= 0:
        return np.asarray(mean_path, np.float64).copy()
    return np.asarray(mean_path, np.float64) * (path_length(true_waypoints) / length)


def oracle_plans(true_waypoints: np.ndarray, goal_heading: float, mean_path: np.ndarray) -> dict[str, np.ndarray]:
    """ORACLES' plans [N, 2] for one query, from its true waypoints [N, 2] and the heading change at its goal."""
    return {
        "oracle_goal_pose": goal_pose_curve(true_waypoints[-1], goal_heading, len(true_waypoints)),
        "oracle_distance": distance_scaled_path(mean_path, true_waypoints),
    }


def headroom_share(method_ate: float | None, mean_path_ate: float | None, oracle_ate: float | None) -> float | None:
    """The share of the headroom between the mean path and the goal-pose oracle a method's ATE takes (1: the oracle,
    0: the mean path, below 0: worse than the mean path); None where the headroom is unknown or empty."""
    if method_ate is None or mean_path_ate is None or oracle_ate is None or mean_path_ate - oracle_ate <= 1e-12:
        return None
    return float((mean_path_ate - method_ate) / (mean_path_ate - oracle_ate))
