"""The `swam` command: one subcommand per stage.

Only the chosen stage's module is imported, so light commands (`swam replay`, `swam world`) do
not pay for torch, diffusers and transformers; `swam --help` imports them all to list them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from swam_pipeline.errors import InputError, MissingResourceError

# Subcommand -> its module in stages/, in pipeline order.
STAGES = {
    "world": "world", "decode": "decode", "export-gnm": "export_gnm", "depth": "depth", "fit-vae": "fit_vae",
    "latents": "latents", "train": "train", "denoise": "denoise", "refine": "refine", "baselines": "baselines", "score": "score", "live": "live", "replay": "replay",
    "check-init": "check_init",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swam", description="SWAM planning pipeline: every stage reads and writes protobuf MCAP channels.")
    commands = parser.add_subparsers(dest="command", required=True, metavar="STAGE")
    for name, module_name in STAGES.items():
        if only is not None and name != only:
            continue
        stage = importlib.import_module(f"stages.{module_name}")
        sub = commands.add_parser(name, help=stage.HELP, description=stage.HELP)
        stage.add_arguments(sub)
        sub.set_defaults(run=stage.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    chosen = argv[0] if argv and argv[0] in STAGES else None
    args = build_parser(chosen).parse_args(argv)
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
