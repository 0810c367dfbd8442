"""Rendering speed and motion statistics of the synthetic world.

python bench/bench_render.py [--repeats 5] [--seeds 200] [--style outdoor]
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import multiprocessing as mp
import time

import numpy as np

from swam_pipeline.world import CameraConfig, WorldConfig, drive, make_scene, render, turn_statistics


def fps(style: str, cam: CameraConfig, repeats: int, n_traj: int = 4) -> list[float]:
    """Frames/s of batched whole-trajectory renders (scene and drive excluded), per repeat."""
    cfg = WorldConfig(style=style, camera=cam)
    jobs = []
    for s in range(n_traj):
        sc = make_scene(1000 + s, cfg)
        jobs.append((sc, drive(sc, 1000 + s, cfg)))
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        for sc, tr in jobs:
            render(sc, tr.position, tr.yaw, cam)
        out.append(n_traj * cfg.frames_per_trajectory / (time.perf_counter() - t))
    return out


def _render_job(args):
    seed, cfg = args
    sc = make_scene(seed, cfg)
    tr = drive(sc, seed, cfg)
    t = time.perf_counter()
    render(sc, tr.position, tr.yaw, cfg.camera)
    return time.perf_counter() - t


def fps_parallel(style: str, cam: CameraConfig, workers: int, n_traj: int = 32) -> tuple[float, float]:
    """Frames/s with `workers` processes: (render only, wall clock including scene + drive)."""
    cfg = WorldConfig(style=style, camera=cam)
    with mp.get_context("fork").Pool(workers) as pool:
        pool.map(_render_job, [(s, cfg) for s in range(workers)])  # warm up the workers
        t = time.perf_counter()
        times = pool.map(_render_job, [(2000 + s, cfg) for s in range(n_traj)], chunksize=1)
        wall = time.perf_counter() - t
    frames = n_traj * cfg.frames_per_trajectory
    return frames * workers / sum(times), frames / wall


def motion_stats(style: str, seeds: int) -> None:
    cfg = WorldConfig(style=style)
    turns, speeds = [], []
    t = time.perf_counter()
    for s in range(seeds):
        tr = drive(make_scene(s, cfg), s, cfg)
        turns.append(turn_statistics(tr.yaw, 8))
        speeds.append(np.linalg.norm(np.diff(tr.position, axis=0), axis=1) * cfg.rate_hz)
    gen = time.perf_counter() - t
    turns, speeds = np.concatenate(turns), np.concatenate(speeds)
    print(f"[{style}] {seeds} trajectories (scene+drive {gen / seeds * 1e3:.1f} ms each)")
    print(
        f"  |yaw change| over 8 steps: median {np.median(turns):.3f} rad, p90 {np.percentile(turns, 90):.3f}, "
        f"p99 {np.percentile(turns, 99):.3f}"
    )
    q = np.percentile(speeds, [5, 25, 50, 75, 95])
    print(
        "  speed m/s: p5 {:.2f} p25 {:.2f} median {:.2f} p75 {:.2f} p95 {:.2f}; stopped steps {:.2%}".format(
            *q, np.mean(speeds < 0.05)
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--style", default="both", choices=["outdoor", "indoor", "both"])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    styles = ["outdoor", "indoor"] if args.style == "both" else [args.style]
    for style in styles:
        for cam in (CameraConfig(64, 64), CameraConfig(160, 120), CameraConfig(320, 240)):
            r = fps(style, cam, args.repeats if cam.width < 320 else 2)
            print(
                f"[{style}] {cam.width}x{cam.height} fov {cam.fov_deg:g}: best {max(r):.0f} frames/s, "
                f"median {np.median(r):.0f} (single process)"
            )
        for cam in (CameraConfig(64, 64), CameraConfig(160, 120)):
            r, wall = fps_parallel(style, cam, args.workers)
            print(
                f"[{style}] {cam.width}x{cam.height}: {args.workers} processes: {r:.0f} frames/s rendering, "
                f"{wall:.0f} frames/s wall clock incl. scene + drive"
            )
    for style in styles:
        motion_stats(style, args.seeds)


if __name__ == "__main__":
    main()
