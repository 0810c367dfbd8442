"""The `swam` command: one subcommand per stage.

Only the chosen stage's module is imported, so light commands (`swam replay`, `swam world`) do
not pay for torch, diffusers and transformers, and `swam --help` imports none.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shlex
import sys
import time

from stages.progress import peak_rss_mb, reset_peak_rss
from swam_pipeline.errors import InputError, MissingResourceError, TrainingDiverged, is_utf8

# Subcommand -> (its module in stages/, its one-line help), in pipeline order. The help lives here so that `swam
# --help`
# lists the stages without importing them.
STAGES = {
    "world": ("world", "render the synthetic world (true depth and poses) in the layout of the real datasets"),
    "decode": ("decode", "decode a dataset folder (NWM/GNM layout) into 01_decoded.mcap"),
    "export-gnm": (
        "export_gnm",
        "write a run's decoded frames as a dataset folder in the NWM/GNM layout (for the reference code)",
    ),
    "export-lerobot": (
        "export_lerobot",
        "write a run's decoded frames as a LeRobot dataset (v3.0 or v2.1: videos, state, actions, depth)",
    ),
    "fit-depth": (
        "fit_depth",
        "train the library's monocular depth network (RGB in, depth out) on the training split's true depth: "
        "<run>/depth_model/",
    ),
    "depth": (
        "depth",
        "label every frame with (pseudo-)depth estimated from RGB (the learned network of fit-depth, Depth Anything 3 "
        "or V2) or the dataset's own (the oracle)",
    ),
    "fit-vae": (
        "fit_vae",
        "fit the preset's CogVideoX VAE on the run's RGB frames and depth (when no pretrained VAE is given)",
    ),
    "latents": (
        "latents",
        "encode every frame, training segment and evaluation query with the frozen VAE into 03_latents.mcap",
    ),
    "train": ("train", "train the SWAM joint world-action model on the latent cache"),
    "distill": (
        "distill",
        "distil a trained SWAM checkpoint into a student that plans in 1, 2 or 4 steps: <run>/ckpt_distilled/",
    ),
    "denoise": (
        "denoise",
        "run SWAM's reverse process once per evaluation query: RGB-D latents and actions in one pass",
    ),
    "refine": (
        "refine",
        "apply VGAR and the action head to the denoised tokens, decode the predicted RGB-D frames: 05_plan.mcap",
    ),
    "baselines": (
        "baselines",
        "train the baselines (mean_path, gnm, nomad) on the run's training split and plan every test query: "
        "05_baselines.mcap",
    ),
    "score": (
        "score",
        "score every method's plans on the test queries with the NWM protocol (ATE, RPE, success@tau, PSNR/SSIM): "
        "06_scores.mcap, scores.json, report.md",
    ),
    "navigate": (
        "navigate",
        "drive the embedded world's robot to goal images, closed loop, per method: 07_navigate.mcap, navigate.json",
    ),
    "sim": (
        "sim",
        "the embedded world's robot over zenoh: frames out, plans from `swam live` in, episodes scored as navigate's: "
        "07_sim.mcap, sim.json",
    ),
    "live": (
        "live",
        "plan live on camera frames streamed over zenoh (swam/camera/image + swam/goal/image -> swam/plan)",
    ),
    "live-bench": (
        "live_bench",
        "time the run's live model over zenoh at a camera's rates (plans/s, latency): <run>/live_bench.json",
    ),
    "view": ("view", "open a run's MCAP file in Rerun with a layout for its channels (the viewer extra)"),
    "replay": ("replay", "publish a recorded camera channel and goal over zenoh (swam/camera/image, swam/goal/image)"),
    "check-init": (
        "check_init",
        "check that SWAM built from CogVideoX weights reproduces CogVideoX's output (new inputs at zero)",
    ),
}


class _Parser(argparse.ArgumentParser):
    """Errors in the command line are one line, naming the argument."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = _Parser(
        prog="swam", description="SWAM planning pipeline: every stage reads and writes protobuf MCAP channels."
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="STAGE")
    if only is None:
        commands.add_parser("chain", help="run several stage command lines in one process (see `swam chain --help`)")
    for name, (module_name, help_text) in STAGES.items():
        if name != only:
            commands.add_parser(name, help=help_text)  # listed only: the chosen stage alone is imported
            continue
        stage = importlib.import_module(f"stages.{module_name}")
        sub = commands.add_parser(name, help=help_text, description=help_text)
        stage.add_arguments(sub)
        sub.set_defaults(run=stage.run)
    return parser


CHAIN_HELP = """usage: swam chain 'STAGE ARGS...' ['STAGE ARGS...' ...]

Runs the stage command lines one after another in this one process, so that torch and diffusers
are imported once instead of once per stage (about 8 s each on 2 cores); stops at the first that
fails, with its exit status, and ends with each stage's wall time. `make pipeline` runs this way."""


def chain(lines: list[str]) -> int:
    if not lines or lines[0] in ("-h", "--help"):
        print(CHAIN_HELP)
        return 0 if lines else 2
    timings = []
    began = time.perf_counter()
    for number, line in enumerate(lines, 1):
        argv = shlex.split(line)
        print(f"swam chain [{number}/{len(lines)}]: swam {line}", flush=True)
        started = time.perf_counter()
        try:
            code = main(argv)
        except SystemExit as exit_:  # argparse's own errors
            code = exit_.code if isinstance(exit_.code, int) else 2
        timings.append((argv[0] if argv else "?", time.perf_counter() - started))
        if code:
            print(
                f"swam chain: stopped at step {number} of {len(lines)} (swam {line}) with exit status {code}",
                file=sys.stderr,
            )
            return code
    summary = ", ".join(f"{name} {seconds:.0f} s" for name, seconds in timings)
    print(f"swam chain: {len(lines)} stages in {time.perf_counter() - began:.0f} s ({summary})", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "chain":
        return chain(argv[1:])
    chosen = argv[0] if argv and argv[0] in STAGES else None
    for argument in argv:
        if not is_utf8(argument):
            print(
                f"swam {chosen or ''}: error: argument {argument.encode('utf-8', 'surrogateescape')!r} is not valid "
                f"UTF-8 "
                "(file names in MCAP files must be)",
                file=sys.stderr,
            )
            return 2
    args = build_parser(chosen).parse_args(argv)
    reset_peak_rss()
    started = time.perf_counter()
    code = _run(args)
    seconds, peak = time.perf_counter() - started, peak_rss_mb()
    run_dir = getattr(args, "run_dir", None)
    if code or run_dir is None:
        return code  # a stage that fails leaves nothing behind, a line in the log neither
    print(f"swam {args.command}: {seconds:.0f} s, peak RSS {peak:.0f} MB", file=sys.stderr)
    if run_dir is not None:
        from stages.run_folder import log_stage

        log_stage(
            run_dir,
            {
                "stage": _logged_name(args),
                "argv": argv,
                "seconds": round(seconds, 2),
                "peak_rss_mb": round(peak, 1),
                "rank": int(os.environ.get("RANK", 0)),
                "world_size": int(os.environ.get("WORLD_SIZE", 1)),
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            },
        )
    return 0


def _logged_name(args) -> str:
    """The stage as the log and the report name it: its command, and what makes it another output of that command
    (the world model's training, a longer horizon, the val split)."""
    name = args.command
    if getattr(args, "world_model", False) is True:
        name += " --world-model"
    if getattr(args, "horizon", None) not in (None, 8):
        name += f" --horizon {args.horizon}"
    if getattr(args, "split", None) not in (None, "test"):
        name += f" --split {args.split}"
    return name


def _run(args) -> int:
    try:
        return args.run(args) or 0
    except (InputError, MissingResourceError, TrainingDiverged) as error:
        print(f"swam {args.command}: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a file that vanished or cannot be read: one line, the outputs are left as they were
        print(
            f"swam {args.command}: error: "
            f"{error.filename or ''}{': ' if error.filename else ''}{error.strerror or error}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(f"swam {args.command}: interrupted; no partial output was left", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
