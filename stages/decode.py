"""swam decode: a dataset folder in the NWM/GNM layout, or raw robot logs (--logs), -> 01_decoded.mcap.

Channels: /episode, /segments, /camera/image (JPEG bytes passed through), /camera/depth (where the
dataset ships depth), /camera/calibration (where it states intrinsics), /robot/pose, /tf.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

from tqdm import tqdm

from stages.arguments import finite_float, non_negative_int, positive_float
from stages.progress import Warnings, report
from stages.run_folder import DECODED, fingerprint, record_provenance, up_to_date
from swam_pipeline.datasets.actions import HORIZON, HORIZONS
from swam_pipeline.datasets.gnm import DEFAULT_QUERY_COUNT, QUERY_SPLITS, SPLITS, GnmDataset
from swam_pipeline.datasets.logs import LogDataset, LogOptions
from swam_pipeline.datasets.specs import dataset_spec
from swam_pipeline.decode import Timeline, decode_trajectory, gather_sources
from swam_pipeline.mcap_io import ChannelWriter

NAME = "decode"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        default="synthetic",
        help="dataset name (recon, scand, tartan_drive, sacson, go_stanford, synthetic, or your own)",
    )
    parser.add_argument(
        "--data-dir",
        action="append",
        type=_source,
        metavar="[NAME=]DIR",
        help="dataset folder (default: data/<data>); repeat to decode several datasets into one run, as NWM trains "
        "on several: NAME= gives a folder its dataset name (default --data), and each keeps its own waypoint spacing",
    )
    parser.add_argument(
        "--splits",
        type=pathlib.Path,
        help="folder holding <data>/{train,test}/traj_names.txt (default: <data-dir>/data_splits, then "
        "<data-dir>/../data_splits)",
    )
    parser.add_argument(
        "--spacing",
        type=positive_float,
        help="metres per waypoint unit (required for datasets the pipeline does not know)",
    )
    parser.add_argument(
        "--queries",
        type=non_negative_int,
        default=DEFAULT_QUERY_COUNT,
        help="planning queries to draw for val and for test when the dataset has no navigation_eval.pkl",
    )
    parser.add_argument(
        "--horizons",
        type=_horizons,
        default=(),
        metavar="H[,H...]",
        help="also draw --queries val and test queries with the goal H steps ahead, e.g. 16,32,64 (the long-horizon "
        "queries of `swam denoise --horizon H`, from the same trajectories; ids <trajectory>/<start>+<H>)",
    )
    logs = parser.add_argument_group(
        "raw logs", "read raw RECON HDF5 files, ROS 1 bags or ROS 2 bags (SQLite or MCAP) instead of the folder layout"
    )
    logs.add_argument(
        "--logs", type=pathlib.Path, help="a log file, a ROS 2 bag folder, or a folder searched for logs"
    )
    logs.add_argument(
        "--image-topic",
        action="append",
        help="camera topic, sensor_msgs Image or CompressedImage (repeat to try several; default: the dataset's "
        "preset)",
    )
    logs.add_argument(
        "--odom-topic",
        action="append",
        help="pose topic, nav_msgs/Odometry or geometry_msgs Pose(WithCovariance)Stamped (repeat to try several)",
    )
    logs.add_argument(
        "--yaw-offset",
        type=finite_float,
        help="radians added to the odometry yaw (default: the preset's; TartanDrive pi/2)",
    )
    logs.add_argument(
        "--image-size",
        type=_size,
        default=LogOptions.image_size,
        help="WIDTHxHEIGHT of the written frames after the 4:3 centre crop (default: 320x240, NWM's)",
    )
    logs.add_argument(
        "--max-skew",
        type=positive_float,
        default=LogOptions.max_skew_s,
        help="seconds an image and a pose may be apart and still be paired",
    )
    logs.add_argument(
        "--keep-backward", action="store_true", help="do not cut trajectories where the robot stops or reverses"
    )
    parser.add_argument("--run-dir", type=pathlib.Path, default=None, help="output folder (default: runs/<data>)")
    parser.add_argument("--force", action="store_true", help="re-run even when the output is up to date")


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
        if width > 0 and height > 0:
            return width, height
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 320x240, got {text!r}")


def _source(text: str) -> tuple[str | None, pathlib.Path]:
    """--data-dir [NAME=]DIR."""
    name, equals, folder = text.partition("=")
    if equals and name.isidentifier():
        return name, pathlib.Path(folder)
    return None, pathlib.Path(text)


def _spacing(name: str, data_dir: pathlib.Path, given: float | None) -> float | None:
    """--spacing, else the embedded world's own metres per waypoint unit (its style's, in world.json)."""
    if given is not None or name != "synthetic" or not (data_dir / "world.json").is_file():
        return given
    from swam_pipeline.world.layout import read_manifest

    return read_manifest(data_dir).world.waypoint_spacing_m


def _horizons(text: str) -> tuple[int, ...]:
    try:
        horizons = sorted({int(v) for v in text.split(",")})
    except ValueError:
        horizons = []
    longer = [h for h in HORIZONS if h != HORIZON]
    if not horizons or any(h not in longer for h in horizons):
        raise argparse.ArgumentTypeError(f"expected horizons among {','.join(map(str, longer))}, not {text!r}")
    return tuple(horizons)


def _folder_sources(args: argparse.Namespace) -> list[tuple]:
    """(spec, data_dir, dataset) of each --data-dir (one: data/<data> when none is given)."""
    entries = args.data_dir or [(None, pathlib.Path("data") / args.data)]
    sources = []
    for name, data_dir in entries:
        name = name or args.data
        spec = dataset_spec(name, _spacing(name, data_dir, args.spacing))
        sources.append((spec, data_dir, GnmDataset(spec, data_dir, args.splits)))
    return sources


def run(args: argparse.Namespace) -> int:
    run_dir = args.run_dir or pathlib.Path("runs") / args.data
    output = run_dir / DECODED
    warnings = Warnings(NAME)
    if args.logs:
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
        config = {
            "dataset": spec.name,
            "spacing": spec.metric_waypoint_spacing,
            "queries": args.queries,
            **({"horizons": list(args.horizons)} if args.horizons else {}),
            "splits": SPLITS,
            "logs": str(args.logs.resolve()),
            "log_options": dataclasses.asdict(options),
        }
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
        )
        report(NAME, f"{args.logs}: {dataset.tally.describe()}")
        sources = [(spec, args.logs, dataset)]

    gathered = gather_sources(sources, args.queries, args.horizons, warnings.warn, lambda text: report(NAME, text))
    timeline = Timeline(sources[0][0].rate_hz)
    totals = {"episodes": 0, "frames": 0, "segments": 0, **{f"{split} queries": 0 for split in QUERY_SPLITS}}
    total_frames = sum(t.num_frames for t in gathered.trajectories.values())
    with tqdm(total=total_frames, desc="decode", unit="frame") as progress, ChannelWriter(output) as writer:
        record_provenance(writer, NAME, config, digest)
        for name, trajectory in gathered.trajectories.items():
            spec, _, intrinsics = gathered.source_of[name]
            decoded = decode_trajectory(
                name,
                trajectory,
                spec,
                intrinsics,
                gathered.split_of[name],
                gathered.queries_by_trajectory.get(name, []),
                timeline,
                totals["episodes"],
                warnings.warn,
                lambda: progress.update(1),
            )
            if decoded is None:
                continue
            for channel, message, time_ns in decoded.messages:
                writer.write(channel, message, time_ns)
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
