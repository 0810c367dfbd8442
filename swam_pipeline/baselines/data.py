"""Start and goal frames with their true waypoints, for the methods that plan from pixels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swam_pipeline import channels
from swam_pipeline.datasets.actions import deltas_to_waypoints, unnormalize_deltas
from swam_pipeline.datasets.splits import check_readable, selects
from swam_pipeline.frames import read_episode_frames
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.latents import segment_actions
from swam_pipeline.mcap_io import ChannelReader


@dataclass
class PlanningSet:
    """Segments of one kind (training segments or queries): frames are stored once, segments index them."""

    ids: list[str]
    start_ns: np.ndarray  # [S] log time of each start frame
    frames: np.ndarray  # [F, H, W, 3] uint8
    start_rows: np.ndarray  # [S] rows of `frames`
    goal_rows: np.ndarray  # [S]
    waypoints: np.ndarray  # [S, 8, 2] true waypoints, waypoint units, start frame
    spacing: np.ndarray  # [S] metres per waypoint unit
    segments: list = None  # swam.Segment of each
    frame_stamps: list[list[int]] = None  # log times of each segment's frames, start to goal

    def __len__(self) -> int:
        return len(self.ids)


def load_planning_set(
    decoded: ChannelReader, split: str, size: tuple[int, int], max_episodes: int | None = None
) -> PlanningSet:
    """Every segment of `split` ("train": training segments; "val", "test": queries) with its start and goal frames
    resized to `size`."""
    check_readable(split)
    by_episode: dict[str, list] = {}
    for record in decoded.messages([channels.SEGMENT.topic]):
        if selects(record.message, split):
            by_episode.setdefault(record.message.episode, []).append(record.message)
    episodes = [e for e in decoded.episodes() if e.name in by_episode]
    if max_episodes is not None and len(episodes) > max_episodes:
        episodes = [episodes[i] for i in np.linspace(0, len(episodes) - 1, max_episodes).round().astype(int)]
    ids, start_ns, frames, start_rows, goal_rows, waypoints, spacing, segments, stamps = (
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        [],
    )
    offset = 0
    for episode_frames in read_episode_frames(decoded, None, episodes):
        episode = episode_frames.episode
        frames.append(fit_to_size(episode_frames.rgb, size))
        for segment in by_episode[episode.name]:
            try:
                actions, _ = segment_actions(
                    episode_frames,
                    segment.start_index,
                    episode.metric_waypoint_spacing,
                    segment.goal_index - segment.start_index,
                )
                start, goal = episode_frames.index_of(segment.start_index), episode_frames.index_of(segment.goal_index)
            except KeyError:
                continue  # spans a skipped frame (decode already warned)
            ids.append(segment.id)
            segments.append(segment)
            stamps.append(
                [
                    int(episode_frames.times_ns[episode_frames.index_of(i)])
                    for i in range(segment.start_index, segment.goal_index + 1)
                ]
            )
            start_ns.append(int(episode_frames.times_ns[start]))
            start_rows.append(offset + start)
            goal_rows.append(offset + goal)
            waypoints.append(deltas_to_waypoints(unnormalize_deltas(actions)))
            spacing.append(episode.metric_waypoint_spacing)
        offset += len(episode_frames.rgb)
    empty = np.zeros((0, *size, 3), np.uint8)
    return PlanningSet(
        ids,
        np.array(start_ns, np.int64),
        np.concatenate(frames) if frames else empty,
        np.array(start_rows, np.int64),
        np.array(goal_rows, np.int64),
        np.array(waypoints, np.float64).reshape(-1, 8, 2),
        np.array(spacing, np.float64),
        segments,
        stamps,
    )
