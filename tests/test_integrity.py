"""Nothing corrupt is read as if it were whole: damaged MCAP files are refused with one line naming them."""

import numpy as np
import pytest
import torch
from mcap_protobuf.writer import Writer as ProtobufWriter

from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, to_timestamp
from swam_pipeline.messages import depth_image, pose_in_frame
from swam_pipeline.proto.swam.episode_pb2 import Episode


def _write(path, frames=6, chunk_size=4 * 1024 * 1024):
    with ChannelWriter(path, chunk_size=chunk_size) as writer:
        writer.add_metadata("swam.stage", {"stage": "test", "fingerprint": "abc"})
        writer.write(channels.EPISODE, Episode(timestamp=to_timestamp(0), name="e", start=to_timestamp(0), end=to_timestamp(frames), num_frames=frames), 0)
        for i in range(frames):
            writer.write(channels.ROBOT_POSE, pose_in_frame(i, "world", i, 0, 0), i)
            writer.write(channels.CAMERA_DEPTH, depth_image(i, "camera", np.full((2, 3), i, np.float32)), i)


def _read_everything(path):
    reader = ChannelReader(path)
    reader.metadata("swam.stage")
    return [record.message for record in reader.messages()]


def test_every_flipped_byte_is_refused(tmp_path):
    original = tmp_path / "whole.mcap"
    _write(original, chunk_size=256)
    data = original.read_bytes()
    assert len(_read_everything(original)) == 13
    for offset in range(len(data)):
        damaged = tmp_path / f"flip-{offset}.mcap"
        damaged.write_bytes(data[:offset] + bytes([data[offset] ^ 0x10]) + data[offset + 1:])
        with pytest.raises(InputError, match=f"flip-{offset}.mcap"):
            _read_everything(damaged)
        damaged.unlink()


@pytest.mark.parametrize("keep", [0, 4, 9, 100, -1, -30])
def test_truncated_or_tiny_files_are_refused(tmp_path, keep):
    original = tmp_path / "whole.mcap"
    _write(original)
    data = original.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:keep])
    with pytest.raises(InputError, match="cut.mcap: (not a readable MCAP file|MCAP file is truncated|corrupt)"):
        _read_everything(cut)


def test_a_damaged_chunk_of_a_file_without_a_data_crc_is_refused(tmp_path):
    """Files written before the data section carried a CRC: the chunks' own CRCs still catch a flipped byte."""
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        writer = ProtobufWriter(f, chunk_size=64)
        for i in range(20):
            writer.write_message(channels.ROBOT_POSE.topic, pose_in_frame(i, "world", i, 0, 0), log_time=i, publish_time=i)
        writer.finish()
    assert len(_read_everything(path)) == 20
    data = bytearray(path.read_bytes())
    refused = 0
    for offset in range(60, len(data) // 2, 7):
        damaged = tmp_path / f"old-{offset}.mcap"
        damaged.write_bytes(bytes(data[:offset]) + bytes([data[offset] ^ 0x01]) + bytes(data[offset + 1:]))
        try:
            messages = _read_everything(damaged)
        except InputError as error:
            assert f"old-{offset}.mcap" in str(error)
            refused += 1
        else:
            # A byte outside the chunks' data (a message index, a chunk's stated time range) may pass, but never
            # with different messages.
            assert [m.pose.position.x for m in messages] == list(range(20))
    assert refused > 0


# A process that writes a new version of a folder with atomic_folder and is killed (SIGKILL) at the given
# os.replace call of the swap (0: while the new version is still being written).
KILLED_WRITER = """
import os, signal, sys
sys.path.insert(0, {root!r})
from swam_pipeline import atomic
kill_at, calls, real_replace = int(sys.argv[2]), [0], os.replace
def replace(source, target):
    calls[0] += 1
    if calls[0] == kill_at:
        os.kill(os.getpid(), signal.SIGKILL)
    real_replace(source, target)
atomic.os.replace = replace
with atomic.atomic_folder(__import__("pathlib").Path(sys.argv[1])) as staging:
    (staging / "weights").write_text("new")
    if kill_at == 0:
        os.kill(os.getpid(), signal.SIGKILL)
    (staging / "config").write_text("new")
"""


@pytest.mark.parametrize("kill_at", [0, 1, 2, 3])
def test_a_kill_at_any_point_of_a_folder_swap_leaves_the_old_or_the_new_folder(tmp_path, kill_at):
    import subprocess
    import sys

    from conftest import ROOT
    from swam_pipeline.atomic import atomic_folder, recover_folder

    target = tmp_path / "ckpt"
    with atomic_folder(target) as staging:
        (staging / "weights").write_text("old")
        (staging / "config").write_text("old")
    script = tmp_path / "writer.py"
    script.write_text(KILLED_WRITER.format(root=str(ROOT)))
    result = subprocess.run([sys.executable, str(script), str(target), str(kill_at)])
    assert result.returncode == -9
    recover_folder(target)
    contents = {p.name: p.read_text() for p in target.iterdir()}
    # Killed before the new folder was complete: the old one; afterwards: the new one, whole.
    assert contents == ({"weights": "old", "config": "old"} if kill_at in (0, 1) else {"weights": "new", "config": "new"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt", "writer.py"]  # nothing stale left


@pytest.fixture(scope="module")
def micro(tmp_path_factory):
    from conftest import micro_run
    from swam_pipeline.world.config import CameraConfig, WorldConfig
    from swam_pipeline.world.layout import WorldDatasetConfig

    small = WorldDatasetConfig(world=WorldConfig(camera=CameraConfig(width=32, height=32), frames_per_trajectory=12), train_trajectories=3,
                               test_trajectories=1, queries=2)
    return micro_run(tmp_path_factory.mktemp("integrity"), small, "latents")


def _one_line_error(capsys, *fragments):
    err = capsys.readouterr().err.strip().splitlines()
    errors = [line for line in err if ": error: " in line]
    assert len(errors) == 1 and "Traceback" not in "\n".join(err), err
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    return errors[0]


def test_a_latent_cache_with_one_flipped_byte_is_refused_before_training(micro, tmp_path, capsys):
    import shutil

    from stages.cli import main

    run = tmp_path / "run"
    run.mkdir()
    data = bytearray((micro / "03_latents.mcap").read_bytes())
    data[len(data) // 2] ^= 0x01
    (run / "03_latents.mcap").write_bytes(bytes(data))
    shutil.copytree(micro / "vae", run / "vae")
    assert main(["train", "--run-dir", str(run), "--preset", "micro", "--steps", "2"]) == 2
    _one_line_error(capsys, "03_latents.mcap", "corrupt")
    assert not (run / "ckpt").exists()


def test_a_file_of_another_kind_is_refused_by_name(micro, tmp_path, capsys):
    from stages.cli import main

    run = tmp_path / "run"
    run.mkdir()
    for name in ("01_decoded.mcap", "03_latents.mcap", "vae"):
        (run / name).symlink_to(micro / name)
    (run / "04_denoised.mcap").symlink_to(micro / "03_latents.mcap")
    (run / "ckpt").mkdir()
    assert main(["refine", "--run-dir", str(run), "--ckpt", str(run / "ckpt")]) == 2
    _one_line_error(capsys, "04_denoised.mcap", "not the output of `swam denoise`", "`swam latents`")
    other = tmp_path / "other"
    other.mkdir()
    (other / "01_decoded.mcap").symlink_to(micro / "03_latents.mcap")
    assert main(["depth", "--run-dir", str(other), "--backend", "dataset"]) == 2
    _one_line_error(capsys, "01_decoded.mcap", "not the output of `swam decode`")


def test_a_world_model_is_not_taken_for_a_planner(micro, tmp_path, capsys):
    from stages.cli import main

    world_model = tmp_path / "world_model"
    assert main(["train", "--run-dir", str(micro), "--preset", "micro", "--world-model", "--steps", "2", "--ckpt", str(world_model)]) == 0
    capsys.readouterr()
    run = tmp_path / "run"
    run.mkdir()
    for name in ("01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "vae"):
        (run / name).symlink_to(micro / name)
    assert main(["denoise", "--run-dir", str(run), "--ckpt", str(world_model)]) == 2
    _one_line_error(capsys, "world_model", "a world model's checkpoint")
    assert not (run / "04_denoised.mcap").exists()


def test_a_diverging_run_stops_at_the_first_non_finite_step_and_keeps_the_good_checkpoint(micro, tmp_path, capsys):
    from stages.cli import main
    from swam_pipeline.model import SWAMTransformer

    checkpoint = tmp_path / "ckpt"
    assert main(["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "2", "--ckpt", str(checkpoint)]) == 0
    before = SWAMTransformer.from_pretrained(checkpoint / "model").state_dict()
    capsys.readouterr()
    assert main(["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "6", "--learning-rate", "1e30", "--checkpoint-every", "1",
                 "--ckpt", str(checkpoint)]) == 2
    line = _one_line_error(capsys, "step ")
    assert "not finite" in line or "loss term" in line or "gradient norm" in line
    after = SWAMTransformer.from_pretrained(checkpoint / "model").state_dict()
    assert all(torch.isfinite(value).all() for value in after.values())
    assert before.keys() == after.keys()


@pytest.mark.parametrize("argv, argument", [
    (["train", "--run-dir", "r", "--steps", "0"], "--steps"),
    (["train", "--run-dir", "r", "--batch-size", "0"], "--batch-size"),
    (["train", "--run-dir", "r", "--checkpoint-every", "0"], "--checkpoint-every"),
    (["train", "--run-dir", "r", "--learning-rate", "nan"], "--learning-rate"),
    (["denoise", "--run-dir", "r", "--steps", "0"], "--steps"),
    (["denoise", "--run-dir", "r", "--noise-scale", "nan"], "--noise-scale"),
    (["denoise", "--run-dir", "r", "--noise-scale", "-1"], "--noise-scale"),
    (["baselines", "--run-dir", "r", "--budget-minutes", "inf"], "--budget-minutes"),
    (["depth", "--run-dir", "r", "--batch-size", "-3"], "--batch-size"),
    (["replay", "f.mcap", "--hz", "0"], "--hz"),
])
def test_bad_arguments_are_refused_in_one_line_before_any_work(argv, argument, capsys):
    from stages.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"argument {argument}: expected" in err[0], err
