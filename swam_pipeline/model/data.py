"""The latent cache as a training set: targets, conditions and actions of every segment."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.tensors import from_tensor


@dataclass
class LatentSegments:
    """Segments of one kind, with frame latents shared between overlapping segments."""

    ids: list[str]
    frame_rgb: torch.Tensor  # [N, C, h, w] every frame's latent (float16 or float32)
    frame_depth: torch.Tensor
    frames: torch.Tensor  # [S, F] long: rows of the segment's frames in frame_rgb, start to goal
    actions: torch.Tensor  # [S, 8, 2] normalised deltas
    goal_position: torch.Tensor  # [S, 2] waypoint units
    spacing: torch.Tensor  # [S] metres per waypoint unit
    rgb_clips: torch.Tensor | None  # [S, F', C, h, w] with a 4x temporal VAE, else None
    depth_clips: torch.Tensor | None
    start_stamps: list[int]

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        return tuple(self.frame_rgb.shape[1:])

    def batch(self, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        """Float32 tensors for the segments at `rows`: targets are the frames after the start."""
        frames = self.frames[rows]
        start, goal = frames[:, 0], frames[:, -1]
        if self.rgb_clips is None:
            target_rgb, target_depth = self.frame_rgb[frames[:, 1:]], self.frame_depth[frames[:, 1:]]
        else:
            target_rgb, target_depth = self.rgb_clips[rows, 1:], self.depth_clips[rows, 1:]
        return {
            "target_rgb": target_rgb.float(), "target_depth": target_depth.float(),
            "start_rgb": self.frame_rgb[start].float(), "goal_rgb": self.frame_rgb[goal].float(),
            "start_depth": self.frame_depth[start].float(), "goal_depth": self.frame_depth[goal].float(),
            "actions": self.actions[rows], "goal_position": self.goal_position[rows], "spacing": self.spacing[rows],
        }


def load_segments(reader: ChannelReader, kind: int = Segment.TRAIN) -> LatentSegments:
    """All segments of `kind` (Segment.TRAIN or Segment.QUERY) from a latent cache."""
    stamps, rgb, depth = [], [], []
    for record in reader.messages([channels.LATENT_FRAME.topic]):
        stamps.append(record.log_time_ns)
        rgb.append(from_tensor(record.message.rgb))
        depth.append(from_tensor(record.message.depth))
    if not stamps:
        raise InputError(reader.paths[0], "no /latents/frame records")
    row_of = {stamp: row for row, stamp in enumerate(stamps)}
    ids, frames, actions, goals, spacing, rgb_clips, depth_clips, starts = [], [], [], [], [], [], [], []
    for record in reader.messages([channels.LATENT_SEGMENT.topic]):
        message = record.message
        if message.segment.kind != kind:
            continue
        try:
            frames.append([row_of[from_timestamp(s)] for s in message.frame_stamps])
        except KeyError as missing:
            raise InputError(f"{reader.paths[0]} segment {message.segment.id}", f"frame at {missing} ns has no latent record") from None
        ids.append(message.segment.id)
        actions.append([[d.x, d.y] for d in message.actions.deltas])
        goals.append([message.goal_position.x, message.goal_position.y])
        spacing.append(message.actions.metric_waypoint_spacing)
        starts.append(record.log_time_ns)
        if message.rgb_clip.data:
            rgb_clips.append(from_tensor(message.rgb_clip))
            depth_clips.append(from_tensor(message.depth_clip))
    if not ids:
        raise InputError(reader.paths[0], f"no {Segment.Kind.Name(kind)} segments in the latent cache")
    if len({len(f) for f in frames}) != 1:
        raise InputError(reader.paths[0], "segments of different lengths in one cache; train one length at a time")
    return LatentSegments(
        ids, torch.from_numpy(np.stack(rgb)), torch.from_numpy(np.stack(depth)), torch.tensor(frames), torch.tensor(actions, dtype=torch.float32),
        torch.tensor(goals, dtype=torch.float32), torch.tensor(spacing, dtype=torch.float32),
        torch.from_numpy(np.stack(rgb_clips)) if rgb_clips else None, torch.from_numpy(np.stack(depth_clips)) if depth_clips else None, starts,
    )
