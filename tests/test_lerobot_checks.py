"""A LeRobot dataset is checked against itself before it is believed: each case is a micro run's own export with one
thing made to lie, and its decode ends in a one-line error naming the file, episode and field, or a counted skip with a
warning; never exit 0 with a changed output and nothing said, never a traceback."""

from __future__ import annotations

import json
import math
import pathlib
import shutil

import pytest

pytest.importorskip("av")
pytest.importorskip("pyarrow")

import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from conftest import small_world  # noqa: E402
from stages.cli import main  # noqa: E402
from swam_pipeline.world.layout import write_world  # noqa: E402


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """A micro run (10 trajectories of 12 frames, val and test queries) exported as v3.0 and as v2.1."""
    import dataclasses

    tmp = tmp_path_factory.mktemp("lies")
    world = dataclasses.replace(small_world(test_trajectories=2, queries=3), train_trajectories=8)
    root = write_world(tmp / "synthetic", world, workers=1)
    run = tmp / "run"
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(run)]) == 0
    for version in ("v3.0", "v2.1"):
        out = tmp / f"export_{version}"
        assert main(["export-lerobot", "--run-dir", str(run), "--out", str(out), "--codebase-version", version]) == 0
    return tmp


def _copy(exports, version="v3.0") -> pathlib.Path:
    target = exports / f"case_{len(list(exports.glob('case_*')))}"
    shutil.copytree(exports / f"export_{version}", target)
    return target


def _episodes(dataset):
    path = next((dataset / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    return path, pq.read_table(path)


def _rewrite(path, table, rows):
    pq.write_table(pa.Table.from_pylist(rows, schema=table.schema), path)


def _edit_episode(dataset, index, **values):
    path, table = _episodes(dataset)
    rows = table.to_pylist()
    rows[index].update(values)
    _rewrite(path, table, rows)


def _edit_rows(dataset, column, edit):
    """The data table's `column` (of every row, in file order) replaced by edit(values)."""
    path = dataset / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    rows = table.to_pylist()
    values = edit([row[column] for row in rows])
    for row, value in zip(rows, values):
        row[column] = value
    _rewrite(path, table, rows)


def _info(dataset, **values):
    path = dataset / "meta" / "info.json"
    info = json.loads(path.read_text())
    info.update(values)
    path.write_text(json.dumps(info))


def _swapped(values):
    values[3], values[4] = values[4], values[3]
    return values


def _camera_with_nan_fx(dataset):
    _, table = _episodes(dataset)
    camera = json.loads(table.to_pylist()[0]["swam/camera"])
    camera["fx"] = math.nan
    _edit_episode(dataset, 0, **{"swam/camera": json.dumps(camera)})


def _shifted_onto_the_next(dataset):
    key = "videos/observation.images.front"
    _, table = _episodes(dataset)
    following = table.to_pylist()[2]
    _edit_episode(dataset, 1, **{f"{key}/from_timestamp": following[f"{key}/from_timestamp"]})
    _edit_episode(dataset, 1, **{f"{key}/to_timestamp": following[f"{key}/to_timestamp"]})


def _val_episode(dataset) -> int:
    _, table = _episodes(dataset)
    return next(i for i, row in enumerate(table.to_pylist()) if row["swam/split"] == "val")


CASES = {
    "fps": (lambda d: _info(d, fps=8), "fps"),
    "a state of 1e300": (
        lambda d: _edit_rows(d, "observation.state", lambda v: v[:5] + [[1e300, 0.0, 0.0]] + v[6:]),
        "observation.state",
    ),
    "two timestamps swapped": (lambda d: _edit_rows(d, "timestamp", _swapped), "timestamp"),
    "an episode's timestamps reversed": (
        lambda d: _edit_rows(d, "timestamp", lambda v: v[:12][::-1] + v[12:]),
        "timestamp",
    ),
    "a NaN timestamp": (lambda d: _edit_rows(d, "timestamp", lambda v: v[:5] + [math.nan] + v[6:]), "timestamp"),
    "a NaN from_timestamp": (
        lambda d: _edit_episode(d, 1, **{"videos/observation.images.front/from_timestamp": math.nan}),
        "from_timestamp",
    ),
    "a video span on the next episode's": (_shifted_onto_the_next, "from_timestamp"),
    "an unknown split": (lambda d: _edit_episode(d, 2, **{"swam/split": "holdout"}), "swam/split"),
    "a NaN fx": (_camera_with_nan_fx, "swam/camera"),
    "a query beyond its episode": (
        lambda d: _edit_episode(d, _val_episode(d), **{"swam/query_goals": [8, 9, 30]}),
        "swam/query_goals",
    ),
    "a feature the table lacks": (
        lambda d: _info(
            d,
            features={
                **json.loads((d / "meta" / "info.json").read_text())["features"],
                "observation.extra": {"dtype": "float32", "shape": [1], "names": None},
            },
        ),
        "observation.extra",
    ),
}
V21_CASES = {
    "an unknown template field": (lambda d: _info(d, video_path="videos/{nope}/{video_key}.mp4"), "video_path"),
    "a chunks_size of abc": (lambda d: _info(d, chunks_size="abc"), "chunks_size"),
}


def _decode(dataset, run, capsys) -> tuple[int, str]:
    capsys.readouterr()
    code = main(["decode", "--data", "synthetic", "--lerobot", str(dataset), "--run-dir", str(run)])
    return code, capsys.readouterr().err


@pytest.mark.parametrize("version, case", [("v3.0", name) for name in CASES] + [("v2.1", name) for name in V21_CASES])
def test_a_dataset_that_lies_is_refused_in_one_line_or_skipped_and_counted(exports, tmp_path, capsys, version, case):
    tamper, field = (CASES | V21_CASES)[case]
    dataset = _copy(exports, version)
    tamper(dataset)
    code, err = _decode(dataset, tmp_path / "run", capsys)
    assert "Traceback" not in err
    if code:
        errors = [line for line in err.splitlines() if ": error: " in line]
        assert code == 2 and len(errors) == 1, err
        assert field in errors[0] and str(dataset) in errors[0], errors[0]
        assert not (tmp_path / "run" / "01_decoded.mcap").exists()
    else:
        warnings = [line for line in err.splitlines() if ": warning: " in line]
        assert warnings and any(field in line for line in warnings), err
        summary = next(line for line in err.splitlines() if "swam decode: wrote" in line)
        assert "no warnings" not in summary, summary


def test_the_untampered_exports_decode_without_a_word(exports, tmp_path, capsys):
    for version in ("v3.0", "v2.1"):
        code, err = _decode(exports / f"export_{version}", tmp_path / version, capsys)
        assert code == 0 and "warning" not in err.replace("no warnings", ""), err
