"""The `swam` command: one subcommand per stage."""

from __future__ import annotations

import argparse
import sys

from swam_pipeline.errors import InputError, MissingResourceError
from stages import check_init, decode, denoise, depth, export_gnm, fit_vae, latents, refine, train, world

STAGES = [world, decode, export_gnm, depth, fit_vae, latents, train, denoise, refine, check_init]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swam", description="SWAM planning pipeline: every stage reads and writes protobuf MCAP channels.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="STAGE")
    for stage in STAGES:
        sub = commands.add_parser(stage.NAME, help=stage.HELP, description=stage.HELP)
        stage.add_arguments(sub)
        sub.set_defaults(run=stage.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args) or 0
    except (InputError, MissingResourceError) as error:
        print(f"swam {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swam {args.command}: interrupted; no partial output was left", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
