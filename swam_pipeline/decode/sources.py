"""Gathering what a run decodes from its sources: every trajectory's poses, its split, and the evaluation queries
drawn on each split (val and test), of the planning horizon and of any longer ones."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from tqdm import tqdm

from swam_pipeline.datasets.gnm import QUERY_SPLITS, SPLITS
from swam_pipeline.errors import InputError


@dataclass
class DecodeSources:
    """The trajectories of every source, in decoding order, with what each needs to be written. A trajectory is loaded
    again when it is written (`load`): the frames' paths of a whole dataset are not held at once."""

    lengths: dict = field(default_factory=dict)  # name -> its frame count
    dataset_of: dict = field(default_factory=dict)  # name -> the dataset that loads it
    split_of: dict = field(default_factory=dict)  # name -> split
    source_of: dict = field(default_factory=dict)  # name -> (dataset spec, its folder, camera intrinsics or None)
    queries_by_trajectory: dict = field(default_factory=dict)  # name -> its evaluation queries
    query_sources: list = field(default_factory=list)  # how each split's queries were drawn, for the summary
    split_counts: dict = field(default_factory=lambda: {split: 0 for split in SPLITS})

    def load(self, name: str):
        """The trajectory `name`, as its dataset reads it."""
        return self.dataset_of[name].load(name)


def gather_sources(
    sources: list[tuple],
    queries_per_split: int,
    horizons: tuple[int, ...] = (),
    warn: Callable[[str], None] = print,
    note: Callable[[str], None] = print,
) -> DecodeSources:
    """`sources`: (spec, folder, dataset) of each dataset decoded into one run; their trajectory names must differ."""
    gathered = DecodeSources()
    for spec, data_dir, dataset in sources:
        if dataset.split_note:
            note(dataset.split_note)
        for name in dataset.unreadable_names:
            warn(
                f"skipped trajectory {name.encode('utf-8', 'surrogateescape')!r} in {data_dir}: its folder name is "
                f"not valid UTF-8"
            )
        names = [name for split in SPLITS for name in dataset.trajectory_names(split)]
        for split in SPLITS:
            gathered.split_counts[split] += len(dataset.trajectory_names(split))
        clash = sorted(set(names) & set(gathered.lengths))
        if clash:
            raise InputError(
                data_dir,
                f"trajectory {clash[0]} is also in {gathered.source_of[clash[0]][1]}: datasets decoded into one run "
                "need distinct trajectory names",
            )
        gathered.split_of |= dataset.split_of()
        with tqdm(names, desc="decode: poses", unit="traj", leave=False) as bar:
            lengths = {name: dataset.load(name).num_frames for name in bar}
        gathered.lengths |= lengths
        gathered.dataset_of |= {name: dataset for name in lengths}
        intrinsics = dataset.camera_intrinsics()
        gathered.source_of |= {name: (spec, data_dir, intrinsics) for name in lengths}
        for split in QUERY_SPLITS:
            queries, source = dataset.eval_queries(lengths, queries_per_split, split)
            gathered.query_sources.append(
                f"{split}: {source}" if len(sources) == 1 else f"{spec.name} {split}: {source}"
            )
            for horizon in horizons:
                longer, _ = dataset.eval_queries(lengths, queries_per_split, split, horizon)
                if not longer:
                    longest = max((lengths.get(n, 0) for n in dataset.trajectory_names(split)), default=0)
                    raise InputError(
                        data_dir,
                        f"no {split} trajectory has the {horizon + 1} frames a query of horizon {horizon} needs "
                        f"(the longest has {longest}: `swam world --frames` renders longer ones)",
                    )
                queries += longer
                gathered.query_sources.append(f"{len(longer)} {split} queries of horizon {horizon}")
            for query in queries:
                gathered.queries_by_trajectory.setdefault(query.trajectory, []).append(query)
    return gathered
