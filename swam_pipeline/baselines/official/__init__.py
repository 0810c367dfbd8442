"""The field's released navigation models at their published architectures: visualnav-transformer's GNM, ViNT and
NoMaD, and NWM's CDiT, so that their released checkpoints load strictly (checkpoints.py) and plan beside ours
(planners.py; NWM's planners with the released CDiT: world.py), and their training recipes (recipes.py)."""

from swam_pipeline.baselines.official.cdit import CDIT_SIZES, CDiT
from swam_pipeline.baselines.official.checkpoints import load_strictly, released_state_dict
from swam_pipeline.baselines.official.recipes import RELEASED_RECIPES
from swam_pipeline.baselines.official.visualnav import GNM, NoMaD, ViNT

__all__ = ["CDIT_SIZES", "CDiT", "GNM", "NoMaD", "RELEASED_RECIPES", "ViNT", "load_strictly", "released_state_dict"]
