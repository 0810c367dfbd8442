"""Decode-stage throughput: frames decoded per second into 01_decoded.mcap.

    python bench/bench_decode.py [--trajectories 40] [--frames 40] [--size 64x64 160x120]

Renders a synthetic world (not timed), then times `swam decode` on it, which reads every JPEG,
checks it decodes, and writes images, depth, poses, transforms and segments with zstd chunks.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import pathlib
import tempfile
import time

from stages.cli import main as swam
from swam_pipeline.world.config import CameraConfig, WorldConfig
from swam_pipeline.world.layout import WorldDatasetConfig, write_world


def bench(size: str, trajectories: int, frames: int, repeats: int) -> None:
    width, height = map(int, size.split("x"))
    config = WorldDatasetConfig(
        world=WorldConfig(camera=CameraConfig(width=width, height=height), frames_per_trajectory=frames),
        train_trajectories=trajectories - max(1, trajectories // 10),
        test_trajectories=max(1, trajectories // 10),
        queries=20,
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = write_world(pathlib.Path(tmp) / "synthetic", config)
        total = trajectories * frames
        rates = []
        for _ in range(repeats):
            start = time.perf_counter()
            swam(
                [
                    "decode",
                    "--data",
                    "synthetic",
                    "--data-dir",
                    str(root),
                    "--run-dir",
                    str(pathlib.Path(tmp) / "run"),
                    "--force",
                ]
            )
            rates.append(total / (time.perf_counter() - start))
        size_mb = (pathlib.Path(tmp) / "run" / "01_decoded.mcap").stat().st_size / 1e6
    print(
        f"decode {size}: {total} frames, best {max(rates):.0f} frames/s, median {sorted(rates)[len(rates) // 2]:.0f} "
        f"frames/s over {repeats} runs; output {size_mb:.1f} MB (with depth)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trajectories", type=int, default=40)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--size", nargs="+", default=["64x64", "160x120"])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    for size in args.size:
        bench(size, args.trajectories, args.frames, args.repeats)


if __name__ == "__main__":
    main()
