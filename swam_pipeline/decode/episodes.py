"""One trajectory as the channels of a decoded run: its episode, camera mount, calibration, training segments and
queries, and every frame's image, depth, pose and transform, in writing order."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator

from swam_pipeline import channels
from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.decode.frames import Frame, Timeline, read_frames, valid_starts
from swam_pipeline.mcap_io import to_timestamp
from swam_pipeline.messages import (
    OPTICAL_ROTATION,
    camera_calibration,
    compressed_image,
    depth_image,
    frame_transform,
    pose_in_frame,
    yaw_quaternion,
)
from swam_pipeline.proto.swam.episode_pb2 import Episode, Segment

CAMERA_HEIGHT_M = 0.5  # where the camera frame is drawn in the 3D panel; the layout does not record it


@dataclass
class DecodedEpisode:
    """What a trajectory's messages count."""

    frames: int = 0
    segments: int = 0
    queries: dict = field(default_factory=dict)  # split -> queries written


def decode_trajectory(
    name: str,
    trajectory,
    spec,
    intrinsics,
    split: str,
    queries: list,
    timeline: Timeline,
    index: int,
    write: Callable[[object, object, int], None],
    warn: Callable[[str], None] = print,
    on_frame: Callable[[], None] = lambda: None,
) -> DecodedEpisode | None:
    """Writes the trajectory's messages, placed next on `timeline`, with write(channel, message, log time): each
    frame's as it is read (an episode of any length is never held in memory), then its episode, camera mount,
    calibration, training segments and queries. None (with a warning, nothing written) when none of its frames is
    usable. A frame that cannot be read, or whose size differs from the episode's first, is skipped with a warning,
    and so is a query that spans a skipped frame."""
    start_ns, end_ns = timeline.place(trajectory.num_frames)
    first, kept = None, set()
    for item in read_frames(trajectory, start_ns, timeline):
        if isinstance(item, Frame) and first is not None and (item.width, item.height) != (first.width, first.height):
            warn(
                f"skipped frame {item.index} of {trajectory.folder}: {item.width}x{item.height}, the episode's "
                f"frames are {first.width}x{first.height}"
            )
        elif isinstance(item, Frame):
            first = first or item
            kept.add(item.index)
            _write_frame(item, trajectory, write)
        else:
            warn(f"skipped frame: {item}")
        on_frame()
    if first is None:
        warn(f"skipped trajectory {trajectory.folder}: no usable frame")
        return None
    decoded = DecodedEpisode(frames=len(kept))
    skipped = sorted(set(range(trajectory.num_frames)) - kept)
    episode = Episode(
        timestamp=to_timestamp(start_ns),
        dataset=spec.name,
        name=name,
        split=split,
        num_frames=trajectory.num_frames,
        rate_hz=spec.rate_hz,
        metric_waypoint_spacing=spec.metric_waypoint_spacing,
        start=to_timestamp(start_ns),
        end=to_timestamp(end_ns),
        image_width=first.width,
        image_height=first.height,
        has_depth=trajectory.depth_paths is not None or trajectory.depth_frames is not None,
        skipped_frames=skipped,
        index=index,
    )
    write(channels.EPISODE, episode, start_ns)
    mount = frame_transform(
        start_ns, channels.BASE_FRAME, channels.CAMERA_FRAME, (0.0, 0.0, CAMERA_HEIGHT_M), OPTICAL_ROTATION
    )
    write(channels.TF, mount, start_ns)
    if intrinsics is not None:
        calibration = camera_calibration(
            start_ns,
            channels.CAMERA_FRAME,
            intrinsics.width,
            intrinsics.height,
            intrinsics.fx,
            intrinsics.fy,
            intrinsics.cx,
            intrinsics.cy,
        )
        write(channels.CAMERA_CALIBRATION, calibration, start_ns)
    for item in _segments(episode, trajectory, set(skipped), queries, timeline, start_ns, warn):
        write(*item)
        if item[1].kind == Segment.TRAIN:
            decoded.segments += 1
        else:
            decoded.queries[episode.split] = decoded.queries.get(episode.split, 0) + 1
    return decoded


def _write_frame(frame: Frame, trajectory, write) -> None:
    x, y = trajectory.position[frame.index]
    yaw = float(trajectory.yaw[frame.index])
    t = frame.time_ns
    write(channels.CAMERA_IMAGE, compressed_image(t, channels.CAMERA_FRAME, frame.image, frame.format), t)
    if frame.depth is not None:
        write(channels.CAMERA_DEPTH, depth_image(t, channels.CAMERA_FRAME, frame.depth), t)
    write(channels.ROBOT_POSE, pose_in_frame(t, channels.WORLD_FRAME, x, y, yaw), t)
    placed = frame_transform(t, channels.WORLD_FRAME, channels.BASE_FRAME, (x, y, 0.0), yaw_quaternion(yaw))
    write(channels.TF, placed, t)


def _segments(episode, trajectory, skipped: set[int], queries, timeline, start_ns, warn) -> Iterator[tuple]:
    """The training segments of a training episode (each start with HORIZON frames after it), then its queries."""
    if episode.split == "train":
        for k in valid_starts(trajectory.num_frames, skipped, HORIZON):
            time_ns = timeline.frame_time(start_ns, k)
            segment = Segment(
                timestamp=to_timestamp(time_ns),
                id=f"{episode.name}/{k}",
                kind=Segment.TRAIN,
                episode=episode.name,
                start_index=k,
                goal_index=k + HORIZON,
                split="train",
            )
            yield channels.SEGMENT, segment, time_ns
    for query in queries:
        if any(i in skipped for i in range(query.start_index, query.goal_index + 1)):
            warn(f"dropped evaluation query {query.id}: it spans a skipped frame")
            continue
        time_ns = timeline.frame_time(start_ns, query.start_index)
        segment = Segment(
            timestamp=to_timestamp(time_ns),
            id=query.id,
            kind=Segment.QUERY,
            episode=episode.name,
            start_index=query.start_index,
            goal_index=query.goal_index,
            split=episode.split,
        )
        yield channels.SEGMENT, segment, time_ns
