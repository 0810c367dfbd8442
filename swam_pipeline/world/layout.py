"""Writing the synthetic world to disk in exactly the layout of the real navigation datasets.

    <root>/<trajectory>/{i}.jpg, traj_data.pkl, depth/{i}.png (uint16 mm, 0 = no return)
    <root>/data_splits/synthetic/{train,test}/traj_names.txt
    <root>/data_splits/synthetic/test/navigation_eval.pkl   (NWM's query list format)
    <root>/camera.json, <root>/world.json (the configuration that made it)

The folder is built beside its destination and renamed into place, so an interrupted run never
leaves a half-written world.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from swam_pipeline.atomic import atomic_folder
from swam_pipeline.errors import InputError
from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.datasets.gnm import CameraIntrinsics, draw_query_starts
from swam_pipeline.datasets.gnm_layout import write_camera_json, write_splits, write_trajectory
from swam_pipeline.messages import encode_jpeg
from swam_pipeline.world.config import CameraConfig, WorldConfig
from swam_pipeline.world import focal_px, generate_trajectory
from swam_pipeline.world.style import world_from_dict

DATASET_NAME = "synthetic"
MANIFEST = "world.json"
# How a trajectory's seed is drawn. 1: from the world seed and the trajectory's index alone, so trajectory i drove the
# same route at the same speeds in every style (a mix of four styles trained on a quarter of its routes, and a
# zero-shot world's test routes were training routes); 2: the style's name and the split enter the seed as well.
# Worlds written before the setting existed read as 1, which reproduces them.
SEED_STREAM = 2
SEED_STREAMS = (1, 2)
_SPLIT_KEYS = {"train": 0, "test": 1}


@dataclass(frozen=True)
class WorldDatasetConfig:
    world: WorldConfig = field(default_factory=WorldConfig)
    train_trajectories: int = 600
    test_trajectories: int = 60
    queries: int = 100
    seed: int = 0
    jpeg_quality: int = 95
    name: str = DATASET_NAME
    seed_stream: int = SEED_STREAM

    def __post_init__(self):
        if self.seed_stream not in SEED_STREAMS:
            raise InputError("world seed_stream", f"{self.seed_stream!r} is not one of {SEED_STREAMS}")


WORLD_PRESETS: dict[str, WorldDatasetConfig] = {
    "micro": WorldDatasetConfig(
        world=WorldConfig(frames_per_trajectory=20), train_trajectories=8, test_trajectories=4, queries=8
    ),
    "tiny": WorldDatasetConfig(),
}


def trajectory_seed(config: WorldDatasetConfig, index: int) -> int:
    """The scene and drive seed of the world's trajectory `index` (training trajectories first, then test)."""
    if config.seed_stream == 1:
        keys = [config.seed, index]
    else:
        split, position = (
            ("train", index) if index < config.train_trajectories else ("test", index - config.train_trajectories)
        )
        keys = [config.seed, zlib.crc32(config.world.style.encode()), _SPLIT_KEYS[split], position]
    return int(np.random.SeedSequence(keys).generate_state(1)[0])


def trajectory_name(config: WorldDatasetConfig, index: int) -> str:
    return f"{config.world.style}_{index:05d}"


def camera_intrinsics(camera: CameraConfig) -> CameraIntrinsics:
    """Pinhole intrinsics matching the renderer: square pixels, principal point at the image centre."""
    fx = focal_px(camera)
    return CameraIntrinsics(camera.width, camera.height, fx, fx, (camera.width - 1) / 2.0, (camera.height - 1) / 2.0)


def manifest(config: WorldDatasetConfig) -> dict:
    return {"format": 1, "config": dataclasses.asdict(config)}


def read_manifest(root: str | os.PathLike) -> WorldDatasetConfig:
    """The configuration a world folder was written with (its world.json)."""
    path = pathlib.Path(root) / MANIFEST
    try:
        saved = json.loads(path.read_text())["config"]
        # settings added since the world was written keep their defaults, which reproduce it (the seed stream's
        # default does not: a world without one was drawn with the first)
        saved = {"seed_stream": 1, **saved}
        return WorldDatasetConfig(**{**saved, "world": world_from_dict(saved["world"])})
    except FileNotFoundError:
        raise InputError(
            path, "no world.json: closed-loop navigation needs the embedded world `swam world` wrote"
        ) from None
    except InputError as error:
        raise InputError(path, error.fault) from None
    except ValueError as error:
        raise InputError(
            path, f"not a world manifest of this version, or a setting out of its range: {error}"
        ) from None
    except (OSError, KeyError, TypeError) as error:
        raise InputError(path, f"not a world manifest of this version ({type(error).__name__}: {error})") from None


def scene_seeds(config: WorldDatasetConfig, names: list[str]) -> list[int]:
    """The scene (trajectory) seeds of the world's trajectories named `names`."""
    seeds = []
    for name in names:
        prefix, _, index = name.rpartition("_")
        if prefix != config.world.style or not index.isdigit():
            raise InputError(f"episode {name}", f"not a trajectory of this {config.world.style} world")
        seeds.append(trajectory_seed(config, int(index)))
    return seeds


def is_current(root: pathlib.Path, config: WorldDatasetConfig) -> bool:
    """Whether the folder was written with this configuration (a manifest from before a setting existed counts
    as written with its default)."""
    try:
        return read_manifest(root) == config
    except InputError:
        return False


def _write_trajectory(job: tuple[pathlib.Path, str, int, WorldConfig, int]) -> int:
    folder, name, seed, world, quality = job
    trajectory, rgb, depth = generate_trajectory(seed, world)
    write_trajectory(
        folder / name,
        [(encode_jpeg(frame, quality), "jpeg") for frame in rgb],
        trajectory.position,
        trajectory.yaw,
        list(depth),
    )
    return len(rgb)


def write_world(
    root: str | os.PathLike,
    config: WorldDatasetConfig,
    workers: int | None = None,
    on_trajectory: Callable[[int], None] | None = None,
) -> pathlib.Path:
    """Render and write the world to `root`, replacing what is there. Returns `root`."""
    root = pathlib.Path(root)
    with atomic_folder(root, "world dataset") as staging:
        total = config.train_trajectories + config.test_trajectories
        names = [trajectory_name(config, i) for i in range(total)]
        jobs = [
            (staging, names[i], trajectory_seed(config, i), config.world, config.jpeg_quality) for i in range(total)
        ]
        workers = workers or min(len(jobs), os.cpu_count() or 1)
        if workers > 1:
            with ProcessPoolExecutor(workers) as pool:
                for frames in pool.map(_write_trajectory, jobs, chunksize=4):
                    on_trajectory and on_trajectory(frames)
        else:
            for job in jobs:
                frames = _write_trajectory(job)
                on_trajectory and on_trajectory(frames)

        train, test = names[: config.train_trajectories], names[config.train_trajectories :]
        chosen = draw_query_starts({n: config.world.frames_per_trajectory for n in test}, config.queries, config.seed)
        write_splits(staging, config.name, {"train": train, "test": test}, [(n, k, HORIZON) for n, k in chosen])
        write_camera_json(staging, camera_intrinsics(config.world.camera))
        (staging / MANIFEST).write_text(json.dumps(manifest(config), indent=2))
    return root
