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
    assert len(files) == 5 * (12 * 2 + 1) + 2 + 1 + 2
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
    expected, _, depth = generate_trajectory(trajectory_seed(SMALL.seed, 3), SMALL.world)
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
    assert main(args[:-1] + ["wide"]) == 2
    assert "--size wide: expected WIDTHxHEIGHT" in capsys.readouterr().err


def test_decoded_world_passes_mcapcheck(tmp_path, mcapcheck):
    root = write_world(tmp_path / "synthetic", SMALL, workers=1)
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(tmp_path / "run")]) == 0
    report = mcapcheck(tmp_path / "run" / "01_decoded.mcap")
    topics = {c["topic"]: c["decoded"] for c in report["channels"]}
    assert topics["/camera/image"] == topics["/camera/depth"] == 5 * 12 and "/camera/calibration" in topics
