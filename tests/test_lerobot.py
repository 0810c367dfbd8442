"""LeRobot datasets in and out: export a decoded run, decode the export back, and read datasets laid out as LeRobot
writes them (v2.1 and v3.0, AV1 and H.264), bad ones answered with one-line errors or counted skips."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np
import pytest

pytest.importorskip("av")
pytest.importorskip("pyarrow")

import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from conftest import small_world  # noqa: E402
from stages.cli import main  # noqa: E402
from swam_pipeline.datasets.lerobot import LeRobotFolder, LeRobotOptions, read_info  # noqa: E402
from swam_pipeline.datasets.lerobot.reader import heading_agreement, integrate_velocity  # noqa: E402
from swam_pipeline.datasets.lerobot.video import VideoWriter, decode_video  # noqa: E402
from swam_pipeline.datasets.specs import dataset_spec  # noqa: E402
from swam_pipeline.decode.compare import compare_decoded  # noqa: E402
from swam_pipeline.errors import InputError  # noqa: E402
from swam_pipeline.mcap_io import ChannelReader  # noqa: E402
from swam_pipeline.world.layout import write_world  # noqa: E402


@pytest.fixture(scope="module")
def decoded_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lerobot")
    root = write_world(tmp / "synthetic", small_world(test_trajectories=2, queries=3), workers=1)
    run = tmp / "run"
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(run)]) == 0
    return run


def _export(run: pathlib.Path, out: pathlib.Path, *flags) -> pathlib.Path:
    assert main(["export-lerobot", "--run-dir", str(run), "--out", str(out), *flags]) == 0
    return out


def _decode(dataset: pathlib.Path, run: pathlib.Path, *flags) -> pathlib.Path:
    assert main(["decode", "--data", "synthetic", "--lerobot", str(dataset), "--run-dir", str(run), *flags]) == 0
    return run / "01_decoded.mcap"


@pytest.mark.parametrize("version,codec", [("v3.0", "av1"), ("v3.0", "h264"), ("v2.1", "av1"), ("v2.1", "h264")])
def test_export_then_decode_gives_the_run_back(decoded_run, tmp_path, version, codec, mcapcheck):
    dataset = _export(decoded_run, tmp_path / "export", "--codec", codec, "--codebase-version", version)
    info = read_info(dataset)
    assert info.version == version and info.fps == 4
    assert info.features["observation.images.front"]["info"]["video.codec"] == codec
    assert info.features["observation.state"]["names"] == ["x", "y", "yaw"]
    copy = _decode(dataset, tmp_path / "copy")
    difference = compare_decoded(ChannelReader(decoded_run / "01_decoded.mcap"), ChannelReader(copy)).summary()
    assert difference["episodes"] == 5 and difference["missing_episodes"] == difference["missing_frames"] == 0
    assert difference["frames"] == 60 and difference["resized_frames"] == 0
    assert difference["queries_equal"] and difference["split_changes"] == difference["description_changes"] == 0
    assert difference["pose_error_m"] < 1e-9 and difference["yaw_error_rad"] < 1e-9
    assert difference["depth_error_m"] <= 5e-4 and difference["depth_returns_equal"]  # millimetre PNGs
    assert difference["psnr_db_min"] > 24, difference  # the codec's loss, beside the JPEGs' on both ends
    mcapcheck(copy)


def test_v30_keeps_several_episodes_a_file_and_offsets_their_videos(decoded_run, tmp_path):
    dataset = _export(decoded_run, tmp_path / "export")
    episodes = pq.read_table(next((dataset / "meta" / "episodes").glob("chunk-*/file-*.parquet"))).to_pylist()
    assert len(episodes) == 5 and {e["data/file_index"] for e in episodes} == {0}
    assert [e["dataset_from_index"] for e in episodes] == [0, 12, 24, 36, 48]
    starts = [e["videos/observation.images.front/from_timestamp"] for e in episodes]
    assert starts == [0.0, 3.0, 6.0, 9.0, 12.0]  # 12 frames at 4 fps each, end to end in one file
    video = dataset / "videos" / "observation.images.front" / "chunk-000" / "file-000.mp4"
    assert len(list(decode_video(video))) == 60
    table = pq.read_table(dataset / "data" / "chunk-000" / "file-000.parquet")
    assert table.num_rows == 60 and sorted(set(table.column("episode_index").to_pylist())) == [0, 1, 2, 3, 4]
    stats = json.loads((dataset / "meta" / "stats.json").read_text())
    assert np.array(stats["observation.images.front"]["mean"]).shape == (3, 1, 1)
    assert stats["observation.state"]["count"] == [60]


def test_export_refuses_to_replace_a_folder_it_did_not_write(decoded_run, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    assert main(["export-lerobot", "--run-dir", str(decoded_run), "--out", str(mine)]) != 0
    assert (mine / "notes.txt").read_text() == "keep me"


def _break_one_episode(dataset: pathlib.Path, how: str) -> None:
    """v2.1 export: episode 1's video deleted, or its table's timestamps moved half a frame off the video."""
    if how == "missing video":
        next(dataset.glob("videos/chunk-000/*/episode_000001.mp4")).unlink()
        return
    path = dataset / "data" / "chunk-000" / "episode_000001.parquet"
    table = pq.read_table(path)
    shifted = pa.array(np.asarray(table.column("timestamp").to_numpy()) + 0.125, pa.float32())
    pq.write_table(table.set_column(table.column_names.index("timestamp"), "timestamp", shifted), path)


@pytest.mark.parametrize("how,fault", [("missing video", "missing video file"), ("timestamps", "disagree")])
def test_a_bad_episode_is_skipped_and_counted(decoded_run, tmp_path, capsys, how, fault):
    dataset = _export(decoded_run, tmp_path / "export", "--codebase-version", "v2.1")
    _break_one_episode(dataset, how)
    capsys.readouterr()
    _decode(dataset, tmp_path / "copy")
    output = capsys.readouterr().err
    assert "4 episodes read (1 skipped)" in output and "1 warning" in output
    assert fault in output and "episode_000001" in output


@pytest.mark.parametrize("how,fault", [("missing video", "missing video file"), ("timestamps", "disagree")])
def test_a_bad_single_episode_is_a_one_line_error(decoded_run, tmp_path, how, fault):
    dataset = _export(decoded_run, tmp_path / "export", "--codebase-version", "v2.1")
    lines = (dataset / "meta" / "episodes.jsonl").read_text().splitlines()
    (dataset / "meta" / "episodes.jsonl").write_text(lines[1] + "\n")
    _break_one_episode(dataset, how)
    with pytest.raises(InputError, match=fault) as error:
        LeRobotFolder(dataset, dataset_spec("synthetic"))
    assert "\n" not in str(error.value) and "episode_000001" in str(error.value)


def test_a_feature_info_names_but_the_table_lacks_is_an_error(decoded_run, tmp_path):
    dataset = _export(decoded_run, tmp_path / "export")
    path = dataset / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    pq.write_table(table.drop(["observation.state"]), path)
    with pytest.raises(InputError, match="no column observation.state, which meta/info.json lists as a feature"):
        LeRobotFolder(dataset, dataset_spec("synthetic"))
    with pytest.raises(InputError, match="no feature 'observation.images.left'"):
        LeRobotFolder(dataset, dataset_spec("synthetic"), LeRobotOptions(camera="observation.images.left"))


def test_a_foreign_version_or_folder_is_a_one_line_error(tmp_path):
    (tmp_path / "old" / "meta").mkdir(parents=True)
    (tmp_path / "old" / "meta" / "info.json").write_text(json.dumps({"codebase_version": "v1.6", "fps": 10}))
    with pytest.raises(InputError, match="codebase_version 'v1.6'"):
        read_info(tmp_path / "old")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="meta/info.json: missing"):
        read_info(tmp_path / "empty")


def _foreign_v21(
    root: pathlib.Path, fps: int, episodes: int = 5, frames: int = 60, version: str = "v2.1"
) -> list[np.ndarray]:
    """A v2.1 dataset as the Open X-Embodiment ports lay theirs out: one camera, observation.state of 9 unnamed
    columns (motor_0..motor_8) with x, y and yaw in columns 3, 5 and 8; returns each episode's [T, 3] poses."""
    (root / "meta").mkdir(parents=True)
    rng = np.random.default_rng(1)
    poses, lines = [], []
    for episode in range(episodes):
        t = np.arange(frames) / fps
        yaw = 0.3 * np.sin(0.5 * t + episode)
        x = np.concatenate([[0], np.cumsum(0.3 / fps * np.cos(yaw[:-1]))])
        y = np.concatenate([[0], np.cumsum(0.3 / fps * np.sin(yaw[:-1]))])
        state = rng.normal(size=(frames, 9))
        state[:, 3], state[:, 5], state[:, 8] = x, y, yaw
        poses.append(np.stack([x, y, yaw], 1))
        data = root / "data" / "chunk-000" / f"episode_{episode:06d}.parquet"
        data.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(
            pa.table(
                {
                    "observation.state": pa.array(state.astype(np.float32).tolist(), pa.list_(pa.float32())),
                    "timestamp": pa.array(t, pa.float32()),
                    "frame_index": pa.array(np.arange(frames)),
                    "episode_index": pa.array(np.full(frames, episode)),
                    "index": pa.array(episode * frames + np.arange(frames)),
                    "task_index": pa.array(np.zeros(frames, np.int64)),
                }
            ),
            data,
        )
        video = root / "videos" / "chunk-000" / "observation.images.image" / f"episode_{episode:06d}.mp4"
        video.parent.mkdir(parents=True, exist_ok=True)
        writer = VideoWriter(video, fps, "av1")
        for i in range(frames):
            writer.add(i, np.full((24, 32, 3), (i * 4) % 256, np.uint8))
        writer.close()
        lines.append(json.dumps({"episode_index": episode, "tasks": ["navigate"], "length": frames}))
    (root / "meta" / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    motors = {"dtype": "float32", "shape": [9], "names": {"motors": [f"motor_{i}" for i in range(9)]}}
    features = {
        "observation.images.image": {"dtype": "video", "shape": [24, 32, 3], "names": ["height", "width", "channel"]},
        "observation.state": motors,
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    }
    info = {
        "codebase_version": version,
        "fps": fps,
        "chunks_size": 1000,
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": features,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info))
    return poses


@pytest.mark.parametrize("version", ["v2.0", "v2.1"])
def test_a_foreign_dataset_finds_its_pose_columns_and_rate(tmp_path, version):
    poses = _foreign_v21(tmp_path / "ports", fps=12, version=version)
    path = tmp_path / "ports" / "data" / "chunk-000" / "episode_000000.parquet"
    table = pq.read_table(path)
    state = np.array(table.column("observation.state").to_pylist())
    state[6, 8] = np.nan  # one missing yaw (a sampled row) must not rule out the right columns
    column = pa.array(state.astype(np.float32).tolist(), pa.list_(pa.float32()))
    pq.write_table(table.set_column(0, "observation.state", column), path)
    folder = LeRobotFolder(tmp_path / "ports", dataset_spec("recon"))
    assert folder.stride == 3 and folder.rate_hz == 4.0  # 12 fps sampled every 3rd frame
    assert "columns [3, 5, 8]" in folder.tally.pose_note and "found from the motion" in folder.tally.pose_note
    ((spec, _, source),) = folder.sources
    assert spec.name == "recon" and spec.rate_hz == 4.0 and source.split_note.startswith("no data_splits/recon")
    names = [n for split in ("train", "val", "test") for n in source.trajectory_names(split)]
    assert sorted(names) == [f"episode_{i:06d}" for i in range(5)]
    trajectory = source.load("episode_000002")
    assert np.flatnonzero(np.isnan(source.load("episode_000000").yaw)).tolist() == [2]  # row 6: a pose decode skips
    assert trajectory.num_frames == 20
    np.testing.assert_allclose(trajectory.position, poses[2][::3, :2], atol=1e-5)
    np.testing.assert_allclose(trajectory.yaw, poses[2][::3, 2], atol=1e-6)
    queries, origin = source.eval_queries({n: source.load(n).num_frames for n in names}, 3, "test")
    assert len(queries) == 3 and "drawn with seed" in origin
    given = LeRobotFolder(tmp_path / "ports", dataset_spec("recon"), LeRobotOptions(pose="observation.state:3,5,8"))
    assert "as given" in given.tally.pose_note


def test_a_state_whose_columns_never_turn_with_the_motion_asks_for_pose_flags(tmp_path):
    _foreign_v21(tmp_path / "ports", fps=4)
    for path in (tmp_path / "ports" / "data" / "chunk-000").glob("*.parquet"):
        table = pq.read_table(path)
        state = np.array(table.column("observation.state").to_pylist())
        state[:, 8] = np.random.default_rng(2).uniform(-np.pi, np.pi, len(state))  # the yaw made noise
        column = pa.array(state.astype(np.float32).tolist(), pa.list_(pa.float32()))
        pq.write_table(table.set_column(0, "observation.state", column), path)
    with pytest.raises(InputError, match="cannot tell which columns of observation.state hold x, y and yaw"):
        LeRobotFolder(tmp_path / "ports", dataset_spec("recon"))


def test_integrated_velocity_drives_a_circle():
    period, speed, rate = 0.25, 1.0, 0.5
    position, yaw = integrate_velocity(np.full(41, speed), np.full(41, rate), period)
    radius = speed / rate
    # constant speed and turn rate: every pose lies on the circle through the origin centred at (0, radius)
    np.testing.assert_allclose(np.hypot(position[:, 0], position[:, 1] - radius), radius, atol=1e-12)
    np.testing.assert_allclose(yaw[-1], rate * period * 40)
    agreement, moving = heading_agreement(position, yaw)
    assert moving == 40 and agreement > 0.99
    assert math.isclose(heading_agreement(position, yaw + np.pi)[0], -agreement, rel_tol=1e-9)


def test_velocity_is_integrated_over_the_time_between_rows_across_a_gap(tmp_path):
    _foreign_v21(tmp_path / "ports", fps=12, episodes=1)
    path = tmp_path / "ports" / "data" / "chunk-000" / "episode_000000.parquet"
    table = pq.read_table(path)
    speed, rate = 0.6, 0.4
    state = np.array(table.column("observation.state").to_pylist())
    state[:, 0], state[:, 1] = speed, rate
    table = table.set_column(
        0, "observation.state", pa.array(state.astype(np.float32).tolist(), pa.list_(pa.float32()))
    )
    kept = np.setdiff1d(np.arange(len(state)), np.arange(7, 12))  # rows 7-11 lost, sampled frame 9 among them
    pq.write_table(table.take(kept), path)
    options = LeRobotOptions(velocity="observation.state:0,1")
    ((_, _, source),) = LeRobotFolder(tmp_path / "ports", dataset_spec("recon"), options).sources
    trajectory = source.load("episode_000000")
    numbers = np.flatnonzero(np.isfinite(trajectory.yaw))
    assert 3 not in numbers and {2, 4} <= set(numbers)  # frame 9 (sampled row 3) is missing, its neighbours are not
    t = numbers * 3 / 12  # the sampled rows' times: the robot kept driving through the gap
    radius = speed / rate
    np.testing.assert_allclose(trajectory.yaw[numbers], rate * t, atol=1e-5)
    expected = np.stack([radius * np.sin(rate * t), radius * (1 - np.cos(rate * t))], axis=1)
    np.testing.assert_allclose(trajectory.position[numbers], expected, atol=1e-5)


def test_lerobot_itself_loads_the_export(decoded_run, tmp_path):
    """LeRobot's own loader, where it imports (docs/datasets.md: lerobot 0.3.2 installs beside torch 2.13 but the
    registry's torchvision build does not load against it; 0.4, which reads v3.0, needs torch < 2.11)."""
    try:
        import lerobot
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError:
        pytest.skip("lerobot is not installed")
    except RuntimeError as error:  # torchvision's operators missing from this torch build
        pytest.skip(f"lerobot does not import beside this torch ({str(error).splitlines()[0]})")
    major_minor = tuple(int(part) for part in lerobot.__version__.split(".")[:2])
    version = "v3.0" if major_minor >= (0, 4) else "v2.1"
    dataset = _export(decoded_run, tmp_path / "export", "--codebase-version", version)
    loaded = LeRobotDataset("local/swam_export", root=dataset, video_backend="pyav")
    assert loaded.num_episodes == 5 and loaded.num_frames == 60 and loaded.fps == 4
    item = loaded[13]
    assert tuple(item["observation.images.front"].shape) == (3, 32, 32)
    assert int(item["episode_index"]) == 1 and int(item["frame_index"]) == 1


def test_the_export_passes_lerobots_own_consistency_checks(decoded_run, tmp_path):
    """What LeRobot checks when it loads a v3.0 dataset (check_timestamps_sync and decode_video_frames, tolerance_s
    1e-4): each episode's timestamps one period apart from 0, its video frames at from_timestamp + timestamp, and the
    table's columns the features info.json declares."""
    dataset = _export(decoded_run, tmp_path / "export")
    info = json.loads((dataset / "meta" / "info.json").read_text())
    table = pq.read_table(dataset / "data" / "chunk-000" / "file-000.parquet")
    assert set(table.column_names) == {k for k, f in info["features"].items() if f["dtype"] != "video"}
    assert table.schema.field("observation.state").type == pa.list_(pa.float64(), 3)
    assert table.schema.field("action").type == pa.list_(pa.float32(), 3)
    assert table.column("index").to_pylist() == list(range(info["total_frames"]))
    episodes = pq.read_table(dataset / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert len(episodes) == info["total_episodes"] and sum(e["length"] for e in episodes) == info["total_frames"]
    key = "observation.images.front"
    video = dataset / "videos" / key / "chunk-000" / "file-000.mp4"
    frame_times = np.array([t for t, _ in decode_video(video)])
    for episode in episodes:
        rows = table.slice(episode["dataset_from_index"], episode["length"])
        assert set(rows.column("episode_index").to_pylist()) == {episode["episode_index"]}
        assert rows.column("frame_index").to_pylist() == list(range(episode["length"]))
        timestamps = rows.column("timestamp").to_numpy().astype(np.float64)
        np.testing.assert_allclose(np.diff(timestamps), 1 / info["fps"], atol=1e-4)
        wanted = episode[f"videos/{key}/from_timestamp"] + timestamps
        assert np.abs(frame_times[:, None] - wanted[None]).min(axis=0).max() < 1e-4
        assert episode[f"videos/{key}/to_timestamp"] == pytest.approx(wanted[-1] + 1 / info["fps"])
    assert not any(np.isnan(v).any() for v in (np.array(table.column("action").to_pylist()),))


def test_a_trajectory_with_a_missing_frame_is_written_in_pieces_and_read_back_whole(tmp_path):
    root = write_world(tmp_path / "synthetic", small_world(test_trajectories=2, queries=3), workers=1)
    name = sorted(p.parent.name for p in root.glob("*/traj_data.pkl"))[0]
    for index in (5, 11):  # truncated: decode skips frames 5 and 11 (the last) with a warning
        image = root / name / f"{index}.jpg"
        image.write_bytes(image.read_bytes()[:200])
    run = tmp_path / "run"
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(run)]) == 0
    dataset = _export(run, tmp_path / "export")
    episodes = pq.read_table(next((dataset / "meta" / "episodes").glob("chunk-*/file-*.parquet"))).to_pylist()
    pieces = [(e["swam/first_frame"], e["length"]) for e in episodes if e["swam/name"] == name]
    assert pieces == [(0, 5), (6, 5)]
    copy = _decode(dataset, tmp_path / "copy")
    skipped = {e.name: list(e.skipped_frames) for e in ChannelReader(copy).episodes()}
    assert skipped[name] == [5, 11] and len(skipped) == 5  # the trajectory keeps its 12 frames, the last skipped
    difference = compare_decoded(ChannelReader(run / "01_decoded.mcap"), ChannelReader(copy)).summary()
    assert difference["queries_equal"] and difference["frames"] == 58 and difference["pose_error_m"] < 1e-9
    assert difference["description_changes"] == difference["missing_frames"] == difference["resized_frames"] == 0


def test_an_export_in_pieces_read_at_half_its_rate_keeps_each_frame_in_its_place(tmp_path):
    config = small_world(test_trajectories=2, queries=3)
    config = dataclasses.replace(config, world=dataclasses.replace(config.world, frames_per_trajectory=20))
    root = write_world(tmp_path / "synthetic", config, workers=1)
    name = sorted(p.parent.name for p in root.glob("*/traj_data.pkl"))[0]
    for index in (5, 19):  # two pieces, frames 0-4 and 6-18, the second with swam/first_frame 6
        image = root / name / f"{index}.jpg"
        image.write_bytes(image.read_bytes()[:200])
    run = tmp_path / "run"
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(run)]) == 0
    dataset = _export(run, tmp_path / "export")
    spec = dataset_spec("synthetic")
    ((_, _, whole),) = LeRobotFolder(dataset, spec).sources
    half = LeRobotFolder(dataset, dataclasses.replace(spec, rate_hz=spec.rate_hz / 2))
    assert half.stride == 2
    ((_, _, source),) = half.sources
    full, sampled = whole.load(name), source.load(name)
    assert sampled.num_frames == 10  # of the trajectory's 20; frames 5 and 19 fall between the sampled ones
    np.testing.assert_array_equal(sampled.position, full.position[::2])
    np.testing.assert_array_equal(sampled.yaw, full.yaw[::2])
    assert sampled.jpeg_frames == full.jpeg_frames[::2] and None not in sampled.jpeg_frames
    names = [n for split in ("train", "val", "test") for n in source.trajectory_names(split)]
    queries, origin = source.eval_queries({n: source.load(n).num_frames for n in names}, 3, "test")
    assert "drawn with seed" in origin  # the exported queries are 8 of the export's frames apart, not 8 of these


def test_the_round_trip_bench_scores_the_copy_with_the_runs_own_models(tmp_path):
    import importlib.util

    from conftest import ROOT, micro_run

    run = micro_run(tmp_path, small_world(test_trajectories=2, queries=3), "refine")
    assert (
        main(["baselines", "--run-dir", str(run), "--preset", "micro", "--methods", "mean_path,gnm", "--seeds", "1"])
        == 0
    )
    assert main(["score", "--run-dir", str(run), "--no-diagnostics"]) == 0
    spec = importlib.util.spec_from_file_location(
        "bench_lerobot_roundtrip", ROOT / "bench" / "bench_lerobot_roundtrip.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    result = bench.main(
        ["--run-dir", str(run), "--methods", "mean_path,gnm", "--seeds", "3", "--out", str(tmp_path / "r.jsonl")]
    )
    assert result["frames"]["queries_equal"] and result["frames"]["pose_error_m"] == 0
    assert set(result["ate"]) >= {"swam", "gnm", "mean_path", "oracle_goal_pose"}
    assert (
        result["ate"]["mean_path"]["max_abs_gap"] == 0 and result["ate"]["swam"]["plans"] == 3
    )  # the run sampled one seed a query
    assert json.loads((tmp_path / "r.jsonl").read_text())["codec"] == "av1"


def test_make_pipeline_decodes_a_lerobot_folder_into_its_own_run(tmp_path):
    import subprocess

    from conftest import ROOT

    dry = subprocess.run(
        ["make", "-n", "pipeline", "DATA=berkeley_gnm_recon", f"LEROBOT={tmp_path}", "VENV=.venv"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert (
        f'decode --data berkeley_gnm_recon --lerobot "{tmp_path}" --run-dir "runs/berkeley_gnm_recon_lerobot"' in dry
    )
    assert "world --preset" not in dry  # nothing rendered: the folder is the data


def test_a_mix_of_worlds_sharing_a_dataset_name_keeps_each_ones_spacing_and_camera(tmp_path):
    import dataclasses

    base = small_world(test_trajectories=2, queries=3)
    roots = []
    for style, spacing, fov in (("outdoor", 0.25, 110.0), ("offroad", 0.72, 90.0)):
        world = dataclasses.replace(
            base.world,
            style=style,
            waypoint_spacing_m=spacing,
            camera=dataclasses.replace(base.world.camera, fov_deg=fov),
        )
        roots.append(write_world(tmp_path / style, dataclasses.replace(base, world=world), workers=1))
    run = tmp_path / "run"
    sources = [flag for root in roots for flag in ("--data-dir", str(root))]
    assert main(["decode", "--data", "synthetic", *sources, "--queries", "3", "--run-dir", str(run)]) == 0
    dataset = _export(run, tmp_path / "export")
    copy = _decode(dataset, tmp_path / "copy")
    difference = compare_decoded(ChannelReader(run / "01_decoded.mcap"), ChannelReader(copy)).summary()
    assert difference["episodes"] == 10 and difference["description_changes"] == 0 and difference["queries_equal"]
    spacings = lambda path: [(e.name, e.index, e.metric_waypoint_spacing) for e in ChannelReader(path).episodes()]  # noqa: E731
    assert spacings(copy) == spacings(run / "01_decoded.mcap")  # the same order, each style its own spacing
    calibrations = lambda path: sorted(  # noqa: E731
        tuple(r.message.K) for r in ChannelReader(path).messages(["/camera/calibration"])
    )
    assert calibrations(copy) == calibrations(run / "01_decoded.mcap") and len(set(calibrations(copy))) == 2


def test_a_v30_episode_entry_with_a_null_is_a_one_line_error(decoded_run, tmp_path):
    dataset = _export(decoded_run, tmp_path / "export")
    path = next((dataset / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    table = pq.read_table(path)
    lengths = table.column("length").to_pylist()
    lengths[2] = None
    pq.write_table(table.set_column(table.column_names.index("length"), "length", pa.array(lengths, pa.int64())), path)
    with pytest.raises(InputError, match="row 2: not an episode's entry") as error:
        LeRobotFolder(dataset, dataset_spec("synthetic"))
    assert "\n" not in str(error.value)


def test_encoding_a_video_leaves_this_process_under_its_own_scheduling(tmp_path):
    """SVT-AV1 moves the thread that starts it to SCHED_FIFO 99 where it may: every later stage of the same process
    and every child it starts would run real-time and starve the machine."""
    import os

    import numpy as np

    from swam_pipeline.datasets.lerobot.video import VideoWriter

    before = os.sched_getscheduler(0)
    writer = VideoWriter(tmp_path / "v.mp4", 10)
    for number in range(4):
        writer.add(number, np.zeros((32, 32, 3), np.uint8))
        assert os.sched_getscheduler(0) == before
    writer.close()
    assert os.sched_getscheduler(0) == before
