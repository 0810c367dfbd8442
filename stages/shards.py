"""A stage's share of the work across processes: `--shard K/N` by hand, or the ranks of torchrun.

Under torchrun (`torchrun --nproc_per_node N swam depth --run-dir R`, or across nodes with its rendezvous) each rank
takes the episodes (or the queries of the episodes) with index % N == rank, writes its part file
`<stem>.part-K-of-N.mcap`, and rank 0 merges the parts into the one output, message for message the file one process
writes; a part already complete and up to date is not written again, so a rerun after a rank died redoes only what is
missing, and the output appears only once it is whole. `--shard K/N` writes the part alone (no merge): later stages
read a complete set of parts as one file.
"""

from __future__ import annotations

import datetime
import os
import pathlib

from stages.progress import report
from stages.run_folder import STAGE_METADATA, fingerprint, provenance, up_to_date
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, from_timestamp, merge_files, part_path

# How long a rank waits at a barrier for the slowest rank's share (depth labelling a large dataset takes hours).
BARRIER_TIMEOUT = datetime.timedelta(hours=48)


class Shard:
    """This process's share: episodes with index % count == index."""

    def __init__(self, index: int = 0, count: int = 1, distributed: bool = False):
        if not (count >= 1 and 0 <= index < count):
            raise InputError(f"--shard {index}/{count}", "expected K/N with 0 <= K < N")
        self.index, self.count, self.distributed = index, count, distributed and count > 1

    @classmethod
    def parse(cls, text: str | None) -> "Shard":
        """--shard K/N; `auto` or no --shard under torchrun (WORLD_SIZE > 1): its rank's share, merged at the end."""
        if not text or text == "auto":
            world = int(os.environ.get("WORLD_SIZE", "1") or 1)
            if world > 1:
                return cls(int(os.environ.get("RANK", "0")), world, distributed=True)
            return cls()
        try:
            index, count = (int(v) for v in text.split("/"))
        except ValueError:
            raise InputError(
                f"--shard {text}", "expected K/N, e.g. 0/4, or auto (torchrun's RANK/WORLD_SIZE)"
            ) from None
        return cls(index, count)

    @property
    def merges(self) -> bool:
        return self.distributed

    @property
    def is_main(self) -> bool:
        return self.index == 0

    def owns(self, episode_index: int) -> bool:
        return episode_index % self.count == self.index

    def output(self, path: pathlib.Path) -> pathlib.Path:
        return path if self.count == 1 else part_path(path, self.index, self.count)

    def config(self) -> dict:
        return {"shard": [self.index, self.count]}

    @staticmethod
    def whole() -> dict:
        """The configuration one process writes the whole output with (the merged output's, so that its fingerprint
        is that of the single-process run)."""
        return Shard().config()

    def device(self, device: str) -> str:
        """`--device cuda` on a rank: its own GPU (torchrun's LOCAL_RANK)."""
        if self.distributed and device == "cuda":
            return f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
        return device

    def barrier(self) -> None:
        """Every rank waits here for the others (gloo: CPU ranks and GPU ranks alike)."""
        if not self.distributed:
            return
        import torch.distributed as dist

        if not dist.is_initialized():
            dist.init_process_group("gloo", timeout=BARRIER_TIMEOUT)
        dist.barrier()

    def finish(self, path: pathlib.Path, stage: str, config: dict, digest: str, episodes=None) -> None:
        """After this rank's part: rank 0 merges every part into `path` with the single-process provenance (`config`
        and `digest` of Shard.whole()); then the parts go. Other ranks wait for the merge. `episodes` (swam.Episode,
        of the decoded run): the parts were written episode by episode, and are merged so, in the episodes' order
        (else by log time)."""
        if not self.merges:
            self.remove_superseded(path)
            return
        self.barrier()
        if self.is_main:
            parts = [part_path(path, k, self.count) for k in range(self.count)]
            first = ChannelReader(parts[0])
            metadata = [
                (name, provenance(stage, config, digest) if name == STAGE_METADATA else data, at_start)
                for name, data, at_start in first.metadata_records()
            ]
            blocks = (
                None
                if episodes is None
                else [
                    (e.index % self.count, from_timestamp(e.start), from_timestamp(e.end))
                    for e in sorted(episodes, key=lambda e: e.index)
                ]
            )
            counts = merge_files(parts, path, metadata, blocks)
            for part in parts:
                part.unlink(missing_ok=True)
            report(stage, f"merged the {self.count} ranks' parts into {path} ({sum(counts.values())} messages)")
        self.barrier()
        import torch.distributed as dist

        dist.destroy_process_group()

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


class ShardedOutput:
    """A stage's output file as this shard writes it: its part (or the file itself, alone), the fingerprint of each,
    and the merge at the end.

        out = ShardedOutput(shard, run_dir / DEPTH, NAME, config, inputs)
        if not force and out.whole_up_to_date(): ...            # nothing to do, on every rank
        if force or not out.part_up_to_date(): write out.path with out.config and out.digest
        out.finish()                                             # rank 0 merges the parts
    """

    def __init__(
        self, shard: Shard, final: pathlib.Path, stage: str, config: dict, inputs: list, whole: dict | None = None
    ):
        """`whole`: what the single-process run adds to `config` (Shard.whole() where the stage always recorded its
        shard; {} where it did not, so that the fingerprints of its outputs stay as they were)."""
        self.shard, self.final, self.stage = shard, final, stage
        self.whole_config = {**config, **(Shard.whole() if whole is None else whole)}
        self.whole_digest = fingerprint(stage, self.whole_config, inputs)
        self.path = shard.output(final)
        self.config = self.whole_config if shard.count == 1 else {**config, **shard.config()}
        self.digest = self.whole_digest if shard.count == 1 else fingerprint(stage, self.config, inputs)

    def whole_up_to_date(self) -> bool:
        """The merged (or single-process) output is there and up to date (a lone --shard K/N looks at its part)."""
        if self.shard.count > 1 and not self.shard.merges:
            return up_to_date(self.path, self.digest)
        return up_to_date(self.final, self.whole_digest)

    def part_up_to_date(self) -> bool:
        """This rank's part is complete from an earlier run (one whose other ranks did not all finish)."""
        if up_to_date(self.path, self.digest):
            report(self.stage, f"{self.path} is complete from an earlier run: kept")
            return True
        return False

    def finish(self, episodes=None) -> None:
        self.shard.finish(self.final, self.stage, self.whole_config, self.whole_digest, episodes)


def owned_queries(shard: Shard, decoded: ChannelReader, segments, rows: list[int]) -> list[int]:
    """The rows of `rows` whose query (swam.Segment `segments[row]`) lies in an episode of this shard: a query is
    planned where its episode's frames were labelled, and the queries of one start stay together."""
    if shard.count == 1:
        return rows
    index = {episode.name: episode.index for episode in decoded.episodes()}
    return [row for row in rows if shard.owns(index[segments[row].episode])]


def add_shard_argument(parser) -> None:
    parser.add_argument(
        "--shard",
        help="K/N: process every N-th episode starting at K and write a part file alone; under torchrun (or with "
        "auto) each rank takes its share and rank 0 merges the parts into the one output",
    )
