"""swam export-lerobot: 01_decoded.mcap -> a LeRobot dataset (codebase v3.0, or v2.1), for LeRobot's policies.

Writes observation.images.front (AV1 or H.264 video), observation.state (x, y, yaw), action (the step to the next
frame), observation.depth where the run has depth, meta/info.json, stats.json, tasks and episodes; each episode keeps
its run's name, split, spacing, camera and planning queries, so `swam decode --lerobot <out>` gives the run back.
"""

from __future__ import annotations

import argparse
import pathlib

from tqdm import tqdm

from stages.progress import Warnings, report
from stages.run_folder import DECODED, read_run_file
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.datasets.lerobot import VERSIONS, ExportEpisode, LeRobotWriter
from swam_pipeline.datasets.lerobot.video import CODECS, DEFAULT_CODEC
from swam_pipeline.errors import InputError
from swam_pipeline.frames import RECORDED_TOPICS, recorded_frames, recorded_intrinsics
from swam_pipeline.messages import ImageError, read_image
from swam_pipeline.proto.swam.episode_pb2 import Segment

NAME = "export-lerobot"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument(
        "--out", type=pathlib.Path, required=True, help="dataset folder to write (replaced if swam wrote it)"
    )
    parser.add_argument("--codec", choices=sorted(CODECS), default=DEFAULT_CODEC, help="video codec (LeRobot's: av1)")
    parser.add_argument(
        "--codebase-version", choices=VERSIONS, default="v3.0", help="v2.1 for LeRobot releases before 0.4"
    )


def run(args: argparse.Namespace) -> int:
    decoded = read_run_file(args.run_dir / DECODED)
    episodes = decoded.episodes()
    if not episodes:
        raise InputError(args.run_dir / DECODED, "no /episode message: not written by swam decode")
    queries: dict[str, list] = {}
    for record in decoded.messages([channels.SEGMENT.topic]):
        if record.message.kind == Segment.QUERY:
            queries.setdefault(record.message.episode, []).append(
                (record.message.start_index, record.message.goal_index)
            )
    warnings = Warnings(NAME)
    topics = [*RECORDED_TOPICS, channels.CAMERA_CALIBRATION.topic]
    with atomic_folder(args.out, "lerobot dataset") as staging:
        writer = LeRobotWriter(staging, episodes[0].rate_hz, args.codebase_version, args.codec)
        for episode, records in tqdm(
            decoded.iter_episodes(topics, episodes), total=len(episodes), desc=NAME, unit="traj"
        ):
            images, position, yaw, depth = recorded_frames(episode, records)
            frames = []
            for i, image in enumerate(images):
                try:
                    frames.append(None if image is None else read_image(image[0]))
                except ImageError as error:
                    warnings.warn(f"skipped frame {i} of {episode.name}: {error}")
                    frames.append(None)
            calibration = records[channels.CAMERA_CALIBRATION.topic]
            try:
                writer.add(
                    ExportEpisode(
                        episode.name,
                        frames,
                        position,
                        yaw,
                        depth,
                        episode.dataset,
                        episode.split,
                        episode.metric_waypoint_spacing,
                        sorted(queries.get(episode.name, [])),
                        recorded_intrinsics(calibration[0].message if calibration else None),
                    )
                )
            except ValueError as error:  # what one LeRobot dataset cannot hold (two frame sizes for one camera)
                raise InputError(args.run_dir / DECODED, f"cannot be one LeRobot dataset: {error}") from None
        info = writer.close()
    report(
        NAME,
        f"wrote {args.out}: LeRobot {info['codebase_version']}, {len(episodes)} trajectories as "
        f"{info['total_episodes']} episodes (a trajectory with skipped frames is several), "
        f"{info['total_frames']} frames at {info['fps']} fps ({args.codec}), "
        f"{sum(map(len, queries.values()))} planning queries; {warnings.summary()}",
    )
    return 0
