"""What every stage shares: file names, provenance fingerprints, warnings and the summary line."""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import pathlib
import re
import sys
from typing import Iterable

from swam_pipeline import __version__, channels
from swam_pipeline.datasets.actions import HORIZON, HORIZONS
from swam_pipeline.datasets.splits import QUERY_SPLITS
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, part_files, part_path

# The run folder's files, in pipeline order.
DECODED = "01_decoded.mcap"
# `swam fit-depth`: the learned monocular depth network that `swam depth --backend learned` labels frames with.
DEPTH_MODEL = "depth_model"
DEPTH = "02_depth.mcap"
VAE = "vae"
LATENTS = "03_latents.mcap"
CHECKPOINT = "ckpt"
TRAINING_LOG = "train_log.mcap"
DENOISED = "04_denoised.mcap"
PLAN = "05_plan.mcap"
BASELINES = "05_baselines.mcap"
BASELINE_MODELS = "baselines"
# `make ablation`: each Table 5 variant is a run folder <run>/ablation/<method> sharing the run's 01-03 files.
ABLATION = "ablation"
# `make seeds`: the run's learned methods trained again with training seed k, in <run>/seeds/<k> (sharing 01-03); the
# report's spread over training runs.
SEEDS = "seeds"
# The run's models scored on an unseen scene style (the paper's zero-shot Table 4): <run>/zero_shot is that world's run
# folder.
ZERO_SHOT = "zero_shot"
# The run's models planning its val queries (`make val`): <run>/val, sharing the run's 01-03 files.
VAL = "val"
# The action-conditioned world model of the nwm_nomad baselines (`swam train --world-model`).
WORLD_MODEL = "world_model"
# 05_baselines.mcap metadata: how nwm_nomad planned (world model, sampler, ranking), for the report.
NWM_METADATA = "swam.nwm_nomad"
SCORES = "06_scores.mcap"
SCORES_JSON = "scores.json"
# What `swam score` computed from a folder's own models (frame metrics, condition diagnostics), kept with the
# fingerprint of its inputs so that scoring again after one new variant or seed recomputes only that one.
SCORE_MEMO = "06_score_memo.json"
REPORT = "report.md"
NAVIGATE, NAVIGATE_JSON = "07_navigate.mcap", "navigate.json"
SIM, SIM_JSON = "07_sim.mcap", "sim.json"


def tagged(name: str, tag: str | None) -> str:
    """A closed-loop output's name for `--tag`: 07_navigate.mcap -> 07_navigate_<tag>.mcap, sim.json ->
    sim_<tag>.json."""
    if not tag:
        return name
    stem, dot, suffix = name.partition(".")
    return f"{stem}_{tag}{dot}{suffix}"


def horizon_file(name: str, horizon: int) -> str:
    """A planning output's name for plans of `horizon` steps: the protocol's 8 keep the name (04_denoised.mcap),
    longer ones are 04_denoised_h64.mcap."""
    if horizon == HORIZON:
        return name
    stem, dot, suffix = name.partition(".")
    return f"{stem}_h{horizon}{dot}{suffix}"


def horizon_of(path: pathlib.Path) -> int:
    """The plan horizon of a file named by horizon_file."""
    match = re.fullmatch(r".*_h(\d+)\.mcap", path.name)
    return int(match.group(1)) if match else HORIZON


def longer_horizon_files(folder: pathlib.Path, name: str) -> list[pathlib.Path]:
    """The files horizon_file names for `name` at the horizons past the protocol's that exist in `folder`."""
    return [
        folder / horizon_file(name, h) for h in HORIZONS if h != HORIZON and (folder / horizon_file(name, h)).is_file()
    ]


def add_horizon_argument(parser) -> None:
    parser.add_argument(
        "--horizon",
        type=int,
        choices=HORIZONS,
        default=HORIZON,
        help="steps per plan: the test queries with the goal that far ahead (decode --horizons draws them); more than "
        f"{HORIZON} needs a model trained with --variable-length; outputs carry the horizon in their name "
        "(04_denoised_h64.mcap)",
    )


def add_split_argument(parser) -> None:
    parser.add_argument(
        "--split",
        choices=QUERY_SPLITS,
        default="test",
        help="the queries to plan: test (what the report scores) or val (where choices are made; make val plans them "
        "in <run>/val)",
    )


STAGE_METADATA = "swam.stage"

# What each run file must be before a stage reads it: the stage that writes it and the channels its readers need.
FILE_KINDS = {
    DECODED: ("decode", (channels.EPISODE, channels.CAMERA_IMAGE)),
    DEPTH: ("depth", (channels.DEPTH_IMAGE,)),
    LATENTS: ("latents", (channels.LATENT_SEGMENT,)),
    DENOISED: ("denoise", (channels.DENOISED,)),
    PLAN: ("refine", (channels.PLAN,)),
    BASELINES: ("baselines", (channels.PLAN,)),
    NAVIGATE: ("navigate", (channels.NAVIGATION_OUTCOME,)),
    SIM: ("sim", (channels.NAVIGATION_OUTCOME,)),
}


def read_run_file(path: str | os.PathLike) -> ChannelReader:
    """A reader of one of the run's files, once it is known to be the kind its name says (FILE_KINDS)."""
    path = pathlib.Path(path)
    reader = ChannelReader(path)
    kind = FILE_KINDS.get(re.sub(r"_h\d+(?=\.mcap$)", "", path.name))
    if kind is None:
        return reader
    stage, needed = kind
    unchecked = reader.files_without_crcs()
    if unchecked:
        raise InputError(
            unchecked[0],
            "has no CRCs, so damage to it cannot be told from data: every run file swam writes has them (write it "
            "again with its stage)",
        )
    written_by = (reader.metadata(STAGE_METADATA) or {}).get("stage")
    if written_by != stage:
        raise InputError(
            path,
            f"not the output of `swam {stage}` (written by "
            f"{f'`swam {written_by}`' if written_by else 'something else: no swam.stage metadata'})",
        )
    counts = reader.topics()
    for channel in needed:
        if not counts.get(channel.topic):
            raise InputError(
                path, f"has no {channel.topic} messages ({channel.schema_name}), which `swam {stage}` writes"
            )
    return reader


def _tree_signature(path: pathlib.Path, digest) -> None:
    """Names, sizes and modification times of every file under `path` (what make would look at)."""
    if path.is_file():
        stat = path.stat()
        digest.update(f"{path.name}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode("utf-8", "surrogateescape"))
        return
    for root, dirs, files in os.walk(path):
        dirs.sort()
        for name in sorted(files):
            full = pathlib.Path(root, name)
            stat = full.stat()
            digest.update(
                f"{full.relative_to(path)}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode("utf-8", "surrogateescape")
            )


def fingerprint(stage: str, config: dict, inputs: Iterable[pathlib.Path]) -> str:
    """A digest of the stage, its configuration and its inputs.

    An MCAP input written by a stage contributes its own fingerprint, so an unchanged upstream
    stage that was re-run without effect does not invalidate what follows.
    """
    digest = hashlib.sha256(
        json.dumps({"stage": stage, "version": __version__, "config": config}, sort_keys=True, default=str).encode()
    )
    for path in inputs:
        path = pathlib.Path(path)
        stored = _stored_fingerprints(path) if path.suffix == ".mcap" else None
        if stored:
            digest.update(stored.encode())
        elif path.exists():
            _tree_signature(path, digest)
        else:
            digest.update(f"missing {path.resolve()}".encode("utf-8", "surrogateescape"))
    return digest.hexdigest()


def stored_fingerprint(path: pathlib.Path) -> str | None:
    if not path.is_file():
        return None
    try:
        return (ChannelReader(path).metadata(STAGE_METADATA) or {}).get("fingerprint")
    except InputError:
        return None


def _stored_fingerprints(path: pathlib.Path) -> str | None:
    try:
        parts = part_files(path)
    except InputError:
        return None
    stored = [stored_fingerprint(part) for part in parts]
    return None if None in stored else "+".join(stored)


def up_to_date(output: pathlib.Path, digest: str) -> bool:
    return stored_fingerprint(output) == digest


def record_provenance(writer: ChannelWriter, stage: str, config: dict, digest: str) -> None:
    writer.add_metadata(
        STAGE_METADATA,
        {
            "stage": stage,
            "fingerprint": digest,
            "version": __version__,
            "config": json.dumps(config, sort_keys=True, default=str),
        },
    )


class Warnings:
    """Counted warnings: the first few are shown as they happen, all are counted in the summary."""

    def __init__(self, stage: str, show: int = 10):
        self.stage = stage
        self.show = show
        self.count = 0

    def warn(self, text: str) -> None:
        self.count += 1
        if self.count <= self.show:
            print(f"swam {self.stage}: warning: {text}", file=sys.stderr)
        elif self.count == self.show + 1:
            print(f"swam {self.stage}: warning: further warnings are only counted", file=sys.stderr)

    def summary(self) -> str:
        return f"{self.count} warning{'s' if self.count != 1 else ''}" if self.count else "no warnings"


def step_progress(bar, every: int = 10):
    """on_step(step, loss) for a training loop: advances the progress bar and shows the loss every `every` steps."""

    def on_step(step: int, loss: float) -> None:
        bar.update(1)
        if step % every == 0:
            bar.set_postfix(loss=f"{loss:.4f}")

    return on_step


def budget_progress(bar, stage: str | None = None, budget_s: float = 0.0):
    """on_budget(steps) for a training loop under a wall-clock budget: the bar's total becomes the steps the budget
    buys (and, given the stage, it says so, and says when a revision changes them)."""
    counts = []

    def on_budget(steps: int) -> None:
        bar.total = steps
        bar.refresh()
        if stage and not counts:
            report(stage, f"a {budget_s:.0f} s budget buys {steps} steps on this machine (revised as it trains)")
        elif stage and steps != counts[-1]:
            report(stage, f"the budget's time left buys {steps} steps in all")
        counts.append(steps)

    return on_budget


def method_list(text: str, known) -> list[str]:
    """`--methods a,b,c`: the names, each one of `known` (InputError naming the unknown ones otherwise)."""
    methods = [m.strip() for m in text.split(",") if m.strip()]
    unknown = sorted(set(methods) - set(known))
    if unknown or not methods:
        raise InputError(
            f"--methods {text}", f"unknown method(s) {', '.join(unknown) or '(none)'}; choose from {', '.join(known)}"
        )
    return methods


def report(stage: str, text: str) -> None:
    print(f"swam {stage}: {text}", file=sys.stderr)


class Shard:
    """`--shard K/N`: this worker's share (episodes with index % N == K) of a stage's frames.

    `--shard auto` takes K and N from torchrun's RANK and WORLD_SIZE. Each shard writes
    `<stem>.part-K-of-N.mcap`; later stages read the complete set of parts as one file.
    """

    def __init__(self, index: int = 0, count: int = 1):
        if not (count >= 1 and 0 <= index < count):
            raise InputError(f"--shard {index}/{count}", "expected K/N with 0 <= K < N")
        self.index, self.count = index, count

    @classmethod
    def parse(cls, text: str | None) -> "Shard":
        if not text:
            return cls()
        if text == "auto":
            return cls(int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)))
        try:
            index, count = (int(v) for v in text.split("/"))
        except ValueError:
            raise InputError(
                f"--shard {text}", "expected K/N, e.g. 0/4, or auto (torchrun's RANK/WORLD_SIZE)"
            ) from None
        return cls(index, count)

    def owns(self, episode_index: int) -> bool:
        return episode_index % self.count == self.index

    def output(self, path: pathlib.Path) -> pathlib.Path:
        return path if self.count == 1 else part_path(path, self.index, self.count)

    def config(self) -> dict:
        return {"shard": [self.index, self.count]}

    def remove_superseded(self, path: pathlib.Path) -> None:
        """Drop outputs of an earlier run with another shard count, which would shadow this one."""
        if self.count == 1:
            for stale in path.parent.glob(f"{path.stem}.part-*-of-*{path.suffix}"):
                stale.unlink(missing_ok=True)
        else:
            path.unlink(missing_ok=True)
            for stale in path.parent.glob(f"{path.stem}.part-*-of-*{path.suffix}"):
                if not stale.name.endswith(f"-of-{self.count}{path.suffix}"):
                    stale.unlink(missing_ok=True)


def add_shard_argument(parser) -> None:
    parser.add_argument(
        "--shard", help="K/N: process every N-th episode starting at K and write a part file (or auto, under torchrun)"
    )


FOLDER_STAMP = "swam_stage.json"
# The files a stamp vouches for by size and hash: weights and training state, which a cut or a flipped byte makes
# unreadable or wrong. The JSON beside them is rewritten in place by later steps (the action-source choice) and is
# checked where it is read.
STAMPED_SUFFIXES = (".safetensors", ".pt", ".pth", ".bin")


def _file_digests(folder: pathlib.Path) -> dict[str, dict]:
    digests = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file() and path.suffix in STAMPED_SUFFIXES:
            digest = hashlib.sha256()
            with path.open("rb") as handle:
                for block in iter(lambda: handle.read(1 << 20), b""):
                    digest.update(block)
            digests[path.relative_to(folder).as_posix()] = {"size": path.stat().st_size, "sha256": digest.hexdigest()}
    return digests


def stamp_folder(folder: pathlib.Path, stage: str, config: dict, digest: str) -> None:
    """The stage's stamp in the output folder `folder` (complete but for it): fingerprint, config, and the size and
    hash of each weight file."""
    stamp = {"stage": stage, "fingerprint": digest, "version": __version__, "config": config}
    stamp["files"] = _file_digests(folder)
    (folder / FOLDER_STAMP).write_text(json.dumps(stamp, indent=2, default=str))


def folder_up_to_date(folder: pathlib.Path, digest: str) -> bool:
    """Whether `folder` holds the output of `digest`, whole: every weight file as its stamp recorded it (a damaged
    one is named, and the folder is then written again)."""
    try:
        stamp = json.loads((folder / FOLDER_STAMP).read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(stamp, dict) or stamp.get("fingerprint") != digest:
        return False
    recorded = stamp.get("files")
    if recorded is None:
        return True  # stamped before files were recorded
    found = _file_digests(folder)
    for name in sorted(set(recorded) | set(found)):
        if recorded.get(name) != found.get(name):
            what = "is missing" if name not in found else "was not stamped" if name not in recorded else "has changed"
            report(
                str(stamp.get("stage", "swam")),
                f"{folder / name} {what} since {folder} was written (size or hash): writing it again",
            )
            return False
    return True


def device_syntax(text: str):
    """A --device value's form: cpu, cuda or cuda:N (whatever this machine has)."""
    import torch

    try:
        device = torch.device(text)
    except RuntimeError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a device: use cpu, cuda or cuda:N") from None
    if device.type not in ("cpu", "cuda"):
        raise argparse.ArgumentTypeError(f"{text}: the stages run on cpu or cuda[:N]")
    return device


def device_name(text: str) -> str:
    """--device: cpu, cuda or cuda:N, refused up front when this torch cannot reach it."""
    import torch

    device = device_syntax(text)
    if device.type == "cpu":
        return text
    if not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}"
        raise argparse.ArgumentTypeError(f"{text}: torch {torch.__version__} ({build}) sees no CUDA device")
    if device.index is not None and device.index >= torch.cuda.device_count():
        raise argparse.ArgumentTypeError(f"{text}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return text


# What the docs check holds a documented value to: its form, not this machine's devices.
device_name.documented = device_syntax


def add_device_argument(parser) -> None:
    parser.add_argument(
        "--device", type=device_name, default="cpu", help="where the models run: cpu (default), cuda or cuda:N"
    )


def add_sampling_arguments(parser) -> None:
    """The sampler's settings; each defaults to the checkpoint's (a distilled student plans in its own steps)."""
    from swam_pipeline.planner import (
        DEFAULT_NOISE_SCALE,
        DEFAULT_RANKING,
        DEFAULT_SAMPLER,
        DEFAULT_SAMPLES,
        DEFAULT_STEPS,
        DEFAULT_TIMESTEP_SPACING,
    )
    from swam_pipeline.sampling import RANKINGS, SAMPLERS, TIMESTEP_SPACINGS

    default = "default: the checkpoint's, {} unless it was distilled"
    parser.add_argument("--sampler", choices=SAMPLERS, help=default.format(DEFAULT_SAMPLER))
    parser.add_argument(
        "--steps", type=positive_int, help="sampling steps (" + default.format(DEFAULT_STEPS) + "; ddpm: all of them)"
    )
    parser.add_argument(
        "--timestep-spacing",
        choices=TIMESTEP_SPACINGS,
        help="where the sampler's steps fall in the training schedule ("
        + default.format(DEFAULT_TIMESTEP_SPACING)
        + ", chosen on val)",
    )
    parser.add_argument(
        "--noise-scale",
        type=non_negative_float,
        help="scale of the initial noise, the sampling temperature ("
        + default.format(DEFAULT_NOISE_SCALE)
        + ", chosen on val; 1 samples the model as the paper does)",
    )
    parser.add_argument(
        "--samples",
        type=positive_int,
        help="samples drawn per query in one batch, the plan picked by --ranking ("
        + default.format(DEFAULT_SAMPLES)
        + ")",
    )
    parser.add_argument(
        "--ranking",
        choices=RANKINGS,
        help="how the plan is picked among --samples: goal (predicted last frame nearest the goal) or medoid (path "
        "nearest the others') (" + default.format(DEFAULT_RANKING) + ")",
    )


def add_action_source_argument(parser) -> None:
    from swam_pipeline.planner import ACTION_SOURCES

    parser.add_argument(
        "--actions",
        dest="action_source",
        choices=ACTION_SOURCES,
        help="the plan's actions: VGAR's refinement of the final-layer tokens, or the diffusion's own (default: the "
        "checkpoint's, chosen on val after training; the diffusion's for a checkpoint without the choice)",
    )


def sampling_settings(args, checkpoint: pathlib.Path, ddpm_every_step: bool = True) -> dict:
    """The sampler settings a planning stage uses: what it was given over the checkpoint's own (`--sampler ddpm`
    without `--steps`: every training step, where `ddpm_every_step`)."""
    from swam_pipeline.planner import SAMPLING_KEYS, check_sampling, sampling_defaults

    given = {key: getattr(args, key, None) for key in SAMPLING_KEYS if getattr(args, key, None) is not None}
    if ddpm_every_step and given.get("sampler") == "ddpm" and "steps" not in given:
        given["steps"] = None
    check_sampling(given, "the sampling options")
    return {**sampling_defaults(checkpoint), **given}


def add_budget_argument(parser, default: str) -> None:
    parser.add_argument(
        "--budget-minutes",
        type=positive_float,
        help="wall-clock training budget instead of a step count; the count follows from the time of the first steps "
        f"(default: {default})",
    )


def budget_seconds(args) -> float | None:
    """--budget-minutes in seconds (None when not given; its type refuses anything but a finite positive number)."""
    return None if args.budget_minutes is None else 60.0 * args.budget_minutes


def _number(kind, test, requirement: str):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {requirement}, not {text!r}") from None
        if not test(value):
            raise argparse.ArgumentTypeError(f"expected {requirement}, not {text!r}")
        return value

    parse.__name__ = requirement
    return parse


# argparse types: a bad count or rate is refused when the command line is read, before any work.
positive_int = _number(int, lambda v: v > 0, "a positive integer")
non_negative_int = _number(int, lambda v: v >= 0, "an integer >= 0")
finite_float = _number(float, math.isfinite, "a finite number")
positive_float = _number(float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0")
non_negative_float = _number(float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")


def goal_steps_argument(text: str) -> tuple[int, ...]:
    """--goal-steps: extra training goals, comma-separated frames ahead (2 to 64), or `none`."""
    if text.strip().lower() == "none":
        return ()
    try:
        steps = tuple(sorted({int(v) for v in text.split(",")}))
    except ValueError:
        steps = ()
    if not steps or any(not 2 <= s <= 64 for s in steps):
        raise argparse.ArgumentTypeError(f"expected comma-separated frame counts from 2 to 64, or none, not {text!r}")
    return steps


goal_steps_argument.__name__ = "frames ahead"
