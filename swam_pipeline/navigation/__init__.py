"""Closed-loop navigation in the embedded world: episode sets, the policies of a trained run, the loop and its records.

    from swam_pipeline.navigation import NavigationConfig, TrainedFolders, load_episode_set, run_episode
    from swam_pipeline.navigation import episode_world, trained_policies

    config = NavigationConfig(bands=(8,), episodes_per_band=4)
    episodes = load_episode_set(decoded_path, world_folder, "test", config)
    policy = trained_policies(["swam"], TrainedFolders(ckpt, baselines, world_model), episodes.spacing)["swam"]
    world = episode_world(episodes.world, config)
    episode = episodes.episodes[0]
    outcome = run_episode(episode, policy, world, config, episodes.spacing, episodes.scenes[episode.scene_seed])

Modules: loop (the robot's drive, the oracle, the summary and its intervals, the figure), episodes (the
seeded episode sets of a decoded run), policies (each method's policy from a trained run's folders),
records (an episode's summary line and its recorded channels).
"""

from swam_pipeline.navigation.episodes import EpisodeSet, load_episode_set, split_scenes
from swam_pipeline.navigation.loop import (
    SUBSTEPS,
    ConstantPolicy,
    Episode,
    EpisodeDrive,
    NavigationConfig,
    Outcome,
    RouteOracle,
    arc_command,
    episode_world,
    make_episodes,
    path_figure,
    run_episode,
    summarize,
    to_world,
)
from swam_pipeline.navigation.policies import TrainedFolders, trained_policies
from swam_pipeline.navigation.records import EPISODE_GAP_NS, episode_record, navigation_document, record_episode

__all__ = [
    "EPISODE_GAP_NS",
    "SUBSTEPS",
    "ConstantPolicy",
    "Episode",
    "EpisodeDrive",
    "EpisodeSet",
    "NavigationConfig",
    "Outcome",
    "RouteOracle",
    "TrainedFolders",
    "arc_command",
    "episode_record",
    "episode_world",
    "load_episode_set",
    "make_episodes",
    "navigation_document",
    "path_figure",
    "record_episode",
    "run_episode",
    "split_scenes",
    "summarize",
    "to_world",
    "trained_policies",
]
