"""swam export-gnm: 01_decoded.mcap -> a dataset folder in the NWM/GNM layout, for users of the reference code.

Writes <out>/<trajectory>/{i}.jpg + traj_data.pkl (+ depth/{i}.png), <out>/camera.json when the run
has a calibration, and <out>/data_splits/<dataset>/{train,test}/traj_names.txt with the run's
evaluation queries as test/navigation_eval.pkl. `swam decode --data-dir <out>` reads it back to the same frames.
"""

from __future__ import annotations

import argparse
import pathlib

from tqdm import tqdm

from stages.progress import report
from stages.run_folder import DECODED, read_run_file
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder
from swam_pipeline.datasets.gnm_layout import write_camera_json, write_splits, write_trajectory
from swam_pipeline.datasets.splits import selects
from swam_pipeline.errors import InputError
from swam_pipeline.frames import RECORDED_TOPICS, recorded_frames, recorded_intrinsics


NAME = "export-gnm"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument(
        "--out", type=pathlib.Path, required=True, help="dataset folder to write (replaced if it exists)"
    )


def run(args: argparse.Namespace) -> int:
    decoded = read_run_file(args.run_dir / DECODED)
    episodes = decoded.episodes()
    if not episodes:
        raise InputError(args.run_dir / DECODED, "no /episode message: not written by swam decode")
    dataset = episodes[0].dataset
    queries = [
        (r.message.episode, r.message.start_index, r.message.goal_index - r.message.start_index)
        for r in decoded.messages([channels.SEGMENT.topic])
        if selects(r.message, "test")  # navigation_eval.pkl: the test split's 8-step queries (decode draws the rest)
    ]
    calibration = next((r.message for r in decoded.messages([channels.CAMERA_CALIBRATION.topic])), None)
    frames = 0
    with atomic_folder(args.out, "gnm dataset") as staging:
        for episode, records in tqdm(
            decoded.iter_episodes(RECORDED_TOPICS, episodes), total=len(episodes), desc="export-gnm", unit="traj"
        ):
            images, position, yaw, depth = recorded_frames(episode, records)
            write_trajectory(staging / episode.name, images, position, yaw, depth)
            frames += sum(image is not None for image in images)
        splits = {split: [e.name for e in episodes if e.split == split] for split in ("train", "test")}
        write_splits(staging, dataset, splits, queries)
        if calibration is not None:
            write_camera_json(staging, recorded_intrinsics(calibration))
    report(
        NAME,
        f"wrote {args.out}: {len(episodes)} trajectories ({len(splits['train'])} train, {len(splits['test'])} test), "
        f"{frames} frames, {len(queries)} evaluation queries in data_splits/{dataset}/test/navigation_eval.pkl",
    )
    return 0
