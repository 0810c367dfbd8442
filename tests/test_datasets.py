import pickle

import numpy as np
import pytest
import torch

from conftest import make_gnm_dataset
from swam_pipeline.datasets import actions
from swam_pipeline.datasets.gnm import GnmDataset
from swam_pipeline.datasets.specs import KNOWN_DATASETS, dataset_spec
from swam_pipeline.errors import InputError, MissingResourceError

SPACINGS = {
    "recon": 0.25,
    "scand": 0.38,
    "tartan_drive": 0.72,
    "sacson": 0.255,
    "go_stanford": 0.12,
    "synthetic": 0.25,
}


@pytest.mark.parametrize("name", sorted(SPACINGS))
def test_each_known_layout_reads(tmp_path, name):
    root = make_gnm_dataset(tmp_path / name, name=name)
    dataset = GnmDataset(dataset_spec(name), root)
    assert dataset.spec.metric_waypoint_spacing == SPACINGS[name]
    assert dataset.trajectory_names("train") == ["a0", "a1"]
    assert dataset.trajectory_names("test") == ["t0"]
    trajectory = dataset.load("a0")
    assert trajectory.num_frames == 14 and trajectory.position.shape == (14, 2) and trajectory.yaw.shape == (14,)
    assert all(p is not None for p in trajectory.image_paths) and trajectory.depth_paths is None


def test_splits_beside_the_data_folder_as_in_nwm(tmp_path):
    root = make_gnm_dataset(tmp_path / "data" / "scand", name="scand")
    (root / "data_splits").rename(tmp_path / "data" / "data_splits")
    assert GnmDataset(dataset_spec("scand"), root).trajectory_names("test") == ["t0"]


def test_own_robot_needs_its_spacing(tmp_path):
    root = make_gnm_dataset(tmp_path / "myrobot", name="myrobot")
    with pytest.raises(InputError, match="unknown dataset; .*SPACING=0.25"):
        dataset_spec("myrobot")
    dataset = GnmDataset(dataset_spec("myrobot", 0.3), root)
    assert dataset.spec.metric_waypoint_spacing == 0.3 and dataset.trajectory_names("train") == ["a0", "a1"]


def test_missing_splits_give_a_deterministic_split_and_say_so(tmp_path):
    lengths = {f"r{i}": 10 for i in range(10)}
    root = make_gnm_dataset(tmp_path / "recon", lengths=lengths, splits=False)
    first = GnmDataset(dataset_spec("recon"), root)
    second = GnmDataset(dataset_spec("recon"), root)
    assert first.trajectory_names("train") == second.trajectory_names("train")
    assert [len(first.trajectory_names(split)) for split in ("train", "val", "test")] == [7, 1, 2]
    for split in ("train", "val", "test"):
        assert first.trajectory_names(split) == second.trajectory_names(split)
    assert (
        sum(map(first.trajectory_names, ("train", "val", "test")), [])
        and len(set(sum(map(first.trajectory_names, ("train", "val", "test")), []))) == 10
    )
    assert "deterministic 80%/20%" in first.split_note and "1 training trajectories out as val" in first.split_note


def test_missing_dataset_says_where_and_what_layout(tmp_path):
    with pytest.raises(MissingResourceError, match=r"dataset 'recon' not found at .*nowhere.*traj_data.pkl.*RECON"):
        GnmDataset(dataset_spec("recon"), tmp_path / "nowhere")


def test_nwm_predefined_queries(tmp_path):
    root = make_gnm_dataset(tmp_path / "recon", eval_queries=[("t0", 0, 8, 8), ("t0", 4, 8, 8)])
    dataset = GnmDataset(dataset_spec("recon"), root)
    queries, source = dataset.eval_queries({"t0": 13})
    assert [(q.trajectory, q.start_index, q.goal_index) for q in queries] == [("t0", 0, 8), ("t0", 4, 12)]
    assert "navigation_eval.pkl" in source


@pytest.mark.parametrize(
    "entries, fault",
    [
        ([("t0", 5, 8, 8)], "past the end"),
        ([("zz", 0, 8, 8)], "not in the split of this file"),
        ([("t0", 0, 4, 8)], "one fixed distance"),
        ([("t0", 0, 4, 4)], "goal distance 4; the protocol's queries have the goal 8 steps ahead"),
        ({"t0": 1}, "expected a list"),
    ],
)
def test_bad_predefined_queries(tmp_path, entries, fault):
    root = make_gnm_dataset(tmp_path / "recon", eval_queries=entries)
    with pytest.raises(InputError, match=f"navigation_eval.pkl: .*{fault}"):
        GnmDataset(dataset_spec("recon"), root).eval_queries({"t0": 13})


def test_drawn_queries_are_deterministic_and_valid(gnm_dataset):
    dataset = GnmDataset(dataset_spec("recon"), gnm_dataset)
    queries, _ = dataset.eval_queries({"t0": 13}, count=3)
    assert queries == dataset.eval_queries({"t0": 13}, count=3)[0]
    assert len(queries) == 3 and all(q.goal_index == q.start_index + 8 <= 12 for q in queries)


def test_long_horizon_queries_are_drawn_apart_from_the_protocols(tmp_path):
    root = make_gnm_dataset(tmp_path / "recon", eval_queries=[("t0", 0, 8, 8)])
    dataset = GnmDataset(dataset_spec("recon"), root)
    queries, _ = dataset.eval_queries({"t0": 13}, count=3, horizon=12)
    # Drawn even where navigation_eval.pkl holds the 8-step queries; ids name the horizon.
    assert [(q.id, q.start_index, q.goal_index) for q in queries] == [("t0/0+12", 0, 12)]
    assert dataset.eval_queries({"t0": 13}, count=3, horizon=16)[0] == []


def _rewrite_pickle(folder, **data):
    with open(folder / "traj_data.pkl", "wb") as f:
        pickle.dump(data, f)


def test_trajectory_faults_name_the_file(gnm_dataset):
    dataset = GnmDataset(dataset_spec("recon"), gnm_dataset)
    (gnm_dataset / "a0" / "traj_data.pkl").unlink()
    with pytest.raises(InputError, match=r"a0/traj_data.pkl: missing traj_data.pkl"):
        dataset.load("a0")
    _rewrite_pickle(gnm_dataset / "a1", position=np.zeros((5, 2)), yaw=np.zeros(5))
    with pytest.raises(InputError, match=r"a1: images run to 11.jpg \(12 frames\) but traj_data.pkl has 5 poses"):
        dataset.load("a1")
    (gnm_dataset / "t0" / "traj_data.pkl").write_bytes(b"garbage")
    with pytest.raises(InputError, match=r"t0/traj_data.pkl: unreadable pickle"):
        dataset.load("t0")


def test_non_finite_poses_and_yaw_column(gnm_dataset):
    position = np.zeros((14, 2))
    position[3, 0] = np.nan
    yaw = np.zeros((14, 1))
    yaw[5, 0] = np.inf
    _rewrite_pickle(gnm_dataset / "a0", position=position, yaw=yaw)
    trajectory = GnmDataset(dataset_spec("recon"), gnm_dataset).load("a0")
    assert trajectory.bad_poses == [3, 5] and trajectory.yaw.shape == (14,)


def test_actions_follow_the_nwm_convention():
    # A robot at (1, 1) facing +y: a point 2 m further along +y is 2 m straight ahead.
    np.testing.assert_allclose(
        actions.to_local(np.array([[1.0, 3.0]]), np.array([1.0, 1.0]), np.pi / 2), [[2.0, 0.0]], atol=1e-12
    )
    position = np.stack([np.arange(10) * 0.5, np.zeros(10)], axis=1)
    waypoints = actions.segment_waypoints(position, np.zeros(10), 0, 8, 0.25)
    np.testing.assert_allclose(waypoints[:, 0], np.arange(1, 9) * 2.0)
    deltas = actions.waypoints_to_deltas(waypoints)
    np.testing.assert_allclose(actions.deltas_to_waypoints(deltas), waypoints)
    normalized = actions.normalize_deltas(deltas)
    np.testing.assert_allclose(normalized[0], [2 * (2.0 + 2.5) / 7.5 - 1, 0.0])
    np.testing.assert_allclose(actions.unnormalize_deltas(normalized), deltas)
    assert set(KNOWN_DATASETS) >= set(SPACINGS)
    # A model's output beyond [-1, 1] is clipped as the planner clips it before it becomes waypoints.
    beyond = torch.from_numpy(normalized).float()
    beyond[0, 0] = 3.0
    clipped = normalized.copy()
    clipped[0, 0] = 1.0
    np.testing.assert_allclose(
        actions.normalized_to_waypoints(beyond),
        actions.deltas_to_waypoints(actions.unnormalize_deltas(clipped)),
        atol=1e-6,
    )


def test_val_is_carved_from_train_deterministically_and_the_splits_are_disjoint(tmp_path):
    lengths = {f"r{i:02d}": 12 for i in range(30)}
    root = make_gnm_dataset(tmp_path / "recon", lengths=lengths, test=("r00", "r01", "r02"))
    first, second = GnmDataset(dataset_spec("recon"), root), GnmDataset(dataset_spec("recon"), root)
    splits = {split: first.trajectory_names(split) for split in ("train", "val", "test")}
    assert splits == {split: second.trajectory_names(split) for split in splits}
    assert len(splits["val"]) == 3 and len(splits["train"]) == 24 and splits["test"] == ["r00", "r01", "r02"]
    assert sorted(sum(splits.values(), [])) == sorted(lengths)  # every trajectory in exactly one split
    assert "held 3 of the 27 training trajectories out as val" in first.split_note
    # Each query split draws its own queries from its own trajectories only, deterministically.
    val_queries, _ = first.eval_queries(lengths, 10, "val")
    test_queries, _ = first.eval_queries(lengths, 10, "test")
    assert {q.trajectory for q in val_queries} <= set(splits["val"]) and {q.trajectory for q in test_queries} <= set(
        splits["test"]
    )
    assert val_queries == second.eval_queries(lengths, 10, "val")[0]


def test_a_datasets_own_val_split_is_used_and_overlaps_are_refused(tmp_path):
    lengths = {"a0": 12, "a1": 12, "a2": 12, "v0": 12, "t0": 12}
    root = make_gnm_dataset(tmp_path / "recon", lengths=lengths)
    base = root / "data_splits" / "recon"
    (base / "train" / "traj_names.txt").write_text("a0\na1\na2\n")
    (base / "val").mkdir()
    (base / "val" / "traj_names.txt").write_text("v0\n")
    dataset = GnmDataset(dataset_spec("recon"), root)
    assert (
        dataset.trajectory_names("val") == ["v0"]
        and dataset.trajectory_names("train") == ["a0", "a1", "a2"]
        and not dataset.split_note
    )
    (base / "val" / "traj_names.txt").write_text("v0\na1\n")
    with pytest.raises(InputError, match="'a1' is in both the train and the val split"):
        GnmDataset(dataset_spec("recon"), root)


def test_a_rescaled_path_covers_the_same_ground_in_eight_steps():
    position = np.stack([np.arange(17) * 0.3, np.zeros(17)], 1)
    yaw = np.zeros(17)
    np.testing.assert_allclose(
        actions.rescaled_waypoints(position[:9], yaw[:9], 0.25), actions.segment_waypoints(position, yaw, 0, 8, 0.25)
    )
    doubled = actions.rescaled_waypoints(position, yaw, 0.25)  # 16 frames in 8 steps: twice as fast
    np.testing.assert_allclose(doubled[:, 0], np.arange(1, 9) * 0.6 / 0.25)
    half = actions.rescaled_waypoints(position[:5], yaw[:5], 0.25)  # 4 frames in 8 steps: between the frames
    np.testing.assert_allclose(half[:, 0], np.arange(1, 9) * 0.15 / 0.25)
    turned = actions.rescaled_waypoints(position[:9], np.full(9, np.pi / 2), 0.3)  # in the start's frame
    np.testing.assert_allclose(turned, np.stack([np.zeros(8), -np.arange(1, 9)], 1), atol=1e-12)


def test_rescaled_goal_actions_of_all_goals_at_once_equal_each_goals_own():
    """One pass for every goal of a segment gives each goal's rescaled path, and leaves out the goals whose frames are
    not all there (a skipped frame, the episode's end)."""
    from types import SimpleNamespace

    from swam_pipeline.latents import rescaled_goal_actions

    rng = np.random.default_rng(3)
    position, yaw = np.cumsum(rng.normal(0.2, 0.1, (30, 2)), axis=0), np.cumsum(rng.normal(0, 0.2, 30))
    skipped = 22
    rows = {index: index for index in range(30) if index != skipped}
    frames = SimpleNamespace(index_of=rows.__getitem__, position=position, yaw=yaw)
    start, steps = 3, (5, 6, 7, 9, 12, 18, 19, 25)
    goals = rescaled_goal_actions(frames, start, 0.25, steps)
    assert list(goals) == [5, 6, 7, 9, 12, 18]  # 19 and 25 reach past the skipped frame 22
    for k, deltas in goals.items():
        path = actions.rescaled_waypoints(position[start : start + k + 1], yaw[start : start + k + 1], 0.25)
        np.testing.assert_allclose(deltas, actions.normalize_deltas(actions.waypoints_to_deltas(path)), atol=1e-12)
