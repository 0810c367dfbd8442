"""Turning one trajectory of a dataset folder into validated frames on the pipeline's timeline.

Datasets in the NWM layout carry no timestamps, so frames get them: frame i of an episode is at
episode_start + i / rate, and episodes are laid end to end with a gap, so one file can be scrubbed
through in Foxglove and a message's time says which episode it belongs to.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import Iterator

import cv2
import numpy as np

from swam_pipeline.datasets.gnm import Trajectory
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import NS_PER_S, seconds_to_ns
from swam_pipeline.messages import ImageError, image_dimensions, image_format, read_image

TIMELINE_START_NS = NS_PER_S  # not 0: Foxglove and mcapcheck treat a zero stamp as unset
EPISODE_GAP_NS = NS_PER_S
DEPTH_PNG_SCALE = 1000.0  # uint16 millimetres
UNUSABLE_POSE = "position or yaw not finite, or too far from the trajectory's others to be the robot's"


@dataclass
class Frame:
    index: int
    time_ns: int
    image: bytes
    format: str
    width: int
    height: int
    depth: np.ndarray | None  # float32 metres, +inf where nothing was hit


@dataclass
class FrameFault:
    index: int
    where: str
    fault: str

    def __str__(self) -> str:
        return f"{self.where}: {self.fault}"


class Timeline:
    """Hands out non-overlapping time ranges to consecutive episodes."""

    def __init__(self, rate_hz: float):
        self.period_ns = seconds_to_ns(1.0 / rate_hz)
        self._next_ns = TIMELINE_START_NS

    def place(self, num_frames: int) -> tuple[int, int]:
        """(start, end) times of the first and last frame of the next episode."""
        start = self._next_ns
        end = start + (num_frames - 1) * self.period_ns
        self._next_ns = end + EPISODE_GAP_NS
        return start, end

    def frame_time(self, start_ns: int, index: int) -> int:
        return start_ns + index * self.period_ns


def read_image_file(path: pathlib.Path) -> tuple[bytes, str, int, int]:
    """The file's bytes unchanged, its format and size; InputError when it is not a whole, acceptable image
    (read_image)."""
    try:
        data = path.read_bytes()
    except OSError as error:
        raise InputError(path, f"cannot read image ({error.strerror or error})") from None
    try:
        rgb = read_image(data)
    except ImageError as error:
        raise InputError(path, str(error)) from None
    return data, image_format(data), rgb.shape[1], rgb.shape[0]


def read_depth_png(path: pathlib.Path) -> np.ndarray:
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        raise InputError(path, "expected a single-channel 16-bit PNG depth map (millimetres)")
    depth = raw.astype(np.float32) / DEPTH_PNG_SCALE
    depth[raw == 0] = np.inf
    return depth


def write_depth_png(path: pathlib.Path, depth: np.ndarray) -> None:
    """Metric depth -> uint16 millimetres; no return (inf) and anything beyond 65.5 m become 0."""
    millimetres = np.where(np.isfinite(depth), np.round(depth * DEPTH_PNG_SCALE), 0)
    millimetres[millimetres > np.iinfo(np.uint16).max] = 0
    if not cv2.imwrite(str(path), millimetres.astype(np.uint16)):
        raise OSError(f"cannot write {path}")


def read_frames(trajectory: Trajectory, start_ns: int, timeline: Timeline) -> Iterator[Frame | FrameFault]:
    """Every frame of the trajectory, or the fault that makes it unusable (the frame is then skipped)."""
    bad_poses = set(trajectory.bad_poses)
    if trajectory.jpeg_frames is not None:
        depth_frames = trajectory.depth_frames
        for index, data in enumerate(trajectory.jpeg_frames):
            where = f"{trajectory.folder} sample {index} of {trajectory.name}"
            size = trajectory.frame_size or (None if data is None else image_dimensions(data))
            depth = None if depth_frames is None or index in bad_poses else depth_frames[index]
            if index in bad_poses:
                yield FrameFault(index, where, f"{trajectory.pose_source}: {UNUSABLE_POSE}")
            elif data is None or size is None:
                yield FrameFault(index, where, "undecodable image")
            elif depth_frames is not None and depth is None:
                yield FrameFault(index, where, "missing or unreadable depth map")
            elif depth is not None and depth.shape != (size[1], size[0]):
                yield FrameFault(
                    index, where, f"depth is {depth.shape[1]}x{depth.shape[0]}, image is {size[0]}x{size[1]}"
                )
            else:
                yield Frame(index, timeline.frame_time(start_ns, index), data, image_format(data), *size, depth)
        return
    pkl = trajectory.folder / "traj_data.pkl"
    for index, image_path in enumerate(trajectory.image_paths):
        if index in bad_poses:
            yield FrameFault(index, f"{pkl} frame {index}", UNUSABLE_POSE)
            continue
        if image_path is None:
            yield FrameFault(index, str(trajectory.folder / f"{index}.jpg"), "missing image")
            continue
        try:
            data, fmt, width, height = read_image_file(image_path)
            depth = None
            if trajectory.depth_paths is not None:
                depth_path = trajectory.depth_paths[index]
                if depth_path is None:
                    raise InputError(trajectory.folder / "depth" / f"{index}.png", "missing depth map")
                depth = read_depth_png(depth_path)
                if depth.shape != (height, width):
                    raise InputError(
                        depth_path, f"depth is {depth.shape[1]}x{depth.shape[0]}, image is {width}x{height}"
                    )
        except InputError as error:
            yield FrameFault(index, error.where, error.fault)
            continue
        yield Frame(index, timeline.frame_time(start_ns, index), data, fmt, width, height, depth)


def valid_starts(num_frames: int, skipped: set[int], horizon: int) -> list[int]:
    """Start frames k whose segment k ..= k + horizon has no skipped frame."""
    return [k for k in range(num_frames - horizon) if not any(i in skipped for i in range(k, k + horizon + 1))]
