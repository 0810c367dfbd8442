"""swam check-init: SWAM built from a CogVideoX transformer starts as that transformer.

Builds SWAM from a CogVideoXTransformer3DModel's weights (a local folder, or a random one of a
preset's shape) and compares their RGB outputs on one random input with SWAM's new inputs (depth,
goal, actions) at zero. Prints the largest absolute difference; exits 1 above the tolerance.
"""

from __future__ import annotations

import argparse
import pathlib

import torch
from diffusers import CogVideoXTransformer3DModel

from stages.arguments import non_negative_int, positive_float
from stages.progress import report
from swam_pipeline.model import (
    BACKBONE_KEYS,
    SWAM_PRESETS,
    SWAMTransformer,
    init_difference,
    load_cogvideox_transformer,
    swam_from_cogvideox,
)

NAME = "check-init"
TOLERANCE = 1e-5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--init-from", type=pathlib.Path, help="a CogVideoX transformer folder (diffusers layout)")
    source.add_argument(
        "--preset",
        choices=sorted(SWAM_PRESETS),
        default="micro",
        help="or a randomly initialised CogVideoX of this preset's shape",
    )
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--tolerance", type=positive_float, default=TOLERANCE)


def run(args: argparse.Namespace) -> int:
    if args.init_from:
        backbone = load_cogvideox_transformer(args.init_from)
        source = str(args.init_from)
    else:
        shape = SWAMTransformer.load_config_from_preset(args.preset)
        torch.manual_seed(args.seed)
        backbone = CogVideoXTransformer3DModel(
            in_channels=shape["latent_channels"],
            out_channels=shape["latent_channels"],
            **{k: v for k, v in shape.items() if k in BACKBONE_KEYS},
        )
        # A freshly built CogVideoX zeroes its output layers' gates; give every weight a value so the check means
        # something.
        with torch.no_grad():
            for parameter in backbone.parameters():
                parameter.normal_(0.0, 0.05)
        source = f"a random CogVideoXTransformer3DModel of the {args.preset} preset's shape"
    model = swam_from_cogvideox(backbone)
    difference = init_difference(backbone, model, seed=args.seed)
    passed = difference <= args.tolerance
    report(
        NAME,
        f"{source}: largest |SWAM RGB - CogVideoX| = {difference:.3e} ({'ok' if passed else 'FAILED'}, tolerance "
        f"{args.tolerance:g})",
    )
    return 0 if passed else 1
