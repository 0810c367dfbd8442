"""The run folder's conventions: its file names, what kind each file is, the fingerprints that say whether a stage's
output is up to date, and the provenance and stamps a stage writes."""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import re
from typing import Iterable

from swam_pipeline import __version__, channels
from swam_pipeline.datasets.actions import HORIZON, HORIZONS
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, part_files
from swam_pipeline.stamps import FOLDER_STAMP, changed_files, file_digests, read_stamp
from stages.progress import report

# The default run, `make pipeline`'s RUN_DIR (the synthetic mix), from the project root: what the benches run on unless
# told otherwise (a test checks that the two agree).
DEFAULT_RUN_DIR = pathlib.Path(__file__).resolve().parents[1] / "runs" / "synthetic_mix"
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
# The kind of output folder each baseline's model is (swam_pipeline.atomic: a stage replaces only its own kind).
BASELINE_KIND = "baseline model"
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
# One line per stage that ran to its end on the folder (`swam <stage> --run-dir`): its command, wall time and peak
# resident memory; the report's "Stage time and memory" table reads the latest of each.
STAGE_LOG = "stage_log.jsonl"
LIVE_BENCH = "live_bench.json"  # swam live-bench: the run's live model timed over zenoh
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
    reader.require_crcs()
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


def provenance(stage: str, config: dict, digest: str) -> dict[str, str]:
    """The STAGE_METADATA record of a stage's output: which stage wrote it, with what configuration and fingerprint."""
    return {
        "stage": stage,
        "fingerprint": digest,
        "version": __version__,
        "config": json.dumps(config, sort_keys=True, default=str),
    }


def record_provenance(writer: ChannelWriter, stage: str, config: dict, digest: str) -> None:
    writer.add_metadata(STAGE_METADATA, provenance(stage, config, digest))


def stamp_folder(folder: pathlib.Path, stage: str, config: dict, digest: str) -> None:
    """The stage's stamp in the output folder `folder` (complete but for it): fingerprint, config, and the size and
    hash of each weight file."""
    stamp = {"stage": stage, "fingerprint": digest, "version": __version__, "config": config}
    stamp["files"] = file_digests(folder)
    (folder / FOLDER_STAMP).write_text(json.dumps(stamp, indent=2, default=str))


def folder_up_to_date(folder: pathlib.Path, digest: str) -> bool:
    """Whether `folder` holds the output of `digest`, whole: every weight file as its stamp recorded it (a damaged
    one is named, and the folder is then written again)."""
    try:
        stamp = read_stamp(folder)
    except InputError:
        return False
    if stamp is None or stamp.get("fingerprint") != digest:
        return False
    for name, what in changed_files(folder, stamp):
        report(
            str(stamp.get("stage", "swam")),
            f"{folder / name} {what} since {folder} was written (size or hash): writing it again",
        )
        return False
    return True


def log_stage(run_dir: pathlib.Path, row: dict) -> None:
    """Appends `row` to the folder's STAGE_LOG in one write (several processes may append at once: torchrun's
    ranks); a folder that is not there or not writable is left alone."""
    if not pathlib.Path(run_dir).is_dir():
        return
    line = (json.dumps(row, sort_keys=True) + "\n").encode()
    try:
        descriptor = os.open(pathlib.Path(run_dir) / STAGE_LOG, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    except OSError:
        return
    try:
        os.write(descriptor, line)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def stage_log_rows(run_dir: pathlib.Path) -> list[dict]:
    """Every run of a stage in the folder's STAGE_LOG (rank 0's under torchrun), oldest first."""
    try:
        lines = (pathlib.Path(run_dir) / STAGE_LOG).read_text().splitlines()
    except OSError:
        return []
    rows = []
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue  # a line cut short by a full disk: the others stand
        if isinstance(row, dict) and row.get("rank", 0) == 0 and "stage" in row:
            rows.append(row)
    return rows


def stage_log(run_dir: pathlib.Path) -> dict[str, dict]:
    """The latest run of each stage in the folder's STAGE_LOG (rank 0's under torchrun), by stage."""
    return {row["stage"]: row for row in stage_log_rows(run_dir)}
