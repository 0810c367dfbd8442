import os

import numpy as np
import pytest

from conftest import make_gnm_dataset
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.messages import decode_image, depth_array
from swam_pipeline.proto.swam.episode_pb2 import Segment


def decode(tmp_path, root, *extra):
    return main(["decode", "--data", "recon", "--data-dir", str(root), "--run-dir", str(tmp_path / "run"), *extra])


def test_decode_writes_every_channel_and_reads_back(tmp_path, mcapcheck):
    root = make_gnm_dataset(tmp_path / "recon", depth=True, eval_queries=[("t0", 2, 8, 8)])
    assert decode(tmp_path, root) == 0
    output = tmp_path / "run" / "01_decoded.mcap"
    reader = ChannelReader(output)
    counts = reader.topics()
    assert counts["/episode"] == 3 and counts["/camera/image"] == 39 and counts["/camera/depth"] == 39
    assert counts["/robot/pose"] == 39 and counts["/tf"] == 39 + 3
    # Training segments only in train trajectories: (14 - 8) + (12 - 8); the query in the test one.
    segments = [r.message for r in reader.messages([channels.SEGMENT.topic])]
    assert sum(s.kind == Segment.TRAIN for s in segments) == 10
    assert [(s.id, s.start_index, s.goal_index) for s in segments if s.kind == Segment.QUERY] == [("t0/2", 2, 10)]

    episodes = reader.episodes()
    assert [e.name for e in episodes] == ["a0", "a1", "t0"] and [e.split for e in episodes] == [
        "train",
        "train",
        "test",
    ]
    assert all(e.metric_waypoint_spacing == 0.25 and e.rate_hz == 4.0 for e in episodes)
    assert from_timestamp(episodes[0].end) < from_timestamp(episodes[1].start)
    for episode, records in reader.iter_episodes(
        [channels.CAMERA_IMAGE.topic, channels.CAMERA_DEPTH.topic, channels.ROBOT_POSE.topic]
    ):
        images = records["/camera/image"]
        assert len(images) == episode.num_frames
        # JPEG bytes pass through unchanged, stamped at 4 Hz from the episode start.
        for i, record in enumerate(images):
            assert record.message.data == (root / episode.name / f"{i}.jpg").read_bytes()
            assert record.message.format == "jpeg" and decode_image(record.message.data).shape == (24, 32, 3)
            assert record.log_time_ns == from_timestamp(episode.start) + i * 250_000_000
        assert [float(depth_array(r.message)[0, 0]) for r in records["/camera/depth"]] == pytest.approx(
            [1.0 + i / 1000 for i in range(episode.num_frames)]
        )
        # Poses as in traj_data.pkl.
        xs = [r.message.pose.position.x for r in records["/robot/pose"]]
        np.testing.assert_allclose(xs, 0.5 * np.arange(episode.num_frames) * 0.25)
    mcapcheck(output)


def test_decode_is_idempotent_and_reruns_on_change(tmp_path, capsys):
    root = make_gnm_dataset(tmp_path / "recon")
    assert decode(tmp_path, root) == 0
    output = tmp_path / "run" / "01_decoded.mcap"
    stamp = output.stat().st_mtime_ns
    assert decode(tmp_path, root) == 0
    assert output.stat().st_mtime_ns == stamp and "up to date" in capsys.readouterr().err
    assert decode(tmp_path, root, "--queries", "3") == 0  # a changed configuration re-runs
    assert output.stat().st_mtime_ns != stamp
    stamp = output.stat().st_mtime_ns
    (root / "a0" / "0.jpg").write_bytes((root / "a0" / "1.jpg").read_bytes())  # a changed input re-runs
    os.utime(root / "a0" / "0.jpg", ns=(1, 1))
    assert decode(tmp_path, root) == 0
    assert output.stat().st_mtime_ns != stamp


def test_bad_frames_are_skipped_and_counted(tmp_path, capsys):
    root = make_gnm_dataset(tmp_path / "recon")
    data = (root / "a0" / "3.jpg").read_bytes()
    (root / "a0" / "3.jpg").write_bytes(data[: len(data) // 2])  # truncated
    (root / "a0" / "5.jpg").write_bytes(b"\xff\xd8\xff" + b"\x00" * 64 + b"\xff\xd9")  # corrupt
    (root / "a1" / "2.jpg").unlink()  # missing
    assert decode(tmp_path, root) == 0
    err = capsys.readouterr().err
    assert (
        "a0/3.jpg: truncated JPEG" in err
        and "a0/5.jpg: unreadable JPEG header" in err
        and "a1/2.jpg: missing image" in err
    )
    assert "3 warnings" in err
    reader = ChannelReader(tmp_path / "run" / "01_decoded.mcap")
    episodes = {e.name: e for e in reader.episodes()}
    assert list(episodes["a0"].skipped_frames) == [3, 5] and list(episodes["a1"].skipped_frames) == [2]
    starts = sorted(
        (s.episode, s.start_index)
        for s in (r.message for r in reader.messages([channels.SEGMENT.topic]))
        if s.kind == Segment.TRAIN
    )
    # No training segment spans a skipped frame: a0 (14 frames, 3 and 5 bad) keeps none, a1 (12, 2 bad) only 3.
    assert starts == [("a1", 3)]


@pytest.mark.parametrize(
    "breakage, message",
    [
        (lambda root: (root / "a0" / "traj_data.pkl").unlink(), "a0/traj_data.pkl: missing traj_data.pkl"),
        (
            lambda root: (root / "a1" / "traj_data.pkl").write_bytes(b"\x80\x04junk"),
            "a1/traj_data.pkl: unreadable pickle",
        ),
        (
            lambda root: (root / "a1" / "12.jpg").write_bytes((root / "a1" / "0.jpg").read_bytes()),
            "a1: images run to 12.jpg (13 frames) but traj_data.pkl has 12 poses",
        ),
    ],
)
def test_trajectory_faults_are_one_line_errors_and_leave_no_output(tmp_path, capsys, breakage, message):
    root = make_gnm_dataset(tmp_path / "recon")
    breakage(root)
    assert decode(tmp_path, root) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("swam decode: error: ") and message in err[-1]
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


def test_missing_dataset_folder(tmp_path, capsys):
    assert (
        main(["decode", "--data", "scand", "--data-dir", str(tmp_path / "none"), "--run-dir", str(tmp_path / "run")])
        == 2
    )
    err = capsys.readouterr().err
    assert "dataset 'scand' not found" in err and "traj_names.txt" in err and len(err.strip().splitlines()) == 1


def test_chain_runs_stages_in_one_process_and_stops_at_the_first_failure(tmp_path, capsys):
    root = make_gnm_dataset(tmp_path / "recon")
    run = tmp_path / "run"
    decode_line = f"decode --data recon --data-dir {root} --run-dir {run}"
    assert main(["chain", decode_line, decode_line + " --queries 3"]) == 0
    captured = capsys.readouterr()
    assert "[2/2]" in captured.out and "2 stages in" in captured.out and "3 test queries" in captured.err
    # A real dataset has no depth of its own and no Depth Anything weights here: step 2 fails, step 3 never runs.
    assert main(["chain", decode_line, f"depth --run-dir {run}", decode_line]) == 2
    captured = capsys.readouterr()
    assert (
        "stopped at step 2 of 3" in captured.err
        and "[3/3]" not in captured.out
        and not (run / "02_depth.mcap").exists()
    )
    assert main(["chain", "decode --no-such-flag", decode_line]) == 2  # argparse's own exit is a failed step
    assert "[2/2]" not in capsys.readouterr().out


def test_long_horizon_queries_need_trajectories_that_long(tmp_path, capsys):
    root = make_gnm_dataset(tmp_path / "recon")
    run = tmp_path / "run"
    assert main(["decode", "--data", "recon", "--data-dir", str(root), "--run-dir", str(run), "--horizons", "64"]) == 2
    assert "no val trajectory has the 65 frames a query of horizon 64 needs" in capsys.readouterr().err
    assert not (run / "01_decoded.mcap").exists()
    with pytest.raises(SystemExit):
        main(["decode", "--data", "recon", "--data-dir", str(root), "--horizons", "12"])
    assert "expected horizons among 16,32,64" in capsys.readouterr().err
