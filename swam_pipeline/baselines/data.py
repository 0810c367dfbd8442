"""Start and goal frames with their true waypoints, for the methods that plan from pixels."""

from __future__ import annotations

import array
from dataclasses import dataclass

import numpy as np

from swam_pipeline import channels
from swam_pipeline.arrays import (
    Protos,
    Ragged,
    RaggedBuilder,
    RowReader,
    RowWriter,
    Strings,
    StringsBuilder,
    scratch_file,
)
from swam_pipeline.datasets.actions import HORIZON, deltas_to_waypoints, rescaled_waypoints, unnormalize_deltas
from swam_pipeline.datasets.splits import check_readable, selects, spread
from swam_pipeline.depth.base import inverse_depth, normalize_inverse_depth
from swam_pipeline.frames import read_episode_frames
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.latents import segment_actions
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.proto.swam.episode_pb2 import Segment


@dataclass
class PlanningSet:
    """Segments of one kind (training segments or queries): frames are stored once (a training set's on disk, read by
    rows), segments index them; per-segment fields are arrays and sequences, never a Python object each."""

    ids: Strings
    start_ns: np.ndarray  # [S] log time of each start frame
    frames: np.ndarray | RowReader  # [F, H, W, 3] uint8
    start_rows: np.ndarray  # [S] rows of `frames`
    goal_rows: np.ndarray  # [S]
    waypoints: np.ndarray  # [S, 8, 2] true waypoints, waypoint units, start frame
    spacing: np.ndarray  # [S] metres per waypoint unit
    segments: Protos | None = None  # swam.Segment of each
    frame_stamps: Ragged | None = None  # log times of each segment's frames, start to goal
    first_rows: np.ndarray | None = None  # [S] row of the first frame of each segment's episode (its context)
    headings: np.ndarray | None = None  # [S, 8] each waypoint's heading in the start frame (radians), as recorded

    def __post_init__(self):
        if isinstance(self.ids, list):
            self.ids = Strings.from_list(self.ids)
        if isinstance(self.segments, list):
            self.segments = Protos.from_messages(self.segments, Segment)
        if isinstance(self.frame_stamps, list):
            self.frame_stamps = Ragged.from_list(self.frame_stamps, item="list", dtype=np.int64)

    def __len__(self) -> int:
        return len(self.ids)

    def images(self, row: int) -> tuple[np.ndarray, np.ndarray]:
        """([1, H, W, 3] start, [1, H, W, 3] goal) of the segment at `row`, as a policy's plan takes them."""
        return self.frames[self.start_rows[row : row + 1]], self.frames[self.goal_rows[row : row + 1]]

    def subset(self, rows) -> PlanningSet:
        """The segments at `rows`, sharing this set's frames."""
        rows = np.asarray(rows, dtype=np.int64)
        take = lambda items: None if items is None else items.take(rows)  # noqa: E731
        return PlanningSet(
            self.ids.take(rows),
            self.start_ns[rows],
            self.frames,
            self.start_rows[rows],
            self.goal_rows[rows],
            self.waypoints[rows],
            self.spacing[rows],
            take(self.segments),
            take(self.frame_stamps),
            None if self.first_rows is None else self.first_rows[rows],
            None if self.headings is None else self.headings[rows],
        )

    def with_goal_steps(self, goal_steps: tuple[int, ...] = ()) -> PlanningSet:
        """The segments with their own goal and those whose goal lies `goal_steps` frames ahead (ids <id>@<steps>,
        `load_planning_set`); () keeps the segments as the dataset draws them."""
        kept = {str(steps) for steps in goal_steps}
        return self.subset([r for r, i in enumerate(self.ids) if "@" not in i or i.rsplit("@", 1)[1] in kept])


def load_planning_set(
    decoded: ChannelReader,
    split: str,
    size: tuple[int, int],
    max_episodes: int | None = None,
    goal_steps: tuple[int, ...] = (),
    exclude_episodes: frozenset[str] = frozenset(),
    depth: ChannelReader | None = None,
    with_headings: bool = False,
) -> PlanningSet:
    """Every segment of `split` ("train": training segments; "val", "test": queries) with its start and goal frames
    resized to `size`. `goal_steps`: besides each segment, one from its start to a goal that many frames ahead, its
    path at the segment's 8 steps (rescaled_waypoints: the same ground at another speed), so that the goal, not the
    start, tells how far the robot goes; their ids end in @<steps>. `exclude_episodes`: episodes left out (before
    `max_episodes` spreads its pick), e.g. another run's held-out trajectories. `depth`: a depth file of the run
    (02_depth.mcap, estimated from RGB): each frame gets a 4th channel, its normalised inverse depth as 0-255.
    `with_headings`: each waypoint's recorded heading too (GNM's and ViNT's labels; left out elsewhere, where
    nothing reads it).

    The training split's frames go to an unlinked scratch file beside the decoded file and are read from it by rows:
    memory does not grow with the dataset."""
    check_readable(split)
    episodes = [e for e in decoded.episodes() if e.name not in exclude_episodes and e.split == split]
    if max_episodes is not None and len(episodes) > max_episodes:
        # spread over the episodes that have a segment of the split (one pass over the segments, only to know which)
        having = {r.message.episode for r in decoded.messages([channels.SEGMENT.topic]) if selects(r.message, split)}
        episodes = [e for e in episodes if e.name in having]
        episodes = spread(episodes, max_episodes)
    ids, segments, stamps = StringsBuilder(), StringsBuilder(), RaggedBuilder()
    start_ns, start_rows, goal_rows, first_rows = (array.array("q") for _ in range(4))
    waypoints, spacing, headings = array.array("d"), array.array("d"), array.array("d")
    scratch = scratch_file(decoded.paths[0].parent) if split == "train" else None
    frames = RowWriter(scratch) if scratch is not None else None
    in_memory: list[np.ndarray] = []
    offset, kept_episodes = 0, 0
    for episode_frames, episode_segments in read_episode_frames(decoded, depth, episodes, with_segments=True):
        chosen = [segment for segment in episode_segments if selects(segment, split)]
        if not chosen:
            continue  # an episode of the split without a segment of it (too short): as before, not read
        episode = episode_frames.episode
        resized = fit_to_size(_with_depth(episode_frames), size)
        if frames is not None:
            frames.append(resized)
        else:
            in_memory.append(resized)
        kept_episodes += 1
        spacing_m = episode.metric_waypoint_spacing

        def add(segment, name: str, rows: list[int], path: np.ndarray) -> None:
            if with_headings:  # the recorded yaw at each waypoint's time (between frames, linear in the unwrapped yaw)
                yaw = np.unwrap(episode_frames.yaw[rows])
                times = (len(rows) - 1) * np.arange(1, HORIZON + 1) / HORIZON
                headings.extend((np.interp(times, np.arange(len(rows)), yaw) - yaw[0]).tolist())
            ids.add(name)
            segments.add(segment.SerializeToString())
            stamps.add([int(episode_frames.times_ns[row]) for row in rows])
            start_ns.append(int(episode_frames.times_ns[rows[0]]))
            start_rows.append(offset + rows[0])
            goal_rows.append(offset + rows[-1])
            first_rows.append(offset)
            waypoints.extend(np.asarray(path, np.float64).reshape(-1).tolist())
            spacing.append(spacing_m)

        for segment in chosen:
            horizon = segment.goal_index - segment.start_index
            try:
                actions, _ = segment_actions(episode_frames, segment.start_index, spacing_m, horizon)
            except KeyError:
                continue  # spans a skipped frame (decode already warned)
            rows = [episode_frames.index_of(segment.start_index + i) for i in range(horizon + 1)]
            add(segment, segment.id, rows, deltas_to_waypoints(unnormalize_deltas(actions)))
            for steps in goal_steps:
                if steps == horizon:
                    continue
                try:
                    rows = [episode_frames.index_of(segment.start_index + i) for i in range(steps + 1)]
                except KeyError:
                    continue  # past the episode's end or across a skipped frame
                path = rescaled_waypoints(episode_frames.position[rows], episode_frames.yaw[rows], spacing_m, HORIZON)
                add(segment, f"{segment.id}@{steps}", rows, path)
        offset += len(episode_frames.rgb)
    empty = np.zeros((0, *size, 3 if depth is None else 4), np.uint8)
    if frames is not None and frames.rows:
        frames.close()
        stored = RowReader(scratch.fileno())
        scratch.close()  # the reader holds the file open: it lives as long as the set
    else:
        stored = np.concatenate(in_memory) if in_memory else empty
        if scratch is not None:
            scratch.close()
    return PlanningSet(
        ids.strings(),
        np.asarray(start_ns, np.int64),
        stored,
        np.asarray(start_rows, np.int64),
        np.asarray(goal_rows, np.int64),
        np.asarray(waypoints, np.float64).reshape(-1, 8, 2),
        np.asarray(spacing, np.float64),
        segments.protos(Segment),
        stamps.ragged("list"),
        np.asarray(first_rows, np.int64),
        np.asarray(headings, np.float64).reshape(-1, HORIZON) if with_headings else None,
    )


def _with_depth(episode_frames) -> np.ndarray:
    """[T, H, W, 3] RGB, or [T, H, W, 4] with the normalised inverse depth [-1, 1] as a 0-255 channel."""
    if episode_frames.depth is None:
        return episode_frames.rgb
    unit = (normalize_inverse_depth(inverse_depth(episode_frames.depth)) + 1.0) * 127.5
    return np.concatenate([episode_frames.rgb, np.round(unit).astype(np.uint8)[..., None]], axis=-1)


def mirrored(data: PlanningSet) -> PlanningSet:
    """`data` and its mirror image: every frame flipped left to right and every path's y negated (a left turn seen as
    a right one), the mirrored segments after the originals with ids ending in ~mirror (in memory: twice the
    frames)."""
    count, frames = len(data.frames), np.asarray(data.frames)
    return PlanningSet(
        list(data.ids) + [f"{i}~mirror" for i in data.ids],
        np.concatenate([data.start_ns, data.start_ns]),
        np.concatenate([frames, frames[:, :, ::-1]]),
        np.concatenate([data.start_rows, data.start_rows + count]),
        np.concatenate([data.goal_rows, data.goal_rows + count]),
        np.concatenate([data.waypoints, data.waypoints * np.array([1.0, -1.0])]),
        np.concatenate([data.spacing, data.spacing]),
        list(data.segments or []) * 2,
        list(data.frame_stamps or []) * 2,
        None if data.first_rows is None else np.concatenate([data.first_rows, data.first_rows + count]),
        None if data.headings is None else np.concatenate([data.headings, -data.headings]),
    )
