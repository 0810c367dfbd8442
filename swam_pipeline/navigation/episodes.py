"""The fixed, seeded episode sets closed-loop navigation drives: drawn from a decoded run's scenes of one split, in
the embedded world it was rendered from."""

from __future__ import annotations

import dataclasses
import pathlib

from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.navigation.loop import Episode, NavigationConfig, episode_world, make_episodes
from swam_pipeline.world import WorldConfig, make_scene
from swam_pipeline.world.layout import read_manifest, scene_seeds


@dataclasses.dataclass
class EpisodeSet:
    """The episodes of a run's split, their scenes and the world they are driven in."""

    episodes: list[Episode]
    scenes: dict
    world: WorldConfig  # the dataset's world (episode_world lengthens its drives where the bands need it)
    spacing: float
    inputs: list[pathlib.Path]  # the files the set follows from (for fingerprints)


def load_episode_set(
    decoded_path: pathlib.Path, data_dir: pathlib.Path, split: str, config: NavigationConfig, mixed: bool = False
) -> EpisodeSet:
    """The episodes of one world drawn from the `split` scenes of a decoded run; `mixed`: the run was decoded from
    several worlds, and this one's are its scenes (trajectories named after its style), with ids prefixed by the
    style."""
    dataset = read_manifest(data_dir)
    decoded = ChannelReader(decoded_path)
    names = split_scenes(decoded, split)
    if mixed:
        names = [name for name in names if name.rpartition("_")[0] == dataset.world.style]
    if not names:
        raise InputError(
            decoded_path, f"no {split} episodes of the {dataset.world.style} world to draw navigation scenes from"
        )
    spacing = next(float(e.metric_waypoint_spacing) for e in decoded.episodes() if not mixed or e.name in set(names))
    label = f"{dataset.world.style}-{split}" if mixed else split
    episodes = make_episodes(scene_seeds(dataset, names), dataset.world, config, label)
    world = episode_world(dataset.world, config)
    scenes = {seed: make_scene(seed, world) for seed in sorted({e.scene_seed for e in episodes})}
    return EpisodeSet(episodes, scenes, dataset.world, spacing, [decoded_path, data_dir / "world.json"])


def split_scenes(decoded, split: str) -> list[str]:
    """Names of the episodes (scenes) of `split`: the test episodes, or those holding the val queries."""
    if split == "test":
        names = [r.message.name for r in decoded.messages([channels.EPISODE.topic]) if r.message.split == "test"]
    else:
        names = sorted(
            {r.message.episode for r in decoded.messages([channels.SEGMENT.topic]) if r.message.split == "val"}
        )
    return names
