"""Raw robot logs as a dataset: raw RECON HDF5 files, ROS 1 bags and ROS 2 bags (SQLite or MCAP).

Each log is processed as the reference code (visualnav-transformer) processes it: sampled at 4 Hz
(ROS bags), frames centre-cropped to 4:3 and resized, cut into trajectories of forward motion,
named `<log>_<i>`. The trajectories then take the same path as a dataset in the NWM/GNM folder
layout: the same deterministic train/test split, the same drawn planning queries.
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.datasets.gnm import SplitDataset, Trajectory, deterministic_split, unusable_poses
from swam_pipeline.datasets.logs.recon import read_recon_hdf5
from swam_pipeline.datasets.logs.ros import read_ros_log
from swam_pipeline.datasets.logs.sampling import SampledLog, forward_runs
from swam_pipeline.datasets.specs import DatasetSpec
from swam_pipeline.datasets.spool import Spool
from swam_pipeline.errors import InputError, MissingResourceError

LOG_HELP = (
    "expected raw RECON HDF5 files (*.h5, *.hdf5), ROS 1 bags (*.bag), ROS 2 bag folders (holding metadata.yaml) "
    "or ROS 2 bags stored as single MCAP files (*.mcap)"
)
HDF5_SUFFIXES = {".h5", ".hdf5"}
ROS_SUFFIXES = {".bag", ".mcap", ".db3"}
MIN_FRAMES = HORIZON + 1  # shorter trajectories hold no training segment and no planning query


@dataclass(frozen=True)
class LogOptions:
    """How raw logs are turned into trajectories; topics and yaw offset default to the dataset's preset."""

    image_topics: tuple[str, ...] = ()
    odometry_topics: tuple[str, ...] = ()
    yaw_offset: float | None = None
    rate_hz: float = 4.0
    image_size: tuple[int, int] = (320, 240)  # (width, height): NWM's processed frames
    max_skew_s: float = 0.25  # an image and a pose further apart than this are not paired
    cut_backward: bool = True


@dataclass
class LogTally:
    logs: int = 0
    skipped_logs: int = 0
    samples: int = 0
    unsynchronised: int = 0
    short_pieces: int = 0

    def describe(self) -> str:
        return (
            f"{self.logs} logs read ({self.skipped_logs} skipped), {self.samples} samples, "
            f"{self.unsynchronised} unsynchronised slots dropped, {self.short_pieces} pieces under {MIN_FRAMES} "
            f"frames dropped"
        )


def find_logs(path: pathlib.Path) -> list[pathlib.Path]:
    """The logs at `path`: the file or ROS 2 bag folder itself, or every log found under the folder, sorted."""
    path = pathlib.Path(path)
    if not path.exists():
        raise MissingResourceError(f"no logs at {path}: {LOG_HELP}")
    if path.is_file() or (path / "metadata.yaml").is_file():
        return [path]
    found = []
    for root, dirs, files in os.walk(path):
        root_path = pathlib.Path(root)
        bag_folders = [d for d in dirs if (root_path / d / "metadata.yaml").is_file()]
        found += [root_path / d for d in bag_folders]
        dirs[:] = sorted(d for d in dirs if d not in bag_folders and not d.startswith("."))
        found += [root_path / f for f in files if pathlib.Path(f).suffix.lower() in HDF5_SUFFIXES | {".bag", ".mcap"}]
    if not found:
        raise InputError(path, f"no logs found: {LOG_HELP}")
    return sorted(found)


def log_name(log: pathlib.Path, root: pathlib.Path) -> str:
    relative = log.relative_to(root) if log != root and log.is_relative_to(root) else pathlib.Path(log.name)
    return (
        "_".join(relative.with_suffix("").parts)
        if relative.suffix.lower() in HDF5_SUFFIXES | ROS_SUFFIXES
        else "_".join(relative.parts)
    )


class LogDataset(SplitDataset):
    def __init__(
        self,
        spec: DatasetSpec,
        path: str | pathlib.Path,
        options: LogOptions = LogOptions(),
        warn: Callable[[str], None] = lambda text: None,
        progress: Callable[[Iterable], Iterable] = lambda items: items,
        scratch_dir: pathlib.Path | None = None,
    ):
        """`scratch_dir`: where the frames wait on disk until they are written (the run folder; default $TMPDIR)."""
        self.spec, self.options, self.root = spec, options, pathlib.Path(path)
        self._spool = Spool(scratch_dir)
        self.logs = find_logs(self.root)
        self.tally = LogTally()
        self._trajectories: dict[str, Trajectory] = {}
        first_error = None
        for log in progress(self.logs):
            try:
                self._add(log, self._read(log))
            except InputError as error:
                if len(self.logs) == 1:
                    raise
                first_error = first_error or error
                self.tally.skipped_logs += 1
                warn(f"skipped log {error}")
        if not self._trajectories:
            if first_error is not None and self.tally.skipped_logs == len(self.logs):
                raise first_error
            raise InputError(
                self.root,
                f"no trajectory of at least {MIN_FRAMES} frames of forward motion in {len(self.logs)} log(s) "
                f"({self.tally.describe()})",
            )
        self._splits, self.split_note = deterministic_split(list(self._trajectories), spec.name)

    def _read(self, log: pathlib.Path) -> SampledLog:
        options = self.options
        if log.suffix.lower() in HDF5_SUFFIXES:
            return read_recon_hdf5(log, options.image_size, self._spool)
        preset = self.spec.log_topics
        image_topics = options.image_topics or (preset.images if preset else ())
        pose_topics = options.odometry_topics or (preset.odometry if preset else ())
        if not image_topics or not pose_topics:
            raise InputError(
                log, f"no topic preset for dataset '{self.spec.name}': give --image-topic and --odom-topic"
            )
        yaw_offset = options.yaw_offset if options.yaw_offset is not None else (preset.yaw_offset if preset else 0.0)
        return read_ros_log(
            log,
            image_topics,
            pose_topics,
            yaw_offset,
            options.rate_hz,
            options.max_skew_s,
            options.image_size,
            self._spool,
        )

    def _add(self, log: pathlib.Path, sampled: SampledLog) -> None:
        self.tally.logs += 1
        self.tally.samples += len(sampled)
        self.tally.unsynchronised += sampled.unsynchronised
        base = log_name(log, self.root)
        is_recon = log.suffix.lower() in HDF5_SUFFIXES
        if is_recon:
            pieces = [(0, len(sampled))]
        else:
            pieces = forward_runs(sampled, int(round(1e9 / self.options.rate_hz)), self.options.cut_backward)
        position, yaw = np.asarray(sampled.position, np.float64), np.asarray(sampled.yaw, np.float64)
        for i, (start, stop) in enumerate(pieces):
            if stop - start < MIN_FRAMES:
                self.tally.short_pieces += 1
                continue
            name = base if is_recon else f"{base}_{i}"
            piece_position, piece_yaw = position[start:stop], yaw[start:stop]
            bad = unusable_poses(piece_position, piece_yaw, self.spec.metric_waypoint_spacing)
            self._trajectories[name] = Trajectory(
                name,
                log,
                piece_position,
                piece_yaw,
                None,
                None,
                bad,
                jpeg_frames=sampled.jpeg_frames[start:stop],
                frame_size=self.options.image_size,
                pose_source="odometry",
            )

    def load(self, name: str) -> Trajectory:
        return self._trajectories[name]
