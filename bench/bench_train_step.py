"""Where a training step's time goes: SWAM's (its clips' frames, actions, condition pairs, attention and the MLPs, the
backward pass, the optimizer) beside GNM's, on a run's own latent cache and frames, one JSON line per method.

    python bench/bench_train_step.py --run-dir runs/synthetic_mix [--steps 12] [--threads 1] [--batch 16]
        [--condition-batch 64] [--preset tiny] [--out docs/results/train_step.jsonl]

The forward pass is split by module (forward hooks around each named part, so a part's time includes what it calls);
backward and the optimizer are timed whole. Per example: the step's seconds over the (start, goal, path) triples its
losses see (swam_pipeline.budget.StopRule), and torch's FLOP count of the step.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import collections
import dataclasses
import json
import pathlib
import platform
import statistics
import subprocess
import time

import torch

from stages.run_folder import DEFAULT_RUN_DIR

from swam_pipeline.budget import step_flops


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return ""


class PartTimer:
    """Wall time of each named module's forward, summed over a step (nested parts include their children)."""

    def __init__(self, parts: dict[str, torch.nn.Module]):
        self.seconds: dict[str, float] = collections.defaultdict(float)
        self._began: dict[str, list[float]] = collections.defaultdict(list)
        for name, module in parts.items():
            module.register_forward_pre_hook(lambda _m, _i, name=name: self._began[name].append(time.perf_counter()))
            module.register_forward_hook(lambda _m, _i, _o, name=name: self._stop(name))

    def _stop(self, name: str) -> None:
        self.seconds[name] += time.perf_counter() - self._began[name].pop()

    def reset(self) -> None:
        self.seconds.clear()


def swam_parts(model) -> dict[str, torch.nn.Module]:
    blocks = model.backbone.transformer_blocks
    parts = {
        "patch embedding (frames, conditions, actions in)": model.backbone.patch_embed,
        "transformer blocks": blocks,
        "condition encoder": model.condition_encoder,
        "VGAR": model.vgar,
    }
    for index, block in enumerate(blocks):
        parts[f"block {index}: attention"] = block.attn1
        parts[f"block {index}: MLP"] = block.ff
    return {name: module for name, module in parts.items() if module is not None}


def measure_swam(run_dir: pathlib.Path, steps: int, batch: int, condition_batch: int, preset: str = "tiny") -> dict:
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import (
        TRAIN_PRESETS,
        StepBatches,
        _Losses,
        action_statistics,
        build_model,
        condition_rows,
        make_scheduler,
        segment_batch_sizes,
        segment_tokens,
    )

    data = load_segments(ChannelReader(run_dir / "03_latents.mcap"))
    lengths = {min(data.lengths): data.lengths[min(data.lengths)]}
    data = data.subset(lengths[min(lengths)])
    config = dataclasses.replace(TRAIN_PRESETS[preset], batch_size=batch, condition_batch_size=condition_batch)
    model = build_model(config, data.latent_shape[0], None, action_statistics(data)).train()
    scheduler = make_scheduler(config)
    losses_of = _Losses(model, scheduler)
    from swam_pipeline.model.training import parameter_groups

    optimizer = torch.optim.Adam(parameter_groups(model, config), lr=config.learning_rate, eps=config.adam_eps)
    pool = condition_rows(data, config.condition_goal_steps, model.config.horizon) if condition_batch else None
    batch_sizes = segment_batch_sizes(segment_tokens(data, model.config.patch_size), config)
    batches = StepBatches(data, config, data.lengths, batch_sizes, 0, 1, pool, model.config.horizon)
    timer = PartTimer(swam_parts(model))
    phases = collections.defaultdict(list)
    parts = collections.defaultdict(list)
    flops = 0
    for step in range(steps + 2):
        began = time.perf_counter()
        item = batches[step]
        item.pop("rows")
        read = time.perf_counter()
        generator = torch.Generator().manual_seed(step)
        timer.reset()

        def forward_backward():
            losses = losses_of(item, config, generator)
            forward_done = time.perf_counter()
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            return forward_done

        if step == 0:
            flops = step_flops(forward_backward)
            continue
        forward_done = forward_backward()
        backward_done = time.perf_counter()
        optimizer.step()
        done = time.perf_counter()
        if step == 1:
            continue  # warm-up
        phases["read the batch"].append(read - began)
        phases["forward and losses"].append(forward_done - read)
        phases["backward"].append(backward_done - forward_done)
        phases["optimizer"].append(done - backward_done)
        phases["step"].append(done - began)
        for name, seconds in timer.seconds.items():
            parts[name].append(seconds)
    examples = batch + condition_batch
    step_s = statistics.median(phases["step"])
    frames = item["target_rgb"].shape[1]
    latent = tuple(item["target_rgb"].shape[2:])
    patch = model.config.patch_size
    return {
        "method": "swam",
        "batch": batch,
        "condition_batch": condition_batch,
        "frames_per_clip": int(frames),
        "latent": list(latent),
        "visual_tokens_per_frame": (latent[1] // patch) * (latent[2] // patch),
        "examples_per_step": examples,
        "step_s": round(step_s, 4),
        "per_example_ms": round(1000 * step_s / examples, 3),
        "flops_per_step": flops,
        "flops_per_example": flops // examples,
        "phases_s": {name: round(statistics.median(values), 4) for name, values in phases.items()},
        "forward_parts_s": {name: round(statistics.median(values), 4) for name, values in parts.items()},
    }


def measure_gnm(run_dir: pathlib.Path, steps: int, preset: str = "tiny") -> dict:
    from swam_pipeline.baselines import load_planning_set
    from swam_pipeline.baselines.gnm import GNM_PRESETS, GNMPolicy
    from swam_pipeline.mcap_io import ChannelReader

    kwargs, config = GNM_PRESETS[preset]
    model = GNMPolicy(**kwargs).train()
    data = load_planning_set(ChannelReader(run_dir / "01_decoded.mcap"), "train", model.config.image_size)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=1e-4)
    targets = torch.from_numpy(data.waypoints).float()
    generator = torch.Generator().manual_seed(0)
    times, flops = [], 0
    for step in range(steps + 2):
        rows = torch.randint(len(data), (config.batch_size,), generator=generator).numpy()
        began = time.perf_counter()
        start = model.to_input(data.frames[data.start_rows[rows]], "cpu")
        goal = model.to_input(data.frames[data.goal_rows[rows]], "cpu")

        def forward_backward():
            loss = torch.nn.functional.mse_loss(model(start, goal), targets[rows])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()

        if step == 0:
            flops = step_flops(forward_backward)
            continue
        forward_backward()
        optimizer.step()
        if step > 1:
            times.append(time.perf_counter() - began)
    step_s = statistics.median(times)
    return {
        "method": "gnm",
        "batch": config.batch_size,
        "examples_per_step": config.batch_size,
        "step_s": round(step_s, 4),
        "per_example_ms": round(1000 * step_s / config.batch_size, 3),
        "flops_per_step": flops,
        "flops_per_example": flops // config.batch_size,
    }


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--condition-batch", type=int, default=64)
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--out", type=pathlib.Path, help="append the rows to this JSON-lines file")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    context = {"run_dir": str(args.run_dir), "threads": args.threads, "commit": _commit(), "machine": platform.node()}
    rows = [
        measure_swam(args.run_dir, args.steps, args.batch, args.condition_batch, args.preset) | context,
        measure_gnm(args.run_dir, args.steps, args.preset) | context,
    ]
    for row in rows:
        print(json.dumps(row))
    if args.out:
        with args.out.open("a") as out:
            out.writelines(json.dumps(row) + "\n" for row in rows)
    return rows


if __name__ == "__main__":
    main()
