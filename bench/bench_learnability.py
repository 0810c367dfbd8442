"""Is planning from images learnable in the synthetic world?

Generates training and test trajectories through the world API (distinct seeds), cuts them into
segments (start frame k, goal frame k+8, target = the 8 waypoints k+1..k+8 in the start frame,
x forward / y left, in 0.25 m units), trains the GNM baseline's siamese CNN
(swam_pipeline.baselines.GNMPolicy) for a fixed wall-clock budget and compares its ATE on the test
segments with the training set's mean path.

    python bench/bench_learnability.py --minutes 10 --train-trajectories 1000 --test-trajectories 80
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import math
import multiprocessing as mp
import time
from dataclasses import replace

import numpy as np
import torch

from swam_pipeline.baselines import GNMPolicy
from swam_pipeline.world import CameraConfig, WorldConfig, generate_trajectory, turn_statistics

HORIZON = 8
UNIT_M = 0.25


def _gen(args):
    seed, cfg = args
    traj, rgb, depth = generate_trajectory(seed, cfg)
    return traj.position, traj.yaw, rgb, depth.astype(np.float16)


def generate(seeds, cfg: WorldConfig, workers: int):
    """Trajectories for the given seeds: pos [N,T,2], yaw [N,T], rgb [N,T,H,W,3], depth f16 [N,T,H,W]."""
    jobs = [(int(s), cfg) for s in seeds]
    if workers > 1:
        with mp.get_context("fork").Pool(workers) as pool:
            out = pool.map(_gen, jobs, chunksize=8)
    else:
        out = [_gen(j) for j in jobs]
    return tuple(np.stack(x) for x in zip(*out))


def segments(pos, yaw):
    """Segment index (traj, k) and targets [S, 8, 2] in waypoint units in the start frame."""
    N, T = yaw.shape
    ks = np.arange(T - HORIZON)
    ti, ki = np.repeat(np.arange(N), len(ks)), np.tile(ks, N)
    fut = pos[ti[:, None], ki[:, None] + np.arange(1, HORIZON + 1)] - pos[ti, ki][:, None]
    c, s = np.cos(yaw[ti, ki])[:, None], np.sin(yaw[ti, ki])[:, None]
    local = np.stack([c * fut[..., 0] + s * fut[..., 1], -s * fut[..., 0] + c * fut[..., 1]], -1)
    return ti, ki, (local / UNIT_M).astype(np.float32)


def ate(pred, gt):
    """Per-segment ATE: RMSE over the 8 waypoints of the Euclidean error (no alignment)."""
    return np.sqrt(((pred - gt) ** 2).sum(-1).mean(-1))


def to_input(rgb, depth, use_depth):
    """uint8 [B,H,W,3] (+ depth) -> float tensor [B,C,H,W]."""
    x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)
    if use_depth:
        d = torch.from_numpy(depth.astype(np.float32)).nan_to_num(posinf=50.0)
        d = (1.0 / (1.0 + d)).unsqueeze(1) * 2 - 1  # inverse depth: sky -> ~0, near -> 1
        x = torch.cat([x, d], 1)
    return x.contiguous(memory_format=torch.channels_last)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--train-trajectories", type=int, default=1000)
    ap.add_argument("--test-trajectories", type=int, default=80)
    ap.add_argument("--style", default="outdoor")
    ap.add_argument("--zero-shot-style", default="indoor", help="extra test set in an unseen style ('' to skip)")
    ap.add_argument("--depth", action="store_true", help="add inverse depth as a 4th input channel")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(2)
    torch.manual_seed(args.seed)
    cfg = WorldConfig(style=args.style, camera=CameraConfig(64, 64))

    t0 = time.perf_counter()
    train = generate(range(args.train_trajectories), cfg, args.workers)
    test_seeds = range(10_000_000, 10_000_000 + args.test_trajectories)
    tests = {args.style: generate(test_seeds, cfg, args.workers)}
    if args.zero_shot_style:
        tests[args.zero_shot_style] = generate(test_seeds, replace(cfg, style=args.zero_shot_style), args.workers)
    gen_s = time.perf_counter() - t0
    n_frames = (args.train_trajectories + args.test_trajectories * len(tests)) * cfg.frames_per_trajectory
    print(
        f"generation: {n_frames} frames in {gen_s:.1f} s ({n_frames / gen_s:.0f} frames/s incl. scene+drive, "
        f"{args.workers} workers)"
    )

    pos, yaw, rgb, depth = train
    turns = np.concatenate([turn_statistics(y, HORIZON) for y in yaw])
    print(
        f"train: {len(yaw)} trajectories; turn over 8 steps median {np.median(turns):.2f} rad, "
        f"p90 {np.percentile(turns, 90):.2f}"
    )
    ti, ki, tgt = segments(pos, yaw)
    mean_path = tgt.mean(0)
    mu, sd = torch.from_numpy(mean_path), torch.from_numpy(tgt.std(0) + 1e-3)
    print(f"train segments {len(ti)}; test segments {[len(segments(v[0], v[1])[0]) for v in tests.values()]}")

    model = GNMPolicy(in_channels=4 if args.depth else 3).to(memory_format=torch.channels_last)
    print(f"model parameters: {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M")
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    budget = args.minutes * 60
    rng = np.random.default_rng(args.seed)
    t_start, steps, seen = time.perf_counter(), 0, 0
    flip_y = torch.tensor([1.0, -1.0])
    model.train()
    while True:
        frac = (time.perf_counter() - t_start) / budget
        if frac >= 1:
            break
        for g in opt.param_groups:  # warm-up, then cosine decay over the wall-clock budget
            g["lr"] = args.lr * min(1.0, frac / 0.03) * 0.5 * (1 + math.cos(math.pi * frac))
        b = rng.integers(0, len(ti), args.batch)
        xs = to_input(rgb[ti[b], ki[b]], depth[ti[b], ki[b]], args.depth)
        xg = to_input(rgb[ti[b], ki[b] + HORIZON], depth[ti[b], ki[b] + HORIZON], args.depth)
        y = torch.from_numpy(tgt[b])
        # Mirror augmentation: flipping both images left-right mirrors the path (y -> -y).
        flip = torch.from_numpy(rng.uniform(size=args.batch) < 0.5)
        xs[flip], xg[flip] = xs[flip].flip(-1), xg[flip].flip(-1)
        y[flip] = y[flip] * flip_y
        pred = model(xs, xg) * sd + mu
        loss = ((pred - y) ** 2).sum(-1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        steps, seen = steps + 1, seen + args.batch
        if steps % 200 == 0:
            print(
                f"  step {steps} ({time.perf_counter() - t_start:.0f} s, {seen / len(ti):.1f} epochs) "
                f"train MSE {loss.item():.3f}",
                flush=True,
            )
    train_s = time.perf_counter() - t_start
    print(f"trained {steps} steps, {seen / len(ti):.1f} epochs, {seen / train_s:.0f} samples/s, {train_s:.0f} s")

    model.eval()
    for name, (p, yw, im, dp) in tests.items():
        sti, ski, sgt = segments(p, yw)
        preds = []
        with torch.no_grad():
            for i in range(0, len(sti), 512):
                s = slice(i, i + 512)
                xs = to_input(im[sti[s], ski[s]], dp[sti[s], ski[s]], args.depth)
                xg = to_input(im[sti[s], ski[s] + HORIZON], dp[sti[s], ski[s] + HORIZON], args.depth)
                preds.append((model(xs, xg) * sd + mu).numpy())
        pred = np.concatenate(preds)
        a_pol, a_mean = ate(pred, sgt), ate(np.broadcast_to(mean_path, sgt.shape), sgt)
        f_pol = np.linalg.norm(pred[:, -1] - sgt[:, -1], axis=-1)
        f_mean = np.linalg.norm(mean_path[-1] - sgt[:, -1], axis=-1)
        tag = "" if name == args.style else " (unseen style, zero-shot)"
        print(
            f"[test {name}{tag}] {len(sti)} segments: ATE policy {a_pol.mean():.3f}, mean path {a_mean.mean():.3f}, "
            f"ratio {a_pol.mean() / a_mean.mean():.3f} ({100 * (1 - a_pol.mean() / a_mean.mean()):.1f}% below); "
            f"final error {f_pol.mean():.3f} vs {f_mean.mean():.3f}"
        )
        dist = np.linalg.norm(sgt[:, -1], axis=-1) * UNIT_M
        for lo, hi in ((0, 1.2), (1.2, 1.8), (1.8, 10)):
            m = (dist >= lo) & (dist < hi)
            if m.any():
                print(
                    f"    8-step distance {lo:.1f}-{hi:.1f} m ({m.sum()}): ATE {a_pol[m].mean():.3f} vs "
                    f"mean path {a_mean[m].mean():.3f}"
                )


if __name__ == "__main__":
    main()
