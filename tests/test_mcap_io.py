import subprocess
import sys
import textwrap

import pytest

from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, from_timestamp, to_timestamp
from swam_pipeline.messages import depth_array, depth_image, pose_in_frame
from swam_pipeline.proto.swam.episode_pb2 import Episode

import numpy as np


def _episode(name, start, end):
    return Episode(
        timestamp=to_timestamp(start), name=name, start=to_timestamp(start), end=to_timestamp(end), num_frames=3
    )


def _write_two_episodes(path):
    with ChannelWriter(path) as writer:
        writer.add_metadata("swam.stage", {"stage": "test", "fingerprint": "abc"})
        for name, start in (("e0", 1000), ("e1", 5000)):
            writer.write(channels.EPISODE, _episode(name, start, start + 200), start)
            for i in range(3):
                t = start + 100 * i
                writer.write(channels.ROBOT_POSE, pose_in_frame(t, "world", i, 0, 0), t)
                writer.write(channels.CAMERA_DEPTH, depth_image(t, "camera", np.full((2, 3), i, np.float32)), t)


def test_round_trip_by_topic_time_and_episode(tmp_path):
    path = tmp_path / "out.mcap"
    _write_two_episodes(path)
    reader = ChannelReader(path)
    assert reader.topics() == {"/episode": 2, "/robot/pose": 6, "/camera/depth": 6}
    assert reader.metadata("swam.stage") == {"stage": "test", "fingerprint": "abc"}
    poses = list(reader.messages([channels.ROBOT_POSE.topic], start_ns=1100, end_ns=5000))
    assert [r.log_time_ns for r in poses] == [1100, 1200, 5000]
    assert all(from_timestamp(r.message.timestamp) == r.log_time_ns for r in poses)
    grouped = list(reader.iter_episodes([channels.ROBOT_POSE.topic, channels.CAMERA_DEPTH.topic]))
    assert [e.name for e, _ in grouped] == ["e0", "e1"]
    for _, records in grouped:
        assert [r.message.pose.position.x for r in records["/robot/pose"]] == [0, 1, 2]
        assert [float(depth_array(r.message)[1, 2]) for r in records["/camera/depth"]] == [0, 1, 2]


def test_episodes_read_in_one_pass_equal_one_query_each(tmp_path):
    path = tmp_path / "many.mcap"
    starts = [1000, 1400, 1800, 5000, 5300, 20000, 20400]
    with ChannelWriter(path, chunk_size=256) as writer:
        for k, start in enumerate(starts):
            writer.write(channels.EPISODE, _episode(f"e{k}", start, start + 200), start)
            for i in range(3):
                writer.write(channels.ROBOT_POSE, pose_in_frame(start + 100 * i, "world", k, i, 0), start + 100 * i)
            # between episodes: belongs to none
            writer.write(channels.ROBOT_POSE, pose_in_frame(start + 250, "world", -1, 0, 0), start + 250)
    reader = ChannelReader(path)
    episodes = reader.episodes()

    def times(episode):
        span = from_timestamp(episode.start), from_timestamp(episode.end)
        return [r.log_time_ns for r in reader.messages([channels.ROBOT_POSE.topic], *span)]

    for chosen in (episodes, episodes[::2], episodes[1:4], episodes[::-1], episodes[5:]):
        streamed = [
            (e.name, [r.log_time_ns for r in records[channels.ROBOT_POSE.topic]])
            for e, records in reader.iter_episodes([channels.ROBOT_POSE.topic], chosen)
        ]
        assert streamed == [(e.name, times(e)) for e in chosen]
        assert all(len(poses) == 3 for _, poses in streamed)


def test_writer_refuses_a_wrong_message_type(tmp_path):
    with pytest.raises(TypeError, match="/robot/pose carries foxglove.PoseInFrame"):
        with ChannelWriter(tmp_path / "x.mcap") as writer:
            writer.write(channels.ROBOT_POSE, _episode("e", 1, 2), 1)
    assert list(tmp_path.iterdir()) == []


def test_exception_leaves_no_output_and_keeps_the_previous_file(tmp_path):
    path = tmp_path / "out.mcap"
    _write_two_episodes(path)
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with ChannelWriter(path) as writer:
            writer.write(channels.EPISODE, _episode("new", 1, 2), 1)
            raise RuntimeError("interrupted")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.mcap"]


def test_killed_writer_leaves_no_output(tmp_path):
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import os, signal
        from swam_pipeline import channels
        from swam_pipeline.mcap_io import ChannelWriter
        from swam_pipeline.messages import pose_in_frame
        with ChannelWriter({str(path)!r}, chunk_size=1024) as writer:
            for i in range(5000):
                writer.write(channels.ROBOT_POSE, pose_in_frame(i + 1, "world", i, 0, 0), i + 1)
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    result = subprocess.run([sys.executable, "-c", script])
    assert result.returncode == -9
    assert not path.exists()
    # The next writer of the same file clears the dead one's temporary file.
    _write_two_episodes(path)
    assert [p.name for p in tmp_path.iterdir()] == ["killed.mcap"]


def test_part_files_read_as_one(tmp_path):
    for k, start in ((0, 1000), (1, 5000)):
        with ChannelWriter(tmp_path / f"03_x.part-{k}-of-2.mcap") as writer:
            for i in range(3):
                writer.write(channels.ROBOT_POSE, pose_in_frame(start + i, "world", start + i, 0, 0), start + i)
    reader = ChannelReader(tmp_path / "03_x.mcap")
    assert len(reader.paths) == 2
    assert [r.log_time_ns for r in reader.messages()] == [1000, 1001, 1002, 5000, 5001, 5002]
    (tmp_path / "03_x.part-1-of-2.mcap").unlink()
    with pytest.raises(InputError, match=r"03_x.mcap: incomplete part files: shards \[1\] of 2 are missing"):
        ChannelReader(tmp_path / "03_x.mcap")


def test_reader_names_the_bad_file(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(InputError, match="bad.mcap: not a readable MCAP file"):
        ChannelReader(bad)
    with pytest.raises(InputError, match="missing.mcap: no such file"):
        ChannelReader(tmp_path / "missing.mcap")


def test_truncated_file_is_refused(tmp_path):
    path = tmp_path / "t.mcap"
    _write_two_episodes(path)
    path.write_bytes(path.read_bytes()[:-40])
    with pytest.raises(InputError, match="t.mcap"):
        ChannelReader(path)


def test_mcapcheck_accepts_the_written_channels(tmp_path, mcapcheck):
    path = tmp_path / "out.mcap"
    _write_two_episodes(path)
    mcapcheck(path)
