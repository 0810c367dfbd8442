"""The paper's baselines, trained on the same data and split as SWAM: the mean path and GNM."""

from swam_pipeline.baselines.data import PlanningSet, load_planning_set
from swam_pipeline.baselines.gnm import GNMPolicy, GNMTrainConfig, GNM_PRESETS, train_gnm
from swam_pipeline.baselines.mean_path import mean_path

__all__ = ["PlanningSet", "load_planning_set", "GNMPolicy", "GNMTrainConfig", "GNM_PRESETS", "train_gnm", "mean_path"]
