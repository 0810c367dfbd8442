"""`--shard K/N`: a stage's share of the episodes, for data-parallel runs."""

from __future__ import annotations

import os
import pathlib

from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import part_path


class Shard:
    """`--shard K/N`: this worker's share (episodes with index % N == K) of a stage's frames.

    `--shard auto` takes K and N from torchrun's RANK and WORLD_SIZE. Each shard writes
    `<stem>.part-K-of-N.mcap`; later stages read the complete set of parts as one file.
    """

    def __init__(self, index: int = 0, count: int = 1):
        if not (count >= 1 and 0 <= index < count):
            raise InputError(f"--shard {index}/{count}", "expected K/N with 0 <= K < N")
        self.index, self.count = index, count

    @classmethod
    def parse(cls, text: str | None) -> "Shard":
        if not text:
            return cls()
        if text == "auto":
            return cls(int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)))
        try:
            index, count = (int(v) for v in text.split("/"))
        except ValueError:
            raise InputError(
                f"--shard {text}", "expected K/N, e.g. 0/4, or auto (torchrun's RANK/WORLD_SIZE)"
            ) from None
        return cls(index, count)

    def owns(self, episode_index: int) -> bool:
        return episode_index % self.count == self.index

    def output(self, path: pathlib.Path) -> pathlib.Path:
        return path if self.count == 1 else part_path(path, self.index, self.count)

    def config(self) -> dict:
        return {"shard": [self.index, self.count]}

    def remove_superseded(self, path: pathlib.Path) -> None:
        """Drop outputs of an earlier run with another shard count, which would shadow this one."""
        if self.count == 1:
            for stale in path.parent.glob(f"{path.stem}.part-*-of-*{path.suffix}"):
                stale.unlink(missing_ok=True)
        else:
            path.unlink(missing_ok=True)
            for stale in path.parent.glob(f"{path.stem}.part-*-of-*{path.suffix}"):
                if not stale.name.endswith(f"-of-{self.count}{path.suffix}"):
                    stale.unlink(missing_ok=True)


def add_shard_argument(parser) -> None:
    parser.add_argument(
        "--shard", help="K/N: process every N-th episode starting at K and write a part file (or auto, under torchrun)"
    )
