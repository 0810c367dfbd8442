"""Can SWAM's transformer read the path from start and goal when it is asked to directly?

    python bench/bench_action_pathway.py --run-dir runs/synthetic_mix --method transformer --minutes 6 \
        [--model patch_size=2 pair_condition=True] [--set learning_rate=1e-3] [--slots 2] [--batch 16]

The `swam_no_condition_encoder` ablation plans the mean path: its action tokens never learn to read
start and goal from the diffusion loss. This bench removes the diffusion from the question. Under
the same wall-clock budget, on the run's latent cache (train segments; val queries scored, the test
split is never read), it trains

- `encoder`: SWAM's ConditionEncoder alone as a regressor (the `condition_encoder_only` baseline,
  its learning rate and segments a step), the reference;
- `transformer`: the preset's SWAMTransformer without the encoder, as a regressor: every frame slot
  and every action pure noise at t = T (the planner's first step), start and goal in their condition
  slots, trained on the mean squared error of its clean-action estimate against the true actions.
  That estimate is the one SWAM's sampling starts from, so a backbone that cannot learn it here
  cannot learn it through the diffusion loss either. `--slots 2` keeps only the start and goal slots
  (a quarter of the tokens).

and prints, every --eval-every steps and at the end, the ATE of the regressed path on the val
queries and on as many training segments (fitting against generalising), the mean path's on each,
and the goal-replaced sensitivity (the plan's change when the goal is replaced by the next query's,
as a fraction of the true paths' change; swam_pipeline.evaluation.diagnostics' definition).

`--method run` trains nothing: it scores the run's own trained action pathways the same way (SWAM,
the swam_no_condition_encoder and swam_no_frame_loss ablations, each with its val-chosen actions,
the ConditionEncoder inside each read by its own regression head, and condition_encoder_only), on
val and on training segments.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import dataclasses
import functools
import json
import pathlib
import sys
import time

import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from bench_frames import append_json_line  # noqa: E402
from stages.arguments import key_value_overrides  # noqa: E402
from swam_pipeline.baselines.condition_regressor import ConditionRegressor, train_condition_regressor  # noqa: E402
from swam_pipeline.baselines.mean_path import mean_path  # noqa: E402
from swam_pipeline.budget import BudgetedSchedule  # noqa: E402
from swam_pipeline.datasets.actions import normalized_to_waypoints  # noqa: E402
from swam_pipeline.evaluation.diagnostics import goal_replaced_sensitivity  # noqa: E402
from swam_pipeline.evaluation import mean_ate, plan_cached, planning_rows, true_waypoints  # noqa: E402
from swam_pipeline.mcap_io import ChannelReader  # noqa: E402
from swam_pipeline.model.data import load_segments  # noqa: E402
from swam_pipeline.model.training import (  # noqa: E402
    TRAIN_PRESETS,
    action_statistics,
    make_scheduler,
    regress_from_conditions,
)
from swam_pipeline.model.transformer import SWAMTransformer  # noqa: E402
from swam_pipeline.optim import take_step  # noqa: E402
from swam_pipeline.planner import Planner  # noqa: E402
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402


def _replaced(ends: dict) -> dict:
    """Each query's goal replaced by the next query's."""
    return {
        **ends,
        **{name: torch.roll(ends[name], -1, dims=0) for name in ("goal_rgb", "goal_depth")},
    }


def mirrored(ends: dict, which: torch.Tensor) -> dict:
    """The segments where `which` is set seen in a mirror: latents flipped left-right (the VAE's convolutions make
    that close to the latent of the flipped frame), the lateral component of every normalised delta negated (its
    range is symmetric)."""
    flipped = {
        name: torch.where(which.view(-1, 1, 1, 1), ends[name].flip(-1), ends[name])
        for name in ("start_rgb", "goal_rgb", "start_depth", "goal_depth")
    }
    sign = torch.tensor([1.0, -1.0])
    return {**ends, **flipped, "actions": torch.where(which.view(-1, 1, 1), ends["actions"] * sign, ends["actions"])}


@torch.no_grad()
def encoder_head_plan(model: SWAMTransformer, segments, rows: list[int]) -> np.ndarray:
    """Waypoints from a joint model's ConditionEncoder read by the head its auxiliary loss trains (no transformer)."""
    ends = segments.ends(torch.tensor(rows))
    vector = model.encode_conditions(ends["start_rgb"], ends["goal_rgb"], ends["start_depth"], ends["goal_depth"])
    standardized = model.condition_head(vector[:, 0]).view(len(rows), model.config.horizon, model.config.action_dim)
    return normalized_to_waypoints(model.unstandardize_actions(standardized))


def run_models(run_dir: pathlib.Path):
    """(name, plan(segments, rows) -> waypoints) for each of the run's trained action pathways that exists."""
    planners = {
        "swam": run_dir / "ckpt",
        **{name: run_dir / "ablation" / name / "ckpt" for name in ("swam_no_condition_encoder", "swam_no_frame_loss")},
    }
    for name, folder in planners.items():
        if (folder / "planner.json").exists():
            planner = Planner.from_pretrained(folder)
            yield name, lambda segments, rows, planner=planner: plan_cached(planner, segments, rows)
            if planner.model.condition_head is not None:
                yield f"{name}: its encoder's own head", functools.partial(encoder_head_plan, planner.model)
        else:
            print(f"{name}: no checkpoint at {folder}, skipped", flush=True)
    folder = run_dir / "ablation" / "condition_encoder_only" / "baselines" / "condition_encoder_only"
    if (folder / "config.json").exists():
        regressor = ConditionRegressor.from_pretrained(folder).eval()
        yield "condition_encoder_only", lambda segments, rows: regressor.plan(segments.batch(torch.tensor(rows)))
    else:
        print(f"condition_encoder_only: no model at {folder}, skipped", flush=True)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--method", choices=("encoder", "transformer", "run"), default="transformer")
    parser.add_argument("--minutes", type=float, default=4.0, help="training budget")
    parser.add_argument("--batch", type=int, help="segments a step (default: the encoder's, batch + condition batch)")
    parser.add_argument("--slots", type=int, default=8, help="frame slots the transformer sees (2: start and goal)")
    parser.add_argument(
        "--zero-frames",
        action="store_true",
        help="zeros in the noisy frame channels instead of noise (no distraction)",
    )
    parser.add_argument(
        "--mirror", action="store_true", help="augment: half the segments mirrored left-right, lateral actions negated"
    )
    parser.add_argument("--weight-decay", type=float, default=0.0, help="AdamW's decoupled weight decay")
    parser.add_argument("--eval-every", type=int, default=200)
    parser.add_argument("--queries", type=int, default=100, help="val queries")
    parser.add_argument("--set", nargs="*", default=[], help="TrainConfig overrides, key=value")
    parser.add_argument("--model", nargs="*", default=[], help="SWAMTransformer config overrides, key=value")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--json", type=pathlib.Path, help="append the results as one JSON line to this file")
    parser.add_argument("--label", default="")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    latents = ChannelReader(args.run_dir / "03_latents.mcap")
    data, val = load_segments(latents, "train"), load_segments(latents, "val")
    rows = planning_rows(val, args.queries)
    truth = true_waypoints(val, rows)
    val_ends = val.ends(torch.tensor(rows))
    # As many training segments, evenly spread: fitting (train) against generalising (val).
    fit_rows = planning_rows(data)
    fit_rows = [fit_rows[i] for i in np.linspace(0, len(fit_rows) - 1, len(rows)).astype(int)]
    train_truth, train_ends = true_waypoints(data, fit_rows), data.ends(torch.tensor(fit_rows))
    mean_waypoints = mean_path(true_waypoints(data, planning_rows(data)))
    val_mean_path, train_mean_path = mean_ate(mean_waypoints, truth), mean_ate(mean_waypoints, train_truth)
    config = dataclasses.replace(
        TRAIN_PRESETS[args.preset], **{"budget_s": args.minutes * 60.0, **key_value_overrides(args.set)}
    )
    label = args.label or args.method
    print(
        f"{label}: {len(data)} train segments, {len(rows)} VAL queries; mean path ATE {val_mean_path:.3f} (on as many "
        f"training segments {train_mean_path:.3f})",
        flush=True,
    )
    history, began = [], time.perf_counter()

    def report(step: int, regress, unstandardize) -> dict:
        with torch.no_grad():
            planned, replaced, fitted = (
                normalized_to_waypoints(unstandardize(regress(ends, torch.Generator().manual_seed(0))))
                for ends in (val_ends, _replaced(val_ends), train_ends)
            )
        result = {
            "step": step,
            "seconds": round(time.perf_counter() - began, 1),
            "train_ate": round(mean_ate(fitted, train_truth), 4),
            "val_ate": round(mean_ate(planned, truth), 4),
            "goal_replaced": round(goal_replaced_sensitivity(planned, replaced, truth), 4),
        }
        history.append(result)
        print(json.dumps(result), flush=True)
        return result

    if args.method == "run":
        scores = {}
        for name, plan in run_models(args.run_dir):
            scores[name] = {
                "train_ate": round(mean_ate(plan(data, fit_rows), train_truth), 4),
                "val_ate": round(mean_ate(plan(val, rows), truth), 4),
            }
            print(json.dumps({"model": name, **scores[name]}), flush=True)
        history.append(scores)
        parameters = None
    elif args.method == "encoder":
        model, report_ = train_condition_regressor(data, val, args.preset, config)
        regress = lambda ends, generator: model(  # noqa: E731
            ends["start_rgb"], ends["goal_rgb"], ends["start_depth"], ends["goal_depth"]
        )
        report(report_["steps"], regress, model.unstandardize)
        parameters = sum(p.numel() for p in model.parameters())
    else:
        shape = SWAMTransformer.load_config_from_preset(config.preset)
        kwargs = {**config.model_kwargs(), "condition_width": 0, "use_vgar": False}
        torch.manual_seed(config.seed)
        model = SWAMTransformer(**{**shape, **kwargs, **action_statistics(data), **key_value_overrides(args.model)})
        scheduler = make_scheduler(config)
        regressor = functools.partial(
            regress_from_conditions, model, scheduler, slots=args.slots, noisy_frames=not args.zero_frames
        )
        parameters = sum(p.numel() for p in model.parameters())
        per_step = args.batch or config.batch_size + config.condition_batch_size
        optimizer = torch.optim.AdamW(
            model.parameters(), lr=config.learning_rate, eps=config.adam_eps, weight_decay=args.weight_decay
        )
        schedule = BudgetedSchedule(config.steps, config.budget_s, config.warmup_steps, config.learning_rate, 0.1)
        train_rows = data.lengths[min(data.lengths)]
        generator = torch.Generator().manual_seed(config.seed)
        step = 0
        model.train()
        while step < schedule.total:
            step_began = time.perf_counter()
            schedule.set_learning_rate(optimizer, step)
            ends = data.ends(train_rows[torch.randint(len(train_rows), (per_step,), generator=generator)])
            if args.mirror:
                ends = mirrored(ends, torch.rand(per_step, generator=generator) < 0.5)
            loss = torch.nn.functional.mse_loss(regressor(ends, generator), model.standardize_actions(ends["actions"]))
            take_step(optimizer, loss, step, "regression", model.parameters(), config.grad_clip)
            schedule.record(step, time.perf_counter() - step_began)
            step += 1
            if step % args.eval_every == 0 and step < schedule.total:
                model.eval()
                report(step, regressor, model.unstandardize_actions)
                model.train()
        model.eval()
        report(step, regressor, model.unstandardize_actions)
    summary = {
        "label": label,
        "method": args.method,
        "set": args.set,
        "model": args.model,
        "slots": args.slots,
        "zero_frames": args.zero_frames,
        "mirror": args.mirror,
        "weight_decay": args.weight_decay,
        "batch": args.batch,
        "parameters": parameters,
        "mean_path_ate": val_mean_path,
        "train_mean_path_ate": train_mean_path,
        "history": history,
    }
    append_json_line(args.json, summary)
    return summary


if __name__ == "__main__":
    main()
