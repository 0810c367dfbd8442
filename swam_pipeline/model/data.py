"""The latent cache as a training set: targets, conditions and actions of every segment.

The cache is read through its store (latent_store: columns on disk beside it): frame latents stay on disk and are read
by rows as batches ask for them; the segments of the split asked for are held as arrays, never as a Python object
each."""

from __future__ import annotations

import dataclasses
import fnmatch
from dataclasses import dataclass

import numpy as np
import torch

from swam_pipeline.arrays import Protos, Ragged, RowReader, Strings
from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.datasets.splits import check_readable
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.model.latent_store import open_latent_store
from swam_pipeline.proto.swam.episode_pb2 import Segment


class TensorRows:
    """Frame latents on disk, indexed as a tensor is: `rows[index]` (an int or an index tensor of any shape) reads
    those rows."""

    def __init__(self, rows: RowReader):
        self.rows = rows

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def shape(self) -> torch.Size:
        return torch.Size(self.rows.shape)

    @property
    def dtype(self) -> torch.dtype:
        return torch.from_numpy(np.zeros(0, self.rows.dtype)).dtype

    def __getitem__(self, index) -> torch.Tensor:
        if isinstance(index, torch.Tensor):
            index = int(index) if index.ndim == 0 else index.numpy()
        return torch.from_numpy(np.asarray(self.rows[index]))


@dataclass
class LatentSegments:
    """Segments of one kind, with frame latents shared between overlapping segments.

    Built from lists (a test's cache in memory) or from a store's columns (load_segments); per-segment fields are
    sequences indexed by row either way: `frames[r]` (its rows of frame_rgb, start to goal), `actions[r]` ([L - 1, 2]
    normalised deltas), `ids[r]`, `segments[r]` (its swam.Segment), `frame_stamps[r]`, `start_stamps[r]`."""

    ids: Strings
    frame_rgb: torch.Tensor | TensorRows  # [N, C, h, w] every frame's latent (float16 or float32)
    frame_depth: torch.Tensor | TensorRows
    frames: Ragged
    actions: Ragged
    goal_position: torch.Tensor  # [S, 2] waypoint units
    spacing: torch.Tensor  # [S] metres per waypoint unit
    rgb_clips: Ragged | None  # per segment [F', C, h, w] with a 4x temporal VAE, else None
    depth_clips: Ragged | None
    start_stamps: np.ndarray
    segments: Protos | None = None
    frame_stamps: Ragged | None = None  # stamps of each segment's frames, start to goal
    # The training segments' rescaled goals (LatentSegment.rescaled_goals): rows in frame_rgb of each one's start and
    # goal [P], its steps [P] and its normalised deltas [P, HORIZON, 2].
    rescaled_start: torch.Tensor | None = None
    rescaled_goal: torch.Tensor | None = None
    rescaled_steps: torch.Tensor | None = None
    rescaled_actions: torch.Tensor | None = None

    def __post_init__(self):
        if isinstance(self.ids, list):
            self.ids = Strings.from_list(self.ids)
        if isinstance(self.frames, list):
            self.frames = Ragged.from_list(self.frames, dtype=np.int64)
        if isinstance(self.actions, list):
            self.actions = Ragged.from_list(self.actions, dtype=np.float32, row_shape=(2,))
        for name in ("rgb_clips", "depth_clips"):
            if isinstance(getattr(self, name), list):
                setattr(self, name, Ragged.from_list(getattr(self, name)))
        if isinstance(self.segments, list):
            self.segments = Protos.from_messages(self.segments, Segment)
        if isinstance(self.frame_stamps, list):
            self.frame_stamps = Ragged.from_list(self.frame_stamps, item="list", dtype=np.int64)
        self.start_stamps = np.asarray(self.start_stamps, np.int64)

    @property
    def lengths(self) -> dict[int, torch.Tensor]:
        """Segment length (frames) -> the rows of the segments of that length."""
        lengths = self.frames.lengths
        return {int(n): torch.from_numpy(np.flatnonzero(lengths == n)) for n in np.unique(lengths)}

    def __len__(self) -> int:
        return len(self.ids)

    def subset(self, rows: torch.Tensor) -> LatentSegments:
        """The segments at `rows` (the fixed-length part of a variable-length cache, some episodes), sharing the frame
        latents and the rescaled goals."""
        keep = np.asarray(rows.numpy() if isinstance(rows, torch.Tensor) else rows, np.int64)
        take = lambda items: None if items is None else items.take(keep)  # noqa: E731
        return dataclasses.replace(
            self,
            ids=take(self.ids),
            frames=take(self.frames),
            actions=take(self.actions),
            goal_position=self.goal_position[torch.from_numpy(keep)],
            spacing=self.spacing[torch.from_numpy(keep)],
            rgb_clips=take(self.rgb_clips),
            depth_clips=take(self.depth_clips),
            start_stamps=self.start_stamps[keep],
            segments=take(self.segments),
            frame_stamps=take(self.frame_stamps),
        )

    def only_episodes(self, patterns: list[str]) -> LatentSegments:
        """The segments of the episodes whose names match one of the shell-style `patterns`; ValueError when none
        match."""
        episodes = [segment.episode for segment in self.segments]
        chosen = {name for name in set(episodes) if any(fnmatch.fnmatchcase(name, p) for p in patterns)}
        rows = [i for i, name in enumerate(episodes) if name in chosen]
        if not rows:
            names = sorted(set(episodes))
            raise ValueError(
                f"no training episode matches --episodes {','.join(patterns)} (its episodes: {', '.join(names[:3])}"
                f"{', ...' if len(names) > 3 else ''})"
            )
        return self.subset(torch.tensor(rows))

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        return tuple(self.frame_rgb.shape[1:])

    def batch(self, rows: torch.Tensor, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
        """Float32 tensors on `device` for the segments at `rows` (all of one length): targets are the frames after
        the start."""
        keep = rows.numpy() if isinstance(rows, torch.Tensor) else np.asarray(rows, np.int64)
        frames = torch.from_numpy(self.frames.stacked(keep))
        # every frame of the batch in one read: start, targets and goal are rows of it
        rgb, depth = self.frame_rgb[frames], self.frame_depth[frames]
        if self.rgb_clips is None:
            target_rgb, target_depth = rgb[:, 1:], depth[:, 1:]
        else:
            target_rgb = torch.stack([self.rgb_clips[r][1:] for r in keep])
            target_depth = torch.stack([self.depth_clips[r][1:] for r in keep])
        batch = {
            "target_rgb": target_rgb,
            "target_depth": target_depth,
            "start_rgb": rgb[:, 0],
            "goal_rgb": rgb[:, -1],
            "start_depth": depth[:, 0],
            "goal_depth": depth[:, -1],
            "actions": torch.from_numpy(self.actions.stacked(keep)),
            "goal_position": self.goal_position[torch.from_numpy(keep)],
            "spacing": self.spacing[torch.from_numpy(keep)],
        }
        return {name: tensor.to(device, torch.float32) for name, tensor in batch.items()}

    def condition_rows(self, goal_steps: tuple[int, ...] = (), horizon: int = HORIZON) -> torch.Tensor:
        """The condition pairs the condition loss draws from: every segment's own, its first `horizon` actions with
        the frame they reach (rows 0 to S - 1), and the rescaled goals `goal_steps` frames ahead (rows S + p, at
        HORIZON only); ValueError when the cache holds none of some asked distance."""
        rows = torch.arange(len(self))
        if not goal_steps:
            return rows
        if horizon != HORIZON:
            raise ValueError(f"rescaled goals are paths of {HORIZON} steps, not {horizon}")
        steps = self.rescaled_steps if self.rescaled_steps is not None else torch.zeros(0, dtype=torch.long)
        missing = sorted(set(goal_steps) - set(steps.tolist()) - {HORIZON})
        if missing:
            raise ValueError(
                f"no goals {missing[0]} frames ahead in the latent cache (`swam latents --goal-steps` writes them)"
            )
        kept = torch.isin(steps, torch.tensor(list(goal_steps))).nonzero().flatten()
        return torch.cat([rows, len(self) + kept])

    def condition_ends(
        self, rows: torch.Tensor, device: torch.device | str = "cpu", horizon: int = HORIZON
    ) -> dict[str, torch.Tensor]:
        """The latents and actions of the condition pairs at `rows` (condition_rows), as `ends` gives them."""
        count, frames = len(self), self.frames
        start, goal, actions = [], [], []
        for r in rows.tolist():
            if r < count:
                start.append(int(frames.values[frames.starts[r]]))
                goal.append(int(frames.values[frames.starts[r] + horizon]))
                actions.append(self.actions[r][:horizon])
            else:
                start.append(int(self.rescaled_start[r - count]))
                goal.append(int(self.rescaled_goal[r - count]))
                actions.append(self.rescaled_actions[r - count])
        return self._pair(start, goal, actions, device)

    def _pair(self, start: list[int], goal: list[int], actions: list, device) -> dict[str, torch.Tensor]:
        """Start and goal latents at those rows of frame_rgb / frame_depth and the actions between, float32 on
        `device`."""
        start, goal = torch.tensor(start), torch.tensor(goal)
        ends = {
            "start_rgb": self.frame_rgb[start],
            "goal_rgb": self.frame_rgb[goal],
            "start_depth": self.frame_depth[start],
            "goal_depth": self.frame_depth[goal],
            "actions": torch.stack(actions),
        }
        return {name: tensor.to(device, torch.float32) for name, tensor in ends.items()}

    def ends(
        self, rows: torch.Tensor, device: torch.device | str = "cpu", steps: int | None = None
    ) -> dict[str, torch.Tensor]:
        """Start latents, the first `steps` actions (default: as many as the shortest segment has) and the goal those
        actions reach, the frame `steps` after the start, on `device`: for the condition loss, which pairs a
        horizon's actions with that horizon's goal whatever the segments' lengths."""
        rows = rows.tolist()
        lengths = self.actions.lengths[rows]
        steps = int(lengths.min()) if steps is None else steps
        if (lengths < steps).any():
            raise ValueError(f"ends: a segment has fewer than {steps} actions")
        frames = self.frames
        return self._pair(
            [int(frames.values[frames.starts[r]]) for r in rows],
            [int(frames.values[frames.starts[r] + steps]) for r in rows],
            [self.actions[r][:steps] for r in rows],
            device,
        )


def load_segments(reader: ChannelReader, split: str = "train", horizon: int = HORIZON) -> LatentSegments:
    """The segments of `split` from a latent cache: "train" (training segments), "val" or "test" (planning queries,
    those with the goal `horizon` steps ahead). The frame latents stay on disk (the cache's store)."""
    check_readable(split)
    store = open_latent_store(reader)
    rows = store.rows_of(split, horizon)
    if not len(rows):
        what = (
            f"{split} segments" if split == "train" or horizon == HORIZON else f"{split} queries of horizon {horizon}"
        )
        raise InputError(reader.source, f"no {what} in the latent cache")
    frame_counts = store.column("segment_frame_count")
    frames = Ragged.from_lengths(store.reader("segment_frame_rows"), frame_counts).take(rows).materialize()
    actions = Ragged.from_lengths(store.reader("segment_actions"), frame_counts - 1).take(rows).materialize()
    ids = Strings.from_lengths(store.reader("segment_id_blob"), store.column("segment_id_length")).take(rows)
    segments = Protos.from_lengths(
        store.reader("segment_proto_blob"), store.column("segment_proto_length"), Segment
    ).take(rows)
    frame_stamps = store.column("frame_stamps")
    clips = None
    if store.has_clips:
        clip_lengths = store.column("clip_length")
        clips = [
            Ragged.from_lengths(store.reader(name), clip_lengths).take(rows) for name in ("clip_rgb", "clip_depth")
        ]
    # the rescaled goals of these segments only (a training cache's), their rows of frame_rgb as the segments' are
    rescaled_rows = np.flatnonzero(np.isin(store.column("rescaled_segment"), rows))
    rescaled_start = frames.values[
        frames.starts[np.searchsorted(rows, store.column("rescaled_segment", rescaled_rows))]
    ]
    return LatentSegments(
        ids,
        TensorRows(store.frame_rgb),
        TensorRows(store.frame_depth),
        frames,
        actions,
        torch.from_numpy(
            np.stack([store.column("goal_x", rows), store.column("goal_y", rows)], axis=1).astype(np.float32)
        ),
        torch.from_numpy(store.column("spacing", rows).astype(np.float32)),
        clips[0] if clips else None,
        clips[1] if clips else None,
        store.column("segment_time", rows),
        segments,
        Ragged.from_offsets(frame_stamps[frames.values], np.concatenate([frames.starts, frames.stops[-1:]]), "list"),
        torch.from_numpy(rescaled_start.astype(np.int64)),
        torch.from_numpy(store.column("rescaled_goal_row", rescaled_rows)),
        torch.from_numpy(store.column("rescaled_steps", rescaled_rows)),
        torch.from_numpy(store.column("rescaled_actions", rescaled_rows)),
    )
