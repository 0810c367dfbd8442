"""An output's mark names its kind: a stage replaces only a folder of its own kind that holds nothing it did not write;
anything else in the way is refused in one line and left as it was."""

from __future__ import annotations

import itertools
import json
import shutil

import pytest

from conftest import micro_run, small_world
from stages.cli import main
from swam_pipeline.atomic import OUTPUT_MARK, atomic_folder, check_replaceable
from swam_pipeline.errors import InputError

KINDS = ("checkpoint", "world model", "vae", "depth model", "distilled checkpoint", "world dataset", "lerobot dataset")


@pytest.mark.parametrize("written, asked", list(itertools.product(KINDS, KINDS)))
def test_a_folder_is_replaced_only_by_a_writer_of_its_kind(tmp_path, written, asked):
    folder = tmp_path / "out"
    with atomic_folder(folder, written) as staging:
        (staging / "weights.bin").write_bytes(b"1")
    if written == asked:
        check_replaceable(folder, asked)
    else:
        with pytest.raises(InputError, match=f"holds a {written} swam wrote, not a {asked}"):
            check_replaceable(folder, asked)


def test_an_older_swams_mark_is_read_from_the_folders_stamp_or_report(tmp_path):
    folder = tmp_path / "vae"
    folder.mkdir()
    (folder / OUTPUT_MARK).write_text("")
    (folder / "swam_stage.json").write_text(json.dumps({"stage": "fit-vae"}))
    check_replaceable(folder, "vae")
    with pytest.raises(InputError, match="holds a vae swam wrote, not a checkpoint"):
        check_replaceable(folder, "checkpoint")
    # a baseline's folder an older swam wrote holds a training report, as a checkpoint does: either may be it
    baseline = tmp_path / "gnm"
    baseline.mkdir()
    (baseline / OUTPUT_MARK).write_text("")
    (baseline / "train_report.json").write_text("{}")
    check_replaceable(baseline, "baseline model")
    with pytest.raises(InputError, match="not a lerobot dataset"):
        check_replaceable(baseline, "lerobot dataset")


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    """A micro run through training, a world, and the run exported as a LeRobot and a GNM dataset."""
    tmp = tmp_path_factory.mktemp("kinds")
    run = micro_run(tmp, small_world(test_trajectories=2, queries=3), "train")
    assert main(["export-lerobot", "--run-dir", str(run), "--out", str(tmp / "lerobot")]) == 0
    assert main(["export-gnm", "--run-dir", str(run), "--out", str(tmp / "gnm")]) == 0
    return tmp, run


def _untouched(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _refused(capsys, argv, folder, *fragments):
    before = _untouched(folder)
    capsys.readouterr()
    assert main(argv) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if ": error: " in line]
    assert len(errors) == 1, errors
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    assert _untouched(folder) == before


def test_an_export_replaces_no_checkpoint_vae_world_or_users_folder(outputs, tmp_path, capsys):
    tmp, run = outputs
    export = ["export-lerobot", "--run-dir", str(run), "--out"]
    _refused(
        capsys, [*export, str(run / "ckpt")], run / "ckpt", "holds a checkpoint swam wrote, not a lerobot dataset"
    )
    _refused(capsys, [*export, str(run / "vae")], run / "vae", "holds a vae")
    _refused(capsys, [*export, str(tmp / "run" / ".." / "synthetic")], tmp / "synthetic", "holds a world dataset")
    users = tmp_path / "mine"
    users.mkdir()
    (users / "world.json").write_text("{}")
    (users / "notes.txt").write_text("keep me")
    _refused(capsys, [*export, str(users)], users, "not written by swam")


def test_a_file_a_user_added_inside_an_earlier_export_stops_the_next(outputs, tmp_path, capsys):
    tmp, run = outputs
    export = tmp_path / "lerobot"
    shutil.copytree(tmp / "lerobot", export)
    (export / "meta" / "my_notes.md").write_text("mine")
    _refused(
        capsys,
        ["export-lerobot", "--run-dir", str(run), "--out", str(export)],
        export,
        "meta/my_notes.md",
        "was not written by swam",
    )
    (export / "meta" / "my_notes.md").unlink()
    assert main(["export-lerobot", "--run-dir", str(run), "--out", str(export)]) == 0


def test_every_folder_writing_stage_refuses_another_kind(outputs, tmp_path, capsys):
    tmp, run = outputs
    _refused(capsys, ["export-gnm", "--run-dir", str(run), "--out", str(tmp / "lerobot")], tmp / "lerobot", "lerobot")
    _refused(capsys, ["world", "--preset", "micro", "--out", str(run / "ckpt")], run / "ckpt", "checkpoint")
    _refused(
        capsys,
        ["train", "--run-dir", str(run), "--preset", "micro", "--steps", "2", "--ckpt", str(run / "vae")],
        run / "vae",
        "holds a vae",
    )
    _refused(
        capsys,
        ["distill", "--run-dir", str(run), "--preset", "micro", "--steps", "2", "--out", str(run / "depth_model")],
        run / "depth_model",
        "holds a depth model",
    )
    # a run whose vae/ and depth_model/ are other kinds: fit-vae and fit-depth refuse to write over them
    other = tmp_path / "run"
    other.mkdir()
    (other / "01_decoded.mcap").symlink_to(run / "01_decoded.mcap")
    (other / "02_depth.mcap").symlink_to(run / "02_depth.mcap")
    shutil.copytree(run / "ckpt", other / "vae")
    shutil.copytree(run / "vae", other / "depth_model")
    _refused(capsys, ["fit-vae", "--run-dir", str(other), "--preset", "micro"], other / "vae", "holds a checkpoint")
    _refused(capsys, ["fit-depth", "--run-dir", str(other), "--preset", "micro"], other / "depth_model", "holds a vae")
