"""swam depth: 01_decoded.mcap -> 02_depth.mcap, the depth of every frame from the chosen backend.

Channels: /depth/image (normalised inverse depth, RawImage 32FC1) and /depth/preview (colour-mapped
JPEG), each stamped like the camera frame it belongs to.
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np
from tqdm import tqdm

from stages.arguments import add_device_argument, positive_int
from stages.progress import Warnings, report
from stages.run_folder import DECODED, DEPTH, DEPTH_MODEL, read_run_file, record_provenance
from stages.shards import Shard, ShardedOutput, add_shard_argument
from swam_pipeline import channels
from swam_pipeline.depth import BACKENDS, NORMALIZATION, colorize, load_backend
from swam_pipeline.depth.dataset import NO_SHIPPED_DEPTH
from swam_pipeline.errors import MissingResourceError
from swam_pipeline.mcap_io import ChannelWriter
from swam_pipeline.messages import compressed_image, decode_image, depth_array, depth_image, encode_jpeg

NAME = "depth"
DEFAULT_WEIGHTS = {"depth-anything-3": "models/depth-anything-3", "depth-anything-v2": "models/depth-anything-v2"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument(
        "--backend",
        choices=sorted(BACKENDS),
        help="default: learned when the run has a depth_model/ (swam fit-depth), else depth-anything-3; dataset: the "
        "dataset's own depth (an oracle)",
    )
    parser.add_argument(
        "--weights",
        type=pathlib.Path,
        help="local model folder (default: <run-dir>/depth_model for learned, models/<backend> otherwise)",
    )
    parser.add_argument("--batch-size", type=positive_int, default=16)
    add_device_argument(parser)
    add_shard_argument(parser)
    parser.add_argument("--force", action="store_true")


def run(args: argparse.Namespace) -> int:
    source = args.run_dir / DECODED
    reader = read_run_file(source)
    episodes = reader.episodes()
    backend_name = args.backend or ("learned" if (args.run_dir / DEPTH_MODEL).is_dir() else "depth-anything-3")
    default_weights = {**DEFAULT_WEIGHTS, "learned": args.run_dir / DEPTH_MODEL}
    weights = args.weights or (
        pathlib.Path(default_weights[backend_name]) if backend_name in default_weights else None
    )
    shard = Shard.parse(args.shard)
    config = {
        "backend": backend_name,
        "weights": str(weights.resolve()) if weights else None,
        "normalization": NORMALIZATION,
    }
    out = ShardedOutput(shard, args.run_dir / DEPTH, NAME, config, [source] + ([weights] if weights else []))
    if not args.force and out.whole_up_to_date():
        report(NAME, f"{out.final} is up to date")
        return 0
    if args.force or not out.part_up_to_date():
        _label(args, reader, episodes, shard, out, backend_name, weights, source)
    out.finish(episodes)
    return 0


def _label(args, reader, episodes, shard, out, backend_name: str, weights, source) -> None:
    output, config, digest = out.path, out.config, out.digest
    backend = load_backend(backend_name, weights, shard.device(args.device))

    topics = [channels.CAMERA_IMAGE.topic] + ([channels.CAMERA_DEPTH.topic] if backend.uses_shipped_depth else [])
    owned = [e for e in episodes if shard.owns(e.index)]
    lacking = [e.name for e in owned if not e.has_depth]
    if backend.uses_shipped_depth and lacking:
        raise MissingResourceError(
            f"{source}: episode {lacking[0]}{f' and {len(lacking) - 1} more' if len(lacking) > 1 else ''}: "
            f"{NO_SHIPPED_DEPTH}"
        )
    warnings = Warnings(NAME)
    written = 0
    with (
        tqdm(
            total=sum(e.num_frames - len(e.skipped_frames) for e in owned),
            desc=f"depth ({backend_name})",
            unit="frame",
        ) as progress,
        ChannelWriter(output) as writer,
    ):
        record_provenance(writer, NAME, config, digest)
        writer.add_metadata(
            "swam.depth",
            {
                "backend": backend_name,
                "kind": backend.kind,
                "normalization": NORMALIZATION,
                "weights": str(weights.resolve()) if weights else "",
            },
        )
        batch: list[tuple[int, np.ndarray, np.ndarray | None]] = []

        def flush() -> None:
            nonlocal written
            if not batch:
                return
            rgb = np.stack([b[1] for b in batch])
            shipped = np.stack([b[2] for b in batch]) if backend.uses_shipped_depth else None
            for (time_ns, _, _), normalized in zip(batch, backend.estimate(rgb, shipped)):
                writer.write(channels.DEPTH_IMAGE, depth_image(time_ns, channels.CAMERA_FRAME, normalized), time_ns)
                writer.write(
                    channels.DEPTH_PREVIEW,
                    compressed_image(time_ns, channels.CAMERA_FRAME, encode_jpeg(colorize(normalized), 90), "jpeg"),
                    time_ns,
                )
            written += len(batch)
            progress.update(len(batch))
            batch.clear()

        for episode, records in reader.iter_episodes(topics, owned):
            shipped = {r.log_time_ns: depth_array(r.message) for r in records.get(channels.CAMERA_DEPTH.topic, [])}
            for record in records[channels.CAMERA_IMAGE.topic]:
                rgb = decode_image(record.message.data)
                if rgb is None or (backend.uses_shipped_depth and record.log_time_ns not in shipped):
                    warnings.warn(
                        f"{source} {channels.CAMERA_IMAGE.topic} at {record.log_time_ns} ns ({episode.name}): "
                        f"{'undecodable image' if rgb is None else 'no shipped depth'}; frame skipped"
                    )
                    progress.update(1)
                    continue
                if batch and batch[0][1].shape != rgb.shape:
                    flush()
                batch.append((record.log_time_ns, rgb, shipped.get(record.log_time_ns)))
                if len(batch) >= args.batch_size:
                    flush()
        flush()
    report(
        NAME,
        f"wrote {output}: {written} depth frames from {len(owned)} episodes with {backend_name}; {warnings.summary()}",
    )
