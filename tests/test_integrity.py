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
        writer.write(
            channels.EPISODE,
            Episode(
                timestamp=to_timestamp(0), name="e", start=to_timestamp(0), end=to_timestamp(frames), num_frames=frames
            ),
            0,
        )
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
        damaged.write_bytes(data[:offset] + bytes([data[offset] ^ 0x10]) + data[offset + 1 :])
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
            writer.write_message(
                channels.ROBOT_POSE.topic, pose_in_frame(i, "world", i, 0, 0), log_time=i, publish_time=i
            )
        writer.finish()
    assert len(_read_everything(path)) == 20
    data = bytearray(path.read_bytes())
    refused = 0
    for offset in range(60, len(data) // 2, 7):
        damaged = tmp_path / f"old-{offset}.mcap"
        damaged.write_bytes(bytes(data[:offset]) + bytes([data[offset] ^ 0x01]) + bytes(data[offset + 1 :]))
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
    contents = {p.name: p.read_text() for p in target.iterdir() if p.name != ".swam_output"}
    assert (target / ".swam_output").is_file()
    # Killed before the new folder was complete: the old one; afterwards: the new one, whole.
    assert contents == (
        {"weights": "old", "config": "old"} if kill_at in (0, 1) else {"weights": "new", "config": "new"}
    )
    # nothing stale left but the dead writer's lock, which the next writer takes over and releases
    assert sorted(p.name for p in tmp_path.iterdir()) == [".ckpt.lock", "ckpt", "writer.py"]
    with atomic_folder(target) as staging:
        (staging / "weights").write_text("newer")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt", "writer.py"]


@pytest.fixture(scope="module")
def micro(tmp_path_factory):
    from conftest import micro_run
    from swam_pipeline.world.config import CameraConfig, WorldConfig
    from swam_pipeline.world.layout import WorldDatasetConfig

    small = WorldDatasetConfig(
        world=WorldConfig(camera=CameraConfig(width=32, height=32), frames_per_trajectory=12),
        train_trajectories=3,
        test_trajectories=1,
        queries=2,
    )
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


def test_an_output_path_holding_the_users_file_or_folder_is_refused_and_left_as_it_was(micro, tmp_path, capsys):
    from stages.cli import main

    notes = tmp_path / "README.md"
    notes.write_text("mine")
    argv = ["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "2", "--ckpt", str(notes)]
    assert main(argv) == 2
    assert "is a file, not an output folder of swam" in capsys.readouterr().err and notes.read_text() == "mine"
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "holiday.jpg").write_bytes(b"\xff\xd8")
    assert main(["world", "--preset", "micro", "--out", str(folder)]) == 2
    assert "was not written by swam" in capsys.readouterr().err
    assert [p.name for p in folder.iterdir()] == ["holiday.jpg"]
    # its own outputs are replaced as before, and marked
    assert main(["world", "--preset", "micro", "--out", str(tmp_path / "world")]) == 0
    assert main(["world", "--preset", "micro", "--out", str(tmp_path / "world"), "--force"]) == 0
    assert (tmp_path / "world" / ".swam_output").is_file()


def test_a_world_model_is_not_taken_for_a_planner(micro, tmp_path, capsys):
    from stages.cli import main

    world_model = tmp_path / "world_model"
    assert (
        main(
            [
                "train",
                "--run-dir",
                str(micro),
                "--preset",
                "micro",
                "--world-model",
                "--steps",
                "2",
                "--ckpt",
                str(world_model),
            ]
        )
        == 0
    )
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
    assert (
        main(["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "2", "--ckpt", str(checkpoint)]) == 0
    )
    before = SWAMTransformer.from_pretrained(checkpoint / "model").state_dict()
    capsys.readouterr()
    assert (
        main(
            [
                "train",
                "--run-dir",
                str(micro),
                "--preset",
                "micro",
                "--steps",
                "6",
                "--learning-rate",
                "1e30",
                "--checkpoint-every",
                "1",
                "--ckpt",
                str(checkpoint),
            ]
        )
        == 2
    )
    line = _one_line_error(capsys, "step ")
    assert "not finite" in line or "loss term" in line or "gradient norm" in line
    after = SWAMTransformer.from_pretrained(checkpoint / "model").state_dict()
    assert all(torch.isfinite(value).all() for value in after.values())
    assert before.keys() == after.keys()


@pytest.mark.parametrize(
    "argv, argument",
    [
        (["train", "--run-dir", "r", "--steps", "0"], "--steps"),
        (["train", "--run-dir", "r", "--batch-size", "0"], "--batch-size"),
        (["train", "--run-dir", "r", "--checkpoint-every", "0"], "--checkpoint-every"),
        (["train", "--run-dir", "r", "--learning-rate", "nan"], "--learning-rate"),
        (["denoise", "--run-dir", "r", "--steps", "0"], "--steps"),
        (["denoise", "--run-dir", "r", "--noise-scale", "nan"], "--noise-scale"),
        (["denoise", "--run-dir", "r", "--noise-scale", "-1"], "--noise-scale"),
        (["baselines", "--run-dir", "r", "--budget-minutes", "inf"], "--budget-minutes"),
        (["baselines", "--run-dir", "r", "--goal-steps", "1,9"], "--goal-steps"),
        (["navigate", "--run-dir", "r", "--bands", "8,100000"], "--bands"),
        (["baselines", "--run-dir", "r", "--goal-steps", "9,x"], "--goal-steps"),
        (["depth", "--run-dir", "r", "--batch-size", "-3"], "--batch-size"),
        (["replay", "f.mcap", "--hz", "0"], "--hz"),
        (["world", "--preset", "micro", "--size", "0x0", "--out", "w"], "--size"),
        (["world", "--preset", "micro", "--size", "1x1", "--out", "w"], "--size"),
        (["world", "--preset", "micro", "--size", "64", "--out", "w"], "--size"),
    ],
)
def test_bad_arguments_are_refused_in_one_line_before_any_work(argv, argument, capsys):
    from stages.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"argument {argument}: expected" in err[0], err


def _jpeg(width=32, height=24, seed=0):
    import cv2

    rng = np.random.default_rng(seed)
    image = cv2.GaussianBlur((rng.random((height, width, 3)) * 255).astype(np.uint8), (5, 5), 2)
    return cv2.imencode(".jpg", image)[1].tobytes()


def _with_size(jpeg: bytes, width: int, height: int) -> bytes:
    """The JPEG with its start-of-frame header rewritten to claim another size (the data left as it is)."""
    at = jpeg.index(b"\xff\xc0")
    return jpeg[: at + 5] + height.to_bytes(2, "big") + width.to_bytes(2, "big") + jpeg[at + 9 :]


def test_images_are_checked_from_their_header_before_decoding():
    import cv2

    from swam_pipeline.messages import ImageError, read_image

    assert read_image(_jpeg()).shape == (24, 32, 3)
    with pytest.raises(ImageError, match="60000x60000 image, over the"):
        read_image(_with_size(_jpeg(), 60000, 60000))
    fill_byte = _jpeg().replace(b"\xff\xc0", b"\xff\xff\xc0", 1)  # legal: fill bytes may precede a marker
    with pytest.raises(ImageError, match="over the"):
        read_image(_with_size(fill_byte, 8000, 8000))
    with pytest.raises(ImageError, match="under the"):
        read_image(cv2.imencode(".png", np.zeros((1, 1, 3), np.uint8))[1].tobytes())
    with pytest.raises(ImageError, match="not a JPEG or PNG"):
        read_image(b"RIFF\x00\x00\x00\x00WEBPVP8 " + bytes(64))
    with pytest.raises(ImageError, match="unreadable PNG header"):
        png = bytearray(cv2.imencode(".png", np.zeros((64, 64, 3), np.uint8))[1].tobytes())
        png[18] ^= 0x40  # the IHDR's width, without fixing its CRC
        read_image(bytes(png))


def test_damage_the_jpeg_decoder_notices_is_an_error_not_a_wrong_frame():
    from swam_pipeline.messages import ImageError, read_image

    data = _jpeg(64, 64)
    refused = 0
    for offset in range(len(data) // 3, len(data) - 2, 5):
        damaged = bytearray(data)
        damaged[offset] ^= 0x5A
        try:
            read_image(bytes(damaged))
        except ImageError as error:
            assert "corrupt JPEG" in str(error) or "header" in str(error)
            refused += 1
    with pytest.raises(ImageError, match="truncated JPEG"):
        read_image(data[: len(data) // 2])
    with pytest.raises(ImageError, match="corrupt JPEG"):
        read_image(data[: len(data) // 2] + b"\xff\xd9")
    assert refused > 10


def test_frames_of_another_size_or_damaged_are_skipped_with_a_counted_warning(tmp_path, capsys):
    import cv2

    from conftest import make_gnm_dataset
    from stages.cli import main
    from swam_pipeline.mcap_io import ChannelReader

    root = make_gnm_dataset(tmp_path / "data", lengths={"a0": 14, "t0": 14})
    folder = root / "a0"
    bad = {
        folder / "3.jpg": cv2.imencode(".jpg", np.zeros((48, 40, 3), np.uint8))[1].tobytes(),
        folder / "5.jpg": _with_size(_jpeg(), 60000, 60000),
        folder / "7.jpg": _jpeg()[:-60],
    }
    for path, data in bad.items():
        path.write_bytes(data)
    run = tmp_path / "run"
    assert main(["decode", "--data", "recon", "--data-dir", str(root), "--run-dir", str(run)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert "skipped frame 3 of" in err and "40x48, the episode's frames are 32x24" in err
    assert "5.jpg: a 60000x60000 image, over the" in err
    assert "7.jpg: truncated JPEG" in err
    assert "3 warnings" in err
    episode = next(e for e in ChannelReader(run / "01_decoded.mcap").episodes() if e.name.endswith("a0"))
    assert {3, 5, 7} <= set(episode.skipped_frames)


# Property-based: whatever the bytes, the readers answer with their own one-line error, never anything else.
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_SOME = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _mutations(base: bytes):
    """Bytes near a valid `base`: truncated, with bytes overwritten, or with random bytes spliced in."""
    return st.one_of(
        st.integers(0, len(base)).map(lambda n: base[:n]),
        st.lists(st.tuples(st.integers(0, len(base) - 1), st.integers(0, 255)), min_size=1, max_size=8).map(
            lambda edits: bytes(b if i not in dict(edits) else dict(edits)[i] for i, b in enumerate(base))
        ),
        st.tuples(st.integers(0, len(base)), st.binary(max_size=64)).map(
            lambda cut: base[: cut[0]] + cut[1] + base[cut[0] :]
        ),
        st.binary(max_size=512),
    )


@_SOME
@given(data=_mutations(_jpeg()))
def test_image_reader_answers_any_bytes_with_an_image_error(data):
    from swam_pipeline.messages import ImageError, read_image

    try:
        rgb = read_image(data)
    except ImageError:
        return
    assert rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3


@_SOME
@given(
    payload=st.one_of(
        st.binary(max_size=2048),
        st.builds(
            lambda d, f: (
                __import__("foxglove_schemas_protobuf.CompressedImage_pb2", fromlist=["x"])
                .CompressedImage(data=d, format=f)
                .SerializeToString()
            ),
            _mutations(_jpeg()),
            st.text(max_size=8),
        ),
    )
)
def test_live_payloads_are_parsed_or_refused_with_a_payload_error(payload):
    from swam_pipeline.live import PayloadError, image_of, parse_payload

    from swam_pipeline.messages import image_format

    try:
        message = parse_payload(payload, "application/protobuf;foxglove.CompressedImage", channels.CAMERA_IMAGE)
        image_of(message)
    except PayloadError:
        return
    assert message.format in ("jpeg", "png") and message.format == image_format(message.data)  # what mcapcheck reads


def test_a_live_image_whose_format_was_cut_is_refused():
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from swam_pipeline.live import PayloadError, image_of, parse_payload

    whole = CompressedImage(data=_jpeg(), format="jpeg").SerializeToString()
    assert image_of(parse_payload(whole, "", channels.CAMERA_IMAGE)).shape[2] == 3
    cut = CompressedImage(data=_jpeg(), format="jp").SerializeToString()
    with pytest.raises(PayloadError, match="format 'jp' does not name its data"):
        image_of(parse_payload(cut, "", channels.CAMERA_IMAGE))


@pytest.fixture(scope="module")
def small_mcap(tmp_path_factory):
    path = tmp_path_factory.mktemp("mcap") / "small.mcap"
    _write(path, frames=4, chunk_size=300)
    return path.read_bytes()


@_SOME
@given(data=st.data())
def test_mcap_reader_answers_any_damage_with_an_input_error(small_mcap, tmp_path_factory, data):
    damaged = data.draw(_mutations(small_mcap))
    path = tmp_path_factory.mktemp("fuzz") / "f.mcap"
    path.write_bytes(damaged)
    try:
        messages = _read_everything(path)
    except InputError as error:
        assert "f.mcap" in str(error)
        return
    assert damaged == small_mcap or len(messages) == 9


def test_names_that_are_not_utf8_are_skipped_or_refused_in_one_line(tmp_path, capsys):
    import os
    import shutil

    from conftest import make_gnm_dataset
    from stages.cli import main

    root = make_gnm_dataset(tmp_path / "data", lengths={"a0": 14, "a1": 14, "t0": 14}, splits=False)
    shutil.copytree(root / "a1", os.fsdecode(bytes(root / "a1") + b"\xff\xfe"))
    assert main(["decode", "--data", "recon", "--data-dir", str(root), "--run-dir", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert "its folder name is not valid UTF-8" in err and "Traceback" not in err
    bad_run = os.fsdecode(bytes(tmp_path) + b"/run\xff")
    assert main(["decode", "--data", "recon", "--data-dir", str(root), "--run-dir", bad_run]) == 2
    _one_line_error(capsys, "is not valid UTF-8")


def test_an_output_that_cannot_be_written_is_one_line_and_leaves_nothing(micro, tmp_path, capsys):
    from stages.cli import main

    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the run folder should be")
    root = next(p for p in micro.parent.iterdir() if p.name == "synthetic")
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(blocker / "run")]) == 2
    _one_line_error(capsys, "not-a-folder")
    assert blocker.read_text() == "a file where the run folder should be"


def test_a_second_writer_of_one_checkpoint_is_refused_and_a_dead_writers_lock_taken_over(micro, tmp_path, capsys):
    import subprocess
    import sys

    from stages.cli import main
    from swam_pipeline.atomic import output_lock

    checkpoint = tmp_path / "ckpt"
    lock = tmp_path / ".ckpt.lock"
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        lock.write_text(str(holder.pid))
        argv = ["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "2", "--ckpt", str(checkpoint)]
        assert main(argv) == 2
        assert f"is being written by process {holder.pid}" in capsys.readouterr().err
        assert not checkpoint.exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(argv) == 0  # its holder is gone: the lock is taken over, and released
    assert checkpoint.is_dir() and not lock.exists()
    with output_lock(checkpoint):
        assert lock.read_text() == str(__import__("os").getpid())
    assert not lock.exists()


def test_no_two_stages_write_one_output_at_once(micro, tmp_path, capsys):
    import shutil
    import subprocess
    import sys

    from stages.cli import main
    from swam_pipeline import channels
    from swam_pipeline.atomic import atomic_folder, output_lock
    from swam_pipeline.mcap_io import ChannelReader, ChannelWriter
    from swam_pipeline.proto.swam.training_pb2 import TrainingStep

    run = tmp_path / "run"
    shutil.copytree(micro, run)
    before = (run / "02_depth.mcap").read_bytes()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (run / ".02_depth.mcap.lock").write_text(str(holder.pid))
        assert main(["depth", "--run-dir", str(run), "--backend", "dataset", "--force"]) == 2
        assert f"02_depth.mcap: is being written by process {holder.pid}" in capsys.readouterr().err
        assert (run / "02_depth.mcap").read_bytes() == before
        (tmp_path / ".folder.lock").write_text(str(holder.pid))
        with pytest.raises(InputError, match="being written"):
            with atomic_folder(tmp_path / "folder"):
                pass
    finally:
        holder.kill()
        holder.wait()
    # the holder may write inside its own lock, and leaves none behind
    output = tmp_path / "out.mcap"
    with output_lock(output), ChannelWriter(output) as writer:
        writer.write(channels.TRAINING_STEP, TrainingStep(step=1), 1)
    assert len(list(ChannelReader(output).messages())) == 1
    assert not (tmp_path / ".out.mcap.lock").exists()


def test_a_checkpoint_with_a_damaged_weight_file_is_not_up_to_date_and_is_trained_again(micro, tmp_path, capsys):
    import json

    from stages.cli import main
    from swam_pipeline.planner import Planner

    checkpoint = tmp_path / "ckpt"
    argv = ["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "2", "--ckpt", str(checkpoint)]
    assert main(argv) == 0
    stamp = json.loads((checkpoint / "swam_stage.json").read_text())
    assert {"model/diffusion_pytorch_model.safetensors", "training_state.pt"} <= set(stamp["files"])
    capsys.readouterr()
    assert main(argv) == 0 and "is up to date" in capsys.readouterr().err
    weights = checkpoint / "model" / "diffusion_pytorch_model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])  # cut in half
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "diffusion_pytorch_model.safetensors has changed since" in err and "is up to date" not in err
    Planner.from_pretrained(checkpoint)  # whole again
    capsys.readouterr()
    assert main(argv) == 0 and "is up to date" in capsys.readouterr().err


@pytest.fixture(scope="module")
def trained(micro, tmp_path_factory):
    from stages.cli import main

    checkpoint = tmp_path_factory.mktemp("trained") / "ckpt"
    argv = ["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "2", "--ckpt", str(checkpoint)]
    assert main([*argv, "--threads", "1"]) == 0
    return checkpoint


@pytest.mark.parametrize(
    "field, value, named",
    [
        ("metric_waypoint_spacing", -1.0, "metric_waypoint_spacing"),
        ("metric_waypoint_spacing", float("inf"), "metric_waypoint_spacing"),
        ("sampling", {"steps": 0}, "sampling steps"),
        ("sampling", {"samples": 10_000_000}, "sampling samples"),
        ("sampling", {"noise_scale": float("nan")}, "sampling noise_scale"),
        ("sampling", {"sampler": "magic"}, "sampling sampler"),
        ("metric_waypoint_spacings", [0.25, "x"], "metric_waypoint_spacings"),
    ],
)
def test_a_planner_json_with_a_setting_out_of_range_is_refused_naming_the_field(
    trained, tmp_path, field, value, named
):
    import json
    import shutil

    from swam_pipeline.errors import InputError
    from swam_pipeline.planner import Planner, read_planner_info

    checkpoint = tmp_path / "ckpt"
    shutil.copytree(trained, checkpoint)
    info = json.loads((checkpoint / "planner.json").read_text())
    info[field] = value
    (checkpoint / "planner.json").write_text(json.dumps(info))
    with pytest.raises(InputError, match=f"planner.json {named}"):
        read_planner_info(checkpoint)
    with pytest.raises(InputError, match=named):
        Planner.from_pretrained(checkpoint)


def test_sampling_options_and_a_live_spacing_out_of_range_are_refused_in_one_line(micro, trained, capsys):
    from stages.cli import main

    assert main(["denoise", "--run-dir", str(micro), "--ckpt", str(trained), "--steps", "100000"]) == 2
    assert "the sampling options steps: expected an integer from 1 to 1000" in capsys.readouterr().err
    from swam_pipeline.errors import InputError
    from swam_pipeline.planner import Planner

    with pytest.raises(InputError, match="spacing: expected metres per waypoint unit"):
        Planner.from_pretrained(trained, spacing=-1.0)


def test_a_full_disk_during_a_checkpoint_write_leaves_the_previous_checkpoint_and_says_so(
    micro, trained, tmp_path, monkeypatch, capsys
):
    import shutil

    from safetensors import SafetensorError

    import swam_pipeline.model.training as training
    from stages.cli import main

    checkpoint = tmp_path / "ckpt"
    shutil.copytree(trained, checkpoint)
    before = {p.relative_to(checkpoint): p.read_bytes() for p in checkpoint.rglob("*") if p.is_file()}

    def full(*args, **kwargs):
        raise SafetensorError('Error while serializing: IoError(Os { code: 28, message: "No space left on device" })')

    monkeypatch.setattr(training.SWAMTransformer, "save_pretrained", full)
    argv = ["train", "--run-dir", str(micro), "--preset", "micro", "--steps", "4", "--ckpt", str(checkpoint)]
    assert main([*argv, "--fresh", "--threads", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "cannot write (No space left on device); what was there is left as it was" in err
    assert {p.relative_to(checkpoint): p.read_bytes() for p in checkpoint.rglob("*") if p.is_file()} == before


def test_a_run_file_without_crcs_is_refused_by_name(tmp_path):
    from stages.run_folder import read_run_file

    run = tmp_path / "run"
    run.mkdir()
    path = run / "01_decoded.mcap"
    with open(path, "wb") as f:
        writer = ProtobufWriter(f, enable_crcs=False)
        writer.write_message(channels.ROBOT_POSE.topic, pose_in_frame(0, "world", 0, 0, 0), log_time=0, publish_time=0)
        writer.finish()
    assert ChannelReader(path).files_without_crcs() == [path]  # valid MCAP all the same, readable as an input
    with pytest.raises(InputError, match="01_decoded.mcap: has no CRCs"):
        read_run_file(path)


# Each configuration document's validator, against any value: a setting is accepted exactly when it is a finite
# number of the right kind in its range, and anything else is one InputError or ValueError naming the setting.
_ANY_VALUE = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**12), max_value=10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(allow_nan=True), max_size=3),
)


@_SOME
@given(
    key=st.sampled_from(["steps", "samples", "noise_scale", "sampler", "ranking", "action_source"]), value=_ANY_VALUE
)
def test_sampling_settings_are_accepted_exactly_in_their_range(key, value):
    import math

    from swam_pipeline.planner import ACTION_SOURCES, MAX_NOISE_SCALE, MAX_SAMPLES, MAX_SAMPLING_STEPS, check_sampling
    from swam_pipeline.sampling import RANKINGS, SAMPLERS

    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    valid = {
        "steps": value is None or (isinstance(value, int) and number and 1 <= value <= MAX_SAMPLING_STEPS),
        "samples": value is None or (isinstance(value, int) and number and 1 <= value <= MAX_SAMPLES),
        "noise_scale": number and math.isfinite(value) and 0 <= value <= MAX_NOISE_SCALE,
        "sampler": isinstance(value, str) and value in SAMPLERS,
        "ranking": isinstance(value, str) and value in RANKINGS,
        "action_source": isinstance(value, str) and value in ACTION_SOURCES,
    }[key]
    try:
        check_sampling({key: value}, "planner.json sampling")
    except InputError as error:
        assert not valid and f"planner.json sampling {key}" in str(error) and "\n" not in str(error)
    else:
        assert valid


@_SOME
@given(
    field=st.sampled_from(["fov_deg", "width", "n_trees", "rate_hz", "waypoint_spacing_m", "noise", "ground_hues"]),
    value=_ANY_VALUE,
)
def test_world_settings_are_accepted_exactly_in_their_range(field, value):
    import math

    from swam_pipeline.world.config import CAMERA_RANGES, EFFECT_RANGES, WORLD_RANGES
    from swam_pipeline.world.style import world_from_dict

    group = "camera" if field in CAMERA_RANGES else "effects" if field in EFFECT_RANGES else None
    low, high, open_low = {**CAMERA_RANGES, **EFFECT_RANGES, **WORLD_RANGES}[field]
    integer = isinstance(low, int) and isinstance(high, int)

    def fits(v) -> bool:
        if isinstance(v, bool) or not (isinstance(v, int) if integer else isinstance(v, (int, float))):
            return False
        return math.isfinite(v) and (low < v if open_low else low <= v) and v <= high

    values = value if isinstance(value, list) else [value]
    shape = bool(value) if field == "ground_hues" else True  # a list of one or more hues; the others one number
    valid = (isinstance(value, list) == (field == "ground_hues")) and shape and all(fits(v) for v in values)
    settings = {group: {field: value}} if group else {field: value}
    try:
        world_from_dict(settings)
    except (ValueError, TypeError) as error:
        assert not valid and "\n" not in str(error)
    else:
        assert valid


def _damaged_copy(folder, tmp_path):
    """A copy of `folder` with 4 KB zeroed inside its weights (the file's size unchanged, its SHA-256 not)."""
    import shutil

    copy = tmp_path / folder.name
    shutil.copytree(folder, copy)
    weights = next(copy.rglob("*.safetensors"))
    data = bytearray(weights.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4096] = bytes(min(4096, len(data) - middle))
    weights.write_bytes(bytes(data))
    return copy, weights


def test_a_damaged_checkpoint_is_never_planned_with(micro, trained, tmp_path, capsys):
    """denoise (--force too), refine, distill and the Planner every other reader (live, navigate, sim, score) goes
    through check the stamp's hashes before loading a weight."""
    from stages.cli import main
    from swam_pipeline.errors import InputError
    from swam_pipeline.planner import Planner

    checkpoint, weights = _damaged_copy(trained, tmp_path)
    with pytest.raises(InputError, match="has changed since `swam train` wrote"):
        Planner.from_pretrained(checkpoint)
    run = tmp_path / "run"  # the micro run's files, and queries denoised with the checkpoint while it was whole
    run.mkdir()
    for name in ("01_decoded.mcap", "02_depth.mcap", "03_latents.mcap", "vae", "depth_model"):
        (run / name).symlink_to(micro / name)
    assert main(["denoise", "--run-dir", str(run), "--ckpt", str(trained), "--steps", "2"]) == 0
    for argv in (
        ["denoise", "--run-dir", str(run), "--ckpt", str(checkpoint), "--force"],
        ["refine", "--run-dir", str(run), "--ckpt", str(checkpoint), "--force"],
        ["distill", "--run-dir", str(run), "--ckpt", str(checkpoint), "--out", str(tmp_path / "student")],
    ):
        assert main(argv) == 2, argv
        _one_line_error(capsys, weights.name, "SHA-256")
    assert not (tmp_path / "student").exists()
    from conftest import free_endpoint

    assert main(["live", "--ckpt", str(checkpoint), "--listen", free_endpoint(), "--no-record"]) == 2
    _one_line_error(capsys, weights.name, "SHA-256")


def test_a_damaged_vae_or_depth_model_is_refused_by_name(micro, tmp_path):
    from swam_pipeline.depth.learned import LearnedDepth
    from swam_pipeline.errors import InputError
    from swam_pipeline.vae import load_vae

    vae, _ = _damaged_copy(micro / "vae", tmp_path)
    with pytest.raises(InputError, match="since `swam fit-vae` wrote"):
        load_vae(vae)
    depth, _ = _damaged_copy(micro / "depth_model", tmp_path)
    with pytest.raises(InputError, match="since `swam fit-depth` wrote"):
        LearnedDepth(depth)
