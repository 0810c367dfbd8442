"""Which segments a split names, and the guard that keeps held-out queries unread.

"train" selects the training segments; "val" and "test" the planning queries of those splits. Every
choice (sampler, steps, temperature, budgets, checkpoints) is made on val; test is read by scoring.
A process started with SWAM_HELD_OUT=test (comma-separated splits) refuses to load those queries,
which is how the tests check that the choosing benches never look at test.
"""

from __future__ import annotations

import os

import numpy as np

from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.proto.swam.episode_pb2 import Segment

SEGMENT_SPLITS = ("train", "val", "test")
QUERY_SPLITS = ("val", "test")  # the splits with planning queries
HELD_OUT_ENV = "SWAM_HELD_OUT"


class HeldOutSplitError(RuntimeError):
    """A split this process was told not to read was read."""


def check_readable(split: str) -> None:
    if split not in SEGMENT_SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {', '.join(SEGMENT_SPLITS)}")
    held_out = {s.strip() for s in os.environ.get(HELD_OUT_ENV, "").split(",") if s.strip()}
    if split in held_out:
        raise HeldOutSplitError(
            f"the {split} split is held out in this process ({HELD_OUT_ENV}={os.environ[HELD_OUT_ENV]})"
        )


def selects(segment: Segment, split: str, horizon: int = HORIZON) -> bool:
    """Whether swam.Segment `segment` belongs to `split` (training segments, or the queries of val or test with the
    goal `horizon` steps ahead: the long-horizon queries are scored apart from the protocol's 8-step ones)."""
    if split == "train":
        return segment.kind == Segment.TRAIN
    return (
        segment.kind == Segment.QUERY
        and (segment.split or "test") == split
        and segment.goal_index - segment.start_index == horizon
    )


def spread(items: list, count: int | None) -> list:
    """At most `count` of `items`, evenly spread over them (all of them when there are no more; None: all)."""
    if count is None or len(items) <= count:
        return list(items)
    return [items[i] for i in np.linspace(0, len(items) - 1, count).round().astype(int)]
