"""Raw robot logs in: RECON HDF5, ROS 1 bags, ROS 2 bags (SQLite and MCAP), each written by the test itself."""

import swam_pipeline  # noqa: F401

import math
import pathlib

import cv2
import numpy as np
import pytest

from robot_logs import (
    ROS1,
    ROS2,
    forward_then_back_path,
    robot_messages,
    write_recon_hdf5,
    write_ros1_bag,
    write_ros2_bag,
)
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.datasets.logs import LogDataset, LogOptions
from swam_pipeline.datasets.logs.sampling import SampledLog, forward_runs
from swam_pipeline.datasets.specs import dataset_spec
from swam_pipeline.frames import frame_index
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.messages import decode_image, planar_position_yaw
from swam_pipeline.proto.swam.episode_pb2 import Segment

SMALL = ["--image-size", "64x48"]


def reference_samples(messages, image_topic, rate_hz=4.0):
    """visualnav-transformer's get_images_and_odom, written out plainly: (image message, odometry message) pairs."""
    current_s = messages[0][1] / 1e9
    image = odom = None
    pairs = []
    for topic, time_ns, _, message in messages:
        if topic == image_topic:
            image = message
        else:
            odom = message
        if time_ns / 1e9 - current_s >= 1.0 / rate_hz and image is not None and odom is not None:
            pairs.append((image, odom))
            current_s = time_ns / 1e9
    return pairs


def message_blue(message) -> float:
    """Mean blue of a test frame as the bag holds it (the frames encode their index in blue)."""
    data = np.frombuffer(bytes(message.data), np.uint8)
    if hasattr(message, "encoding"):
        return float(data.reshape(message.height, message.width, 3)[..., 0].mean())
    return float(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., 0].mean())


def decoded_episodes(run_dir: pathlib.Path):
    reader = ChannelReader(run_dir / "01_decoded.mcap")
    out = {}
    for episode, records in reader.iter_episodes(
        [channels.CAMERA_IMAGE.topic, channels.ROBOT_POSE.topic], reader.episodes()
    ):
        position, yaw = planar_position_yaw([r.message.pose for r in records[channels.ROBOT_POSE.topic]])
        images = [decode_image(r.message.data) for r in records[channels.CAMERA_IMAGE.topic]]
        indices = [frame_index(episode, r.log_time_ns) for r in records[channels.CAMERA_IMAGE.topic]]
        out[episode.name] = (episode, position, yaw, images, indices)
    return reader, out


def test_forward_runs_cut_at_stops_reversals_and_gaps():
    log = SampledLog()
    xs = [0, 1, 2, 3, 3, 4, 5, 4.5, 5.5, 6.5, 7.5]  # stands still after 3, reverses after 6
    for i, x in enumerate(xs):
        log.append(i * 250_000_000 + (10**9 if i >= 10 else 0), b"", x, 0.0, 0.0)
    assert forward_runs(log, 250_000_000, cut_backward=True) == [(0, 4), (4, 7), (7, 10)]
    assert forward_runs(log, 250_000_000, cut_backward=False) == [(0, 10)]  # the gap before sample 10 still cuts


def test_ros1_bag_is_sampled_cut_and_cropped_like_the_reference(tmp_path, mcapcheck):
    messages = robot_messages(
        ROS1, "/image_raw/compressed", "/odom", compressed=True, duration_s=8.0, reverse=(3.0, 4.0)
    )
    (tmp_path / "logs" / "day1").mkdir(parents=True)
    write_ros1_bag(tmp_path / "logs" / "day1" / "run.bag", messages)
    run_dir = tmp_path / "run"
    assert (
        main(["decode", "--data", "scand", "--logs", str(tmp_path / "logs"), "--run-dir", str(run_dir), *SMALL]) == 0
    )
    reader, episodes = decoded_episodes(run_dir)
    assert sorted(episodes) == ["day1_run_0", "day1_run_1"]  # the reversal cuts the log in two

    expected = reference_samples(messages, "/image_raw/compressed")
    expected_xy = np.array([[o.pose.pose.position.x, o.pose.pose.position.y] for _, o in expected])
    for name, (episode, position, yaw, images, indices) in episodes.items():
        assert episode.dataset == "scand" and episode.rate_hz == 4.0 and episode.metric_waypoint_spacing == 0.38
        assert indices == list(range(len(indices))) and len(indices) >= 9
        first = int(np.argmin(np.linalg.norm(expected_xy - position[0], axis=1)))
        np.testing.assert_allclose(position, expected_xy[first : first + len(position)], atol=1e-9)
        steps = np.diff(position, axis=0)
        assert (steps[:, 0] * np.cos(yaw[:-1]) + steps[:, 1] * np.sin(yaw[:-1]) > 0).all()
        for image, (image_message, _) in zip(images, expected[first : first + len(position)]):
            assert image.shape == (48, 64, 3)  # 96x64 centre-cropped to 85x64 (4:3), resized
            assert (
                abs(float(image[..., 2].mean()) - message_blue(image_message)) < 3
            )  # the reference's image for that slot
    segments = [r.message for r in reader.messages([channels.SEGMENT.topic])]
    assert segments and all(s.goal_index - s.start_index == 8 for s in segments)
    mcapcheck(run_dir / "01_decoded.mcap")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3", "single-mcap-file"])
def test_ros2_bag_with_raw_images_and_tartan_drive_preset(tmp_path, storage):
    yaw_offset = math.pi / 2
    messages = robot_messages(
        ROS2,
        "/multisense/left/image_rect_color",
        "/odometry/filtered_odom",
        compressed=False,
        duration_s=4.0,
        reverse=None,
        yaw_offset=yaw_offset,
    )
    bag = write_ros2_bag(tmp_path / "tartan_bag", messages, "sqlite3" if storage == "sqlite3" else "mcap")
    if storage == "single-mcap-file":  # a ROS 2 MCAP file without its metadata.yaml
        bag = next(bag.glob("*.mcap")).rename(tmp_path / "tartan_bag.mcap")
    run_dir = tmp_path / "run"
    assert main(["decode", "--data", "tartan_drive", "--logs", str(bag), "--run-dir", str(run_dir), *SMALL]) == 0
    _, episodes = decoded_episodes(run_dir)
    assert list(episodes) == ["tartan_bag_0"]
    _, position, yaw, images, _ = episodes["tartan_bag_0"]
    t, x, y, true_yaw = forward_then_back_path(4.0, 20.0, reverse=None)
    nearest = [int(np.argmin(np.linalg.norm(np.stack([x, y], 1) - p, axis=1))) for p in position]
    np.testing.assert_allclose(yaw, true_yaw[nearest], atol=1e-9)  # the preset's pi/2 offset restores the true heading
    expected = reference_samples(messages, "/multisense/left/image_rect_color")
    assert len(images) == len(expected)
    for image, (image_message, _) in zip(images, expected):  # bgr8 read as BGR: the blue code lands in RGB's blue
        assert abs(float(image[..., 2].mean()) - message_blue(image_message)) < 3


def test_recon_hdf5_files_with_a_corrupt_row(tmp_path, capsys):
    logs = tmp_path / "recon_release"
    logs.mkdir()
    for i in range(5):
        write_recon_hdf5(
            logs / f"jackal_2019_{i}.hdf5", length=12, corrupt_rows=(5,) if i == 0 else (), as_vlen=i % 2 == 1
        )
    run_dir = tmp_path / "run"
    assert main(["decode", "--data", "recon", "--logs", str(logs), "--run-dir", str(run_dir), *SMALL]) == 0
    assert "skipped frame" in capsys.readouterr().err
    _, episodes = decoded_episodes(run_dir)
    assert sorted(episodes) == [f"jackal_2019_{i}" for i in range(5)]
    episode, position, _, _, indices = episodes["jackal_2019_0"]
    assert list(episode.skipped_frames) == [5] and 5 not in indices and len(indices) == 11
    _, x, y, _ = forward_then_back_path(3.0, 4.0, reverse=None)
    np.testing.assert_allclose(episodes["jackal_2019_1"][1], np.stack([x, y], 1))


def test_export_gnm_round_trips_to_the_same_frames(tmp_path):
    messages = robot_messages(
        ROS1, "/image_raw/compressed", "/odom", compressed=True, duration_s=8.0, reverse=(3.0, 4.0)
    )
    write_ros1_bag(tmp_path / "a.bag", messages)
    assert (
        main(
            [
                "decode",
                "--data",
                "scand",
                "--logs",
                str(tmp_path / "a.bag"),
                "--run-dir",
                str(tmp_path / "run1"),
                *SMALL,
            ]
        )
        == 0
    )
    assert main(["export-gnm", "--run-dir", str(tmp_path / "run1"), "--out", str(tmp_path / "scand")]) == 0
    assert (tmp_path / "scand" / "data_splits" / "scand" / "test" / "navigation_eval.pkl").is_file()
    assert (
        main(["decode", "--data", "scand", "--data-dir", str(tmp_path / "scand"), "--run-dir", str(tmp_path / "run2")])
        == 0
    )
    first, second = (
        ChannelReader(tmp_path / "run1" / "01_decoded.mcap"),
        ChannelReader(tmp_path / "run2" / "01_decoded.mcap"),
    )
    images = lambda reader: [(r.log_time_ns, r.message.data) for r in reader.messages([channels.CAMERA_IMAGE.topic])]  # noqa: E731
    assert images(first) == images(second) and images(first)  # the JPEG bytes pass through unchanged
    poses = [list(reader.messages([channels.ROBOT_POSE.topic])) for reader in (first, second)]
    assert [r.log_time_ns for r in poses[0]] == [r.log_time_ns for r in poses[1]]
    for a, b in zip(*(planar_position_yaw([r.message.pose for r in p]) for p in poses)):
        np.testing.assert_allclose(a, b, atol=1e-12)  # yaw -> quaternion -> yaw may move the last bit
    split = lambda reader: sorted((e.name, e.split) for e in reader.episodes())  # noqa: E731
    assert split(first) == split(second)
    queries = lambda reader: sorted(
        r.message.id for r in reader.messages([channels.SEGMENT.topic]) if r.message.kind == Segment.QUERY
    )  # noqa: E731
    assert queries(first) == queries(second)


def test_missing_topic_names_what_the_bag_has(tmp_path, capsys):
    write_ros1_bag(
        tmp_path / "a.bag",
        robot_messages(ROS1, "/front/image/compressed", "/odom", compressed=True, duration_s=3.0, reverse=None),
    )
    assert (
        main(["decode", "--data", "scand", "--logs", str(tmp_path / "a.bag"), "--run-dir", str(tmp_path / "run")]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "a.bag: no image topic: looked for /image_raw/compressed, /camera/rgb/image_raw/compressed" in err
    assert "/front/image/compressed (sensor_msgs/msg/CompressedImage)" in err
    assert not (tmp_path / "run" / "01_decoded.mcap").exists()
    # the flag picks it
    assert (
        main(
            [
                "decode",
                "--data",
                "scand",
                "--logs",
                str(tmp_path / "a.bag"),
                "--run-dir",
                str(tmp_path / "run"),
                "--image-topic",
                "/front/image/compressed",
                *SMALL,
            ]
        )
        == 0
    )


def test_empty_bag_unsynchronised_streams_and_truncated_file(tmp_path, capsys):
    empty = write_ros1_bag(tmp_path / "empty.bag", [])
    assert main(["decode", "--data", "scand", "--logs", str(empty), "--run-dir", str(tmp_path / "r1")]) == 2
    assert "empty.bag: empty bag" in capsys.readouterr().err

    late = [
        (t, ns + (100 * 10**9 if t == "/odom" else 0), m, msg)
        for t, ns, m, msg in robot_messages(
            ROS1, "/image_raw/compressed", "/odom", compressed=True, duration_s=3.0, reverse=None
        )
    ]
    write_ros1_bag(tmp_path / "late.bag", sorted(late, key=lambda m: m[1]))
    assert (
        main(["decode", "--data", "scand", "--logs", str(tmp_path / "late.bag"), "--run-dir", str(tmp_path / "r2")])
        == 2
    )
    assert "not synchronised" in capsys.readouterr().err

    (tmp_path / "many").mkdir()
    good = write_ros1_bag(
        tmp_path / "many" / "good.bag",
        robot_messages(ROS1, "/image_raw/compressed", "/odom", compressed=True, duration_s=4.0, reverse=None),
    )
    data = good.read_bytes()
    (tmp_path / "many" / "cut.bag").write_bytes(data[: len(data) // 2])
    assert (
        main(
            ["decode", "--data", "scand", "--logs", str(tmp_path / "many"), "--run-dir", str(tmp_path / "r3"), *SMALL]
        )
        == 0
    )
    err = capsys.readouterr().err
    assert "skipped log" in err and "cut.bag" in err and "1 skipped" in err
    _, episodes = decoded_episodes(tmp_path / "r3")
    assert list(episodes) == ["good_0"]

    (tmp_path / "broken.hdf5").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)
    assert (
        main(["decode", "--data", "recon", "--logs", str(tmp_path / "broken.hdf5"), "--run-dir", str(tmp_path / "r4")])
        == 2
    )
    assert "broken.hdf5: cannot read the HDF5 file" in capsys.readouterr().err


def test_stalled_odometry_is_counted_and_cuts(tmp_path):
    messages = robot_messages(ROS1, "/image_raw/compressed", "/odom", compressed=True, duration_s=8.0, reverse=None)
    stalled = [m for m in messages if not (m[0] == "/odom" and 3.0e9 < m[1] - messages[0][1] < 4.0e9)]
    write_ros1_bag(tmp_path / "s.bag", stalled)
    dataset = LogDataset(dataset_spec("scand"), tmp_path / "s.bag", LogOptions(image_size=(64, 48)))
    assert dataset.tally.unsynchronised >= 2
    names = dataset.trajectory_names("train") + dataset.trajectory_names("test")
    assert len(names) == 2  # the stall cuts the log in two
