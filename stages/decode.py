"""swam decode: a dataset folder in the NWM/GNM layout, raw robot logs (--logs) or a LeRobot dataset (--lerobot)
-> 01_decoded.mcap.

Channels: /episode, /segments, /camera/image (JPEG bytes passed through), /camera/depth (where the
dataset ships depth), /camera/calibration (where it states intrinsics), /robot/pose, /tf.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

from tqdm import tqdm

from stages.decode_arguments import add_arguments  # noqa: F401  (the stage's command line)
from stages.progress import Warnings, report
from stages.run_folder import DECODED, fingerprint, record_provenance, up_to_date
from swam_pipeline.datasets.gnm import QUERY_SPLITS, SPLITS, GnmDataset
from swam_pipeline.datasets.lerobot import LeRobotFolder, LeRobotOptions
from swam_pipeline.datasets.logs import LogDataset, LogOptions
from swam_pipeline.datasets.specs import dataset_spec
from swam_pipeline.decode import Timeline, decode_trajectory, gather_sources
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelWriter

NAME = "decode"


def _spacing(name: str, data_dir: pathlib.Path, given: float | None) -> float | None:
    """--spacing, else the embedded world's own metres per waypoint unit (its style's, in world.json)."""
    if given is not None or name != "synthetic" or not (data_dir / "world.json").is_file():
        return given
    from swam_pipeline.world.layout import read_manifest

    return read_manifest(data_dir).world.waypoint_spacing_m


def _folder_sources(args: argparse.Namespace) -> list[tuple]:
    """(spec, data_dir, dataset) of each --data-dir (one: data/<data> when none is given)."""
    entries = args.data_dir or [(None, pathlib.Path("data") / args.data)]
    sources = []
    for name, data_dir in entries:
        name = name or args.data
        spec = dataset_spec(name, _spacing(name, data_dir, args.spacing))
        sources.append((spec, data_dir, GnmDataset(spec, data_dir, args.splits)))
    return sources


def _single_source_config(args, spec, key: str, path: pathlib.Path, options_key: str, options) -> dict:
    """The configuration (and so the fingerprint) of a run decoded from raw logs or a LeRobot folder."""
    return {
        "dataset": spec.name,
        "spacing": spec.metric_waypoint_spacing,
        "queries": args.queries,
        **({"horizons": list(args.horizons)} if args.horizons else {}),
        "splits": SPLITS,
        key: str(path.resolve()),
        options_key: dataclasses.asdict(options),
    }


def run(args: argparse.Namespace) -> int:
    run_dir = args.run_dir or pathlib.Path("runs") / args.data
    output = run_dir / DECODED
    warnings = Warnings(NAME)
    if args.logs and args.lerobot:
        raise InputError("--lerobot", "give raw logs (--logs) or a LeRobot dataset (--lerobot), not both")
    if args.lerobot:
        spec = dataset_spec(args.data, args.spacing)
        lerobot_options = LeRobotOptions(args.camera, args.pose, args.velocity, args.depth_feature)
        config = _single_source_config(args, spec, "lerobot", args.lerobot, "lerobot_options", lerobot_options)
        inputs = [args.lerobot]
    elif args.logs:
        spec = dataset_spec(args.data, args.spacing)
        options = LogOptions(
            tuple(args.image_topic or ()),
            tuple(args.odom_topic or ()),
            args.yaw_offset,
            spec.rate_hz,
            args.image_size,
            args.max_skew,
            not args.keep_backward,
        )
        config = _single_source_config(args, spec, "logs", args.logs, "log_options", options)
        inputs = [args.logs]
    else:
        sources = _folder_sources(args)
        described = [
            {"dataset": spec.name, "spacing": spec.metric_waypoint_spacing, "data_dir": str(data_dir.resolve())}
            for spec, data_dir, _ in sources
        ]
        # one folder keeps the configuration (and so the fingerprint) decode had before it took several
        config = {
            **(described[0] if len(sources) == 1 else {"sources": described}),
            "queries": args.queries,
            **({"horizons": list(args.horizons)} if args.horizons else {}),
            "splits": SPLITS,
        }
        inputs = []
        for _, data_dir, dataset in sources:
            inputs += [data_dir] + (
                [dataset.splits_dir] if dataset.splits_dir and not dataset.splits_dir.is_relative_to(data_dir) else []
            )
    digest = fingerprint(NAME, config, inputs)
    if not args.force and up_to_date(output, digest):
        report(NAME, f"{output} is up to date")
        return 0
    if args.logs:
        dataset = LogDataset(
            spec,
            args.logs,
            options,
            warn=warnings.warn,
            progress=lambda logs: tqdm(logs, desc="decode: logs", unit="log"),
            scratch_dir=run_dir,
        )
        report(NAME, f"{args.logs}: {dataset.tally.describe()}")
        sources = [(spec, args.logs, dataset)]
    if args.lerobot:
        folder = LeRobotFolder(
            args.lerobot,
            spec,
            lerobot_options,
            warn=warnings.warn,
            progress=lambda episodes: tqdm(episodes, desc="decode: episodes", unit="episode"),
            scratch_dir=run_dir,
        )
        report(
            NAME,
            f"{args.lerobot} (LeRobot {folder.info.version}, {folder.info.fps:g} fps, every "
            f"{folder.stride} frame(s): {folder.rate_hz:g} Hz): {folder.tally.describe()}",
        )
        sources = folder.sources

    gathered = gather_sources(sources, args.queries, args.horizons, warnings.warn, lambda text: report(NAME, text))
    timeline = Timeline(sources[0][0].rate_hz)
    totals = {"episodes": 0, "frames": 0, "segments": 0, **{f"{split} queries": 0 for split in QUERY_SPLITS}}
    total_frames = sum(gathered.lengths.values())
    with tqdm(total=total_frames, desc="decode", unit="frame") as progress, ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for name in gathered.lengths:
            spec, _, intrinsics = gathered.source_of[name]
            decoded = decode_trajectory(
                name,
                gathered.load(name),
                spec,
                intrinsics,
                gathered.split_of[name],
                gathered.queries_by_trajectory.get(name, []),
                timeline,
                totals["episodes"],
                writer.write,
                warnings.warn,
                lambda: progress.update(1),
            )
            if decoded is None:
                continue
            totals["episodes"] += 1
            totals["frames"] += decoded.frames
            totals["segments"] += decoded.segments
            for split, count in decoded.queries.items():
                totals[f"{split} queries"] += count
    split_counts, query_sources = gathered.split_counts, gathered.query_sources
    splits = ", ".join(f"{split_counts[split]} {split}" for split in SPLITS)
    queries_text = ", ".join(f"{totals[f'{split} queries']} {split} queries" for split in QUERY_SPLITS)
    report(
        NAME,
        f"wrote {output}: {totals['episodes']} episodes ({splits}), {totals['frames']} frames, {totals['segments']} "
        f"training segments, "
        f"{queries_text} ({'; '.join(query_sources)}); {warnings.summary()}",
    )
    return 0
