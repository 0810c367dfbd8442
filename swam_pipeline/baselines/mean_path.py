"""The floor every learned planner must beat: the training set's mean 8-step path, whatever the images."""

from __future__ import annotations

import numpy as np


def mean_path(training_waypoints: np.ndarray) -> np.ndarray:
    """[8, 2] mean of the training segments' true waypoints (waypoint units, start frame)."""
    if not len(training_waypoints):
        raise ValueError("the mean path needs at least one training segment")
    return np.asarray(training_waypoints, np.float64).mean(axis=0)
