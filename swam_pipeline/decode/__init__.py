"""Decoding a dataset into the run's channels: its sources gathered (trajectories, splits, queries), each trajectory's
frames validated onto the run's timeline and turned into messages.

Modules: frames (one trajectory's validated frames on the timeline; depth PNGs), sources (gathering
several datasets' trajectories and evaluation queries), episodes (a trajectory as its channels).
"""

from swam_pipeline.decode.episodes import CAMERA_HEIGHT_M, DecodedEpisode, decode_trajectory
from swam_pipeline.decode.frames import (
    DEPTH_PNG_SCALE,
    EPISODE_GAP_NS,
    TIMELINE_START_NS,
    Frame,
    FrameFault,
    Timeline,
    read_depth_png,
    read_frames,
    read_image_file,
    valid_starts,
    write_depth_png,
)
from swam_pipeline.decode.sources import DecodeSources, gather_sources

__all__ = [
    "CAMERA_HEIGHT_M",
    "DEPTH_PNG_SCALE",
    "EPISODE_GAP_NS",
    "TIMELINE_START_NS",
    "DecodeSources",
    "DecodedEpisode",
    "Frame",
    "FrameFault",
    "Timeline",
    "decode_trajectory",
    "gather_sources",
    "read_depth_png",
    "read_frames",
    "read_image_file",
    "valid_starts",
    "write_depth_png",
]
