"""Decode in memory that does not grow with an episode's length: a LeRobot dataset (video) and a raw RECON log, each
of one episode of 2,000 and of 20,000 frames, decoded in a process of its own; its peak RSS (the stage log's) printed.
Before the frames went to a scratch spool on disk, the 20,000-frame decodes held every frame: 184 MB (LeRobot, 96x64)
and 405 MB (RECON, 320x240) above the 2,000-frame ones."""

import json
import os
import subprocess
import sys
from collections.abc import Sequence

import numpy as np
import pytest

from conftest import ROOT
from robot_logs import write_recon_hdf5

SHORT, LONG = 2_000, 20_000
# What 18,000 more frames may add: their poses, stamps and spool offsets (some 100 bytes a frame), not their images.
GROWTH_MB = 60


class _Frames(Sequence):
    """An episode's frames made when asked for (the writer reads them one at a time): a moving pattern, [64, 96, 3]."""

    def __init__(self, count: int):
        self.count = count

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, i: int) -> np.ndarray:
        if not 0 <= i < self.count:
            raise IndexError(i)
        y, x = np.mgrid[0:64, 0:96]
        return np.stack([(x + i) % 256, (2 * y + i) % 256, (x + y + 3 * i) % 256], axis=-1).astype(np.uint8)


def _lerobot(root, frames: int):
    pytest.importorskip("av")
    from swam_pipeline.datasets.lerobot.writer import ExportEpisode, LeRobotWriter

    t = np.arange(frames) * 0.25
    position = np.stack([0.3 * t, np.sin(t / 10)], axis=1)
    yaw = np.arctan2(np.cos(t / 10) / 10, 0.3)
    root.mkdir()
    writer = LeRobotWriter(root, fps=4.0)
    writer.add(ExportEpisode("long", _Frames(frames), position, yaw, dataset="recon", spacing=0.25))
    writer.close()
    return ["--lerobot", str(root)]


def _recon(root, frames: int):
    pytest.importorskip("h5py")
    root.mkdir()
    write_recon_hdf5(root / "long.h5", length=frames)
    return ["--logs", str(root)]


def _decode_peak_mb(source: list[str], run) -> float:
    subprocess.run(
        [sys.executable, "-m", "stages.cli", "decode", "--data", "recon", *source, "--run-dir", str(run)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        check=True,
        capture_output=True,
    )
    (row,) = [json.loads(line) for line in (run / "stage_log.jsonl").read_text().splitlines()]
    return row["peak_rss_mb"]


@pytest.mark.parametrize("layout", [_lerobot, _recon], ids=["lerobot", "recon_hdf5"])
def test_decoding_an_episode_ten_times_as_long_takes_no_more_memory(layout, tmp_path):
    peaks = {}
    for frames in (SHORT, LONG):
        source = layout(tmp_path / f"data_{frames}", frames)
        peaks[frames] = _decode_peak_mb(source, tmp_path / f"run_{frames}")
    print(
        f"decode {layout.__name__[1:]}: peak RSS {peaks[SHORT]:.0f} MB at {SHORT:,} frames, {peaks[LONG]:.0f} MB at "
        f"{LONG:,}"
    )
    assert peaks[LONG] - peaks[SHORT] < GROWTH_MB, peaks
