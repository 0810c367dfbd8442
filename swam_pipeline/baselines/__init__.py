"""The paper's baselines, trained on the same data and split as SWAM: the mean path, GNM and NoMaD."""

from swam_pipeline.baselines.data import PlanningSet, load_planning_set
from swam_pipeline.baselines.gnm import GNMPolicy, GNM_PRESETS, train_gnm
from swam_pipeline.baselines.mean_path import mean_path
from swam_pipeline.baselines.nomad import NOMAD_PRESETS, NoMaDPolicy, train_nomad
from swam_pipeline.baselines.pretrained import TRAINED_BASELINES, load_baseline, save_baseline, train_baseline
from swam_pipeline.baselines.training import BaselineTrainConfig

__all__ = [
    "PlanningSet",
    "load_planning_set",
    "GNMPolicy",
    "BaselineTrainConfig",
    "GNM_PRESETS",
    "train_gnm",
    "mean_path",
    "NOMAD_PRESETS",
    "NoMaDPolicy",
    "train_nomad",
    "TRAINED_BASELINES",
    "load_baseline",
    "save_baseline",
    "train_baseline",
]
