"""An episode's frames as arrays, gathered from the decoded and depth channels."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from swam_pipeline import channels
from swam_pipeline.datasets.actions import segment_waypoints
from swam_pipeline.datasets.gnm import CameraIntrinsics
from swam_pipeline.datasets.splits import check_readable
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.messages import decode_image, depth_array, planar_position_yaw


@dataclass
class EpisodeFrames:
    episode: object  # swam.Episode
    indices: np.ndarray  # [T'] frame index of each usable frame (skipped frames are absent)
    times_ns: np.ndarray  # [T']
    rgb: np.ndarray  # [T', H, W, 3] uint8
    depth: np.ndarray | None  # [T', H, W] float32 normalised inverse depth, when a depth reader is given
    position: np.ndarray  # [T', 2] metres, world frame
    yaw: np.ndarray  # [T']

    def index_of(self, frame: int) -> int:
        """The row of frame index `frame`; KeyError when that frame was skipped or is past the episode's end."""
        return self._rows[frame]

    @functools.cached_property
    def _rows(self) -> dict[int, int]:
        rows: dict[int, int] = {}
        for row, index in enumerate(self.indices.tolist()):
            rows.setdefault(index, row)
        return rows


def frame_index(episode, time_ns: int) -> int:
    return int(round((time_ns - from_timestamp(episode.start)) * episode.rate_hz / 1e9))


RECORDED_TOPICS = (channels.CAMERA_IMAGE.topic, channels.ROBOT_POSE.topic, channels.CAMERA_DEPTH.topic)


def recorded_intrinsics(calibration) -> CameraIntrinsics | None:
    """The pinhole intrinsics a foxglove.CameraCalibration of decode holds (None for None)."""
    if calibration is None:
        return None
    k = calibration.K
    return CameraIntrinsics(calibration.width, calibration.height, k[0], k[4], k[2], k[5])


def recorded_frames(episode, records: dict) -> tuple[list, np.ndarray, np.ndarray, list | None]:
    """An episode's frames as decode recorded them, from `records` of RECORDED_TOPICS (ChannelReader.iter_episodes):
    (image bytes and format, or None for a skipped frame; position [T, 2] and yaw [T], NaN where skipped; metric
    depth maps, or None without depth)."""
    images = [None] * episode.num_frames
    position = np.full((episode.num_frames, 2), np.nan)
    yaw = np.full(episode.num_frames, np.nan)
    depth = [None] * episode.num_frames if episode.has_depth else None
    for record in records[channels.CAMERA_IMAGE.topic]:
        images[frame_index(episode, record.log_time_ns)] = (bytes(record.message.data), record.message.format)
    poses = records[channels.ROBOT_POSE.topic]
    if poses:
        posed = [frame_index(episode, r.log_time_ns) for r in poses]
        position[posed], yaw[posed] = planar_position_yaw([r.message.pose for r in poses])
    for record in records[channels.CAMERA_DEPTH.topic] if depth is not None else ():
        depth[frame_index(episode, record.log_time_ns)] = depth_array(record.message)
    return images, position, yaw, depth


def read_episode_frames(
    decoded: ChannelReader, depth: ChannelReader | None, episodes, with_segments: bool = False
) -> Iterator[EpisodeFrames]:
    """EpisodeFrames for each of `episodes`, streaming one episode at a time; with `with_segments`, (EpisodeFrames,
    the episode's swam.Segment messages) read in the same pass."""
    topics = [channels.CAMERA_IMAGE.topic, channels.ROBOT_POSE.topic] + (
        [channels.SEGMENT.topic] if with_segments else []
    )
    depth_episodes = depth.iter_episodes([channels.DEPTH_IMAGE.topic], episodes) if depth is not None else None
    for episode, records in decoded.iter_episodes(topics, episodes):
        check_readable(episode.split or "train")
        images = records[channels.CAMERA_IMAGE.topic]
        poses = {r.log_time_ns: r.message.pose for r in records[channels.ROBOT_POSE.topic]}
        depth_by_time = {}
        if depth_episodes is not None:
            _, depth_records = next(depth_episodes)
            depth_by_time = {r.log_time_ns: depth_array(r.message) for r in depth_records[channels.DEPTH_IMAGE.topic]}
        kept, rgb, depth_maps = [], [], []
        for record in images:
            image = decode_image(record.message.data)
            if (
                image is None
                or record.log_time_ns not in poses
                or (depth is not None and record.log_time_ns not in depth_by_time)
            ):
                continue
            kept.append(record.log_time_ns)
            rgb.append(image)
            if depth is not None:
                depth_maps.append(depth_by_time[record.log_time_ns])
        if not kept:
            raise InputError(f"episode {episode.name}", "no frame has an image, a pose and a depth map")
        position, yaw = planar_position_yaw([poses[t] for t in kept])
        frames = EpisodeFrames(
            episode,
            np.array([frame_index(episode, t) for t in kept]),
            np.array(kept),
            np.stack(rgb),
            np.stack(depth_maps).astype(np.float32) if depth is not None else None,
            position,
            yaw,
        )
        yield (frames, [r.message for r in records[channels.SEGMENT.topic]]) if with_segments else frames


def segment_poses(decoded: ChannelReader, episode, segment) -> list:
    """The robot's foxglove Poses from the segment's start frame to its goal frame, read from the decoded channels."""
    period = int(round(1e9 / episode.rate_hz))
    start_ns = from_timestamp(episode.start) + segment.start_index * period
    end_ns = start_ns + (segment.goal_index - segment.start_index) * period
    return [r.message.pose for r in decoded.messages([channels.ROBOT_POSE.topic], start_ns, end_ns)]


def mean_training_path(decoded: ChannelReader, horizon: int) -> np.ndarray | None:
    """[horizon, 2] the mean over every start of every training episode of its true `horizon` waypoints (waypoint
    units, start frame): the mean path at a longer horizon, from the decoded poses (None: no training episode is that
    long)."""
    check_readable("train")
    total, count = np.zeros((horizon, 2)), 0
    episodes = [
        e for e in decoded.episodes() if e.split == "train" and e.num_frames > horizon and not e.skipped_frames
    ]
    for episode, records in decoded.iter_episodes([channels.ROBOT_POSE.topic], episodes):
        poses = [r.message.pose for r in records[channels.ROBOT_POSE.topic]]
        position, yaw = planar_position_yaw(poses)
        spacing = episode.metric_waypoint_spacing
        for start in range(len(poses) - horizon):
            total += segment_waypoints(position, yaw, start, horizon, spacing)
            count += 1
    return total / count if count else None


def true_path(poses: list, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions [N, 2] and yaws [N] in the world, the N - 1 waypoints after the first pose in its frame, in
    waypoint units)."""
    position, yaw = planar_position_yaw(poses)
    return position, yaw, segment_waypoints(position, yaw, 0, len(poses) - 1, spacing)


def frames_at(reader: ChannelReader, channel, stamps: list[int]) -> np.ndarray:
    """The image channel's frames at `stamps` (RGB [N, H, W, 3] uint8, or depth [N, H, W]), read in one pass over
    their time range."""
    by_time = {r.log_time_ns: r.message for r in reader.messages([channel.topic], min(stamps), max(stamps))}
    missing = [t for t in stamps if t not in by_time]
    if missing:
        raise InputError(reader.paths[0], f"no {channel.topic} message at {missing[0]} ns")
    decode = decode_image if channel.message_type.DESCRIPTOR.full_name == "foxglove.CompressedImage" else None
    frames = [decode(by_time[t].data) if decode else depth_array(by_time[t]) for t in stamps]
    if decode and any(frame is None for frame in frames):
        raise InputError(
            reader.paths[0],
            f"an undecodable {channel.topic} image at {stamps[[f is None for f in frames].index(True)]} ns",
        )
    return np.stack(frames)


def read_true_depth_frames(decoded: ChannelReader, episodes) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(RGB [T, H, W, 3] uint8, metric depth [T, H, W]) of the frames of each episode that have both, from the
    dataset's own depth (/camera/depth of the decoded file)."""
    for episode, records in decoded.iter_episodes(
        [channels.CAMERA_IMAGE.topic, channels.CAMERA_DEPTH.topic], episodes
    ):
        check_readable(episode.split or "train")
        depth = {r.log_time_ns: r.message for r in records[channels.CAMERA_DEPTH.topic]}
        rgb, metric = [], []
        for record in records[channels.CAMERA_IMAGE.topic]:
            image = decode_image(record.message.data)
            if image is not None and record.log_time_ns in depth:
                rgb.append(image)
                metric.append(depth_array(depth[record.log_time_ns]))
        if rgb:
            yield np.stack(rgb), np.stack(metric).astype(np.float32)
