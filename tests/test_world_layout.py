import dataclasses
import filecmp

import numpy as np
import pytest

from stages.cli import main
from swam_pipeline.datasets.gnm import GnmDataset
from swam_pipeline.datasets.specs import dataset_spec
from swam_pipeline.decode import read_depth_png
from swam_pipeline.world import generate_trajectory
from swam_pipeline.world.config import CameraConfig, WorldConfig
from swam_pipeline.world.layout import WorldDatasetConfig, is_current, trajectory_seed, write_world

SMALL = WorldDatasetConfig(
    world=WorldConfig(camera=CameraConfig(width=32, height=24), frames_per_trajectory=12),
    train_trajectories=3,
    test_trajectories=2,
    queries=5,
)


def test_world_is_deterministic_on_disk(tmp_path):
    first = write_world(tmp_path / "a", SMALL, workers=1)
    second = write_world(tmp_path / "b", SMALL, workers=2)
    comparison = filecmp.dircmp(first, second)
    files = [p.relative_to(first) for p in first.rglob("*") if p.is_file()]
    assert len(files) == 5 * (12 * 2 + 1) + 2 + 1 + 2 + 1  # ... and the .swam_output mark
    _, mismatch, errors = filecmp.cmpfiles(first, second, files, shallow=False)
    assert not mismatch and not errors and not comparison.left_only and not comparison.right_only
    other = write_world(tmp_path / "c", WorldDatasetConfig(**{**SMALL.__dict__, "seed": 1}), workers=1)
    assert (other / "outdoor_00000" / "0.jpg").read_bytes() != (first / "outdoor_00000" / "0.jpg").read_bytes()


def test_world_reads_as_a_dataset_with_true_depth_and_poses(tmp_path):
    root = write_world(tmp_path / "synthetic", SMALL, workers=1)
    dataset = GnmDataset(dataset_spec("synthetic"), root)
    assert sorted(dataset.trajectory_names("train") + dataset.trajectory_names("val")) == [
        "outdoor_00000",
        "outdoor_00001",
        "outdoor_00002",
    ]
    assert (
        len(dataset.trajectory_names("val")) == 1
        and "held 1 of the 3 training trajectories out as val" in dataset.split_note
    )
    trajectory = dataset.load("outdoor_00003")
    expected, _, depth = generate_trajectory(trajectory_seed(SMALL, 3), SMALL.world)
    np.testing.assert_array_equal(trajectory.position, expected.position)
    np.testing.assert_array_equal(trajectory.yaw, expected.yaw)
    stored = read_depth_png(trajectory.depth_paths[5])
    finite = np.isfinite(depth[5]) & (depth[5] < 65)
    assert np.array_equal(np.isfinite(stored), finite)
    np.testing.assert_allclose(stored[finite], depth[5][finite], atol=0.0006)
    queries, source = dataset.eval_queries({n: 12 for n in dataset.trajectory_names("test")})
    assert len(queries) == 5 and "navigation_eval.pkl" in source
    assert dataset.camera_intrinsics().cx == 15.5


def test_interrupted_world_leaves_nothing_and_keeps_the_old_one(tmp_path):
    root = write_world(tmp_path / "synthetic", SMALL, workers=1)
    calls = []

    def interrupt(frames):
        calls.append(frames)
        if len(calls) == 2:
            raise KeyboardInterrupt

    changed = WorldDatasetConfig(**{**SMALL.__dict__, "seed": 7})
    with pytest.raises(KeyboardInterrupt):
        write_world(root, changed, workers=1, on_trajectory=interrupt)
    assert is_current(root, SMALL) and not is_current(root, changed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["synthetic"]


def test_world_stage_skips_when_current(tmp_path, capsys):
    args = [
        "world",
        "--preset",
        "micro",
        "--out",
        str(tmp_path / "w"),
        "--train",
        "2",
        "--test",
        "1",
        "--frames",
        "10",
        "--size",
        "32x24",
    ]
    assert main(args) == 0
    stamp = (tmp_path / "w" / "world.json").stat().st_mtime_ns
    assert main(args) == 0
    assert "up to date" in capsys.readouterr().err
    assert (tmp_path / "w" / "world.json").stat().st_mtime_ns == stamp
    with pytest.raises(SystemExit) as refused:
        main(args[:-1] + ["wide"])
    assert refused.value.code == 2
    assert "argument --size: expected WIDTHxHEIGHT" in capsys.readouterr().err


def test_decoded_world_passes_mcapcheck(tmp_path, mcapcheck):
    root = write_world(tmp_path / "synthetic", SMALL, workers=1)
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(tmp_path / "run")]) == 0
    report = mcapcheck(tmp_path / "run" / "01_decoded.mcap")
    topics = {c["topic"]: c["decoded"] for c in report["channels"]}
    assert topics["/camera/image"] == topics["/camera/depth"] == 5 * 12 and "/camera/calibration" in topics


def _default_run_worlds(seed_stream: int) -> list[WorldDatasetConfig]:
    """The worlds `make pipeline` renders: the mix's four styles and the zero-shot style (the Makefile's arguments)."""
    import argparse
    import dataclasses

    from stages.world import add_arguments, config_from_args

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    commands = [
        f"--style {style} --train 150 --test 15 --queries 25" for style in ("outdoor", "sidewalk", "offroad", "indoor")
    ] + ["--style corridor --train 1 --test 30 --queries 30"]
    configs = [config_from_args(parser.parse_args(command.split())) for command in commands]
    return [dataclasses.replace(config, seed_stream=seed_stream) for config in configs]


def _trajectories_sharing_their_draws(worlds: list[WorldDatasetConfig]) -> list[tuple[str, str]]:
    """Pairs of trajectories whose scene and drive draws are the same (every draw comes from the trajectory seed)."""
    first_named: dict[int, str] = {}
    shared = []
    for world in worlds:
        for index in range(world.train_trajectories + world.test_trajectories):
            name = f"{world.world.style}/{'train' if index < world.train_trajectories else 'test'}/{index}"
            seed = trajectory_seed(world, index)
            if seed in first_named:
                shared.append((first_named[seed], name))
            first_named.setdefault(seed, name)
    return shared


def test_no_two_trajectories_of_the_default_run_share_their_route_or_speeds():
    assert _trajectories_sharing_their_draws(_default_run_worlds(2)) == []
    # the check finds what the first seed stream did: trajectory i drew the same in every style
    shared = _trajectories_sharing_their_draws(_default_run_worlds(1))
    assert ("outdoor/train/0", "sidewalk/train/0") in shared and ("outdoor/train/1", "corridor/test/1") in shared


def test_styles_drive_their_own_routes_and_speeds():
    from swam_pipeline.world.robot import drive
    from swam_pipeline.world.scene import make_scene
    from swam_pipeline.world.style import load_style

    def driven(style: str, seed_stream: int):
        world = dataclasses.replace(load_style(style).world, frames_per_trajectory=12)
        config = WorldDatasetConfig(world=world, train_trajectories=2, test_trajectories=1, seed_stream=seed_stream)
        seed = trajectory_seed(config, 0)
        return drive(make_scene(seed, world), seed, world)

    old_outdoor, old_indoor = driven("outdoor", 1), driven("indoor", 1)
    assert np.allclose(np.diff(old_outdoor.yaw), np.diff(old_indoor.yaw))  # the defect the second stream removes
    outdoor, indoor = driven("outdoor", 2), driven("indoor", 2)
    assert not np.allclose(np.diff(outdoor.yaw), np.diff(indoor.yaw))
    assert not np.allclose(outdoor.speed, indoor.speed)


def test_a_world_written_before_the_seed_stream_reads_as_the_first(tmp_path):
    import json

    from swam_pipeline.errors import InputError
    from swam_pipeline.world.layout import read_manifest

    root = write_world(tmp_path / "w", SMALL, workers=1)
    manifest = json.loads((root / "world.json").read_text())
    del manifest["config"]["seed_stream"]
    (root / "world.json").write_text(json.dumps(manifest))
    assert read_manifest(root).seed_stream == 1 and not is_current(root, SMALL)
    manifest["config"]["seed_stream"] = 9
    (root / "world.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=r"world\.json: .*9 is not one of"):
        read_manifest(root)
