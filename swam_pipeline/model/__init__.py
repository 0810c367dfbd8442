"""The SWAM joint world-action model: transformer, VGAR, presets and pretrained initialisation."""

from swam_pipeline.model.init import init_difference, load_cogvideox_transformer, swam_from_cogvideox
from swam_pipeline.model.presets import SWAM_PRESETS
from swam_pipeline.model.transformer import BACKBONE_KEYS, SWAMOutput, SWAMTransformer
from swam_pipeline.model.vgar import VGAR

__all__ = [
    "SWAM_PRESETS",
    "SWAMTransformer",
    "SWAMOutput",
    "VGAR",
    "BACKBONE_KEYS",
    "swam_from_cogvideox",
    "load_cogvideox_transformer",
    "init_difference",
]
