"""The paper's baselines, trained on the same data and split as SWAM: the mean path, GNM and NoMaD."""

from swam_pipeline.baselines.data import PlanningSet, load_planning_set
from swam_pipeline.baselines.gnm import GNMPolicy, GNM_PRESETS, train_gnm
from swam_pipeline.baselines.mean_path import mean_path
from swam_pipeline.baselines.nomad import NOMAD_PRESETS, NoMaDPolicy, train_nomad
from swam_pipeline.baselines.training import BaselineTrainConfig

# The trained direct baselines: name -> (presets, model class, training function).
TRAINED_BASELINES = {"gnm": (GNM_PRESETS, GNMPolicy, train_gnm), "nomad": (NOMAD_PRESETS, NoMaDPolicy, train_nomad)}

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
]
