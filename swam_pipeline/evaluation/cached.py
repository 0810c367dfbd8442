"""Planning a split's cached queries in process, for the benches that choose settings (on val) and draw curves.

The stages plan the test queries from their RGB images and time every part; these helpers plan
from the latent cache (the same conditions: the cache holds the same frames through the same VAE
and depth backend) and only score, which is what a choice needs.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Callable

import numpy as np
import torch

from swam_pipeline.atomic import atomic_write_text

from swam_pipeline.datasets.actions import deltas_to_waypoints, unnormalize_deltas
from swam_pipeline.metrics import mean_ate, query_ates  # noqa: F401  (re-exported for the benches)
from swam_pipeline.model.data import LatentSegments
from swam_pipeline.planner import ACTION_SOURCES, PLANNER_FILE, Planner, actions_to_plan_arrays
from swam_pipeline.sampling import query_seed

# Val queries each checkpoint's action source is chosen on (all of the default run's 100).
CHOICE_QUERIES = 100


def planning_rows(segments: LatentSegments, limit: int | None = None) -> list[int]:
    """Rows of the planning horizon's segments (9 frames), evenly spread when there are more than `limit`."""
    candidates = segments.lengths[min(segments.lengths)].numpy()
    if limit is None or limit >= len(candidates):
        return candidates.tolist()
    return candidates[np.unique(np.linspace(0, len(candidates) - 1, limit).round().astype(int))].tolist()


def true_waypoints(segments: LatentSegments, rows: list[int]) -> np.ndarray:
    """[R, 8, 2] true waypoints (waypoint units) of the segments at `rows`."""
    return np.stack([deltas_to_waypoints(unnormalize_deltas(segments.actions[r].double().numpy())) for r in rows])


def plan_cached(planner: Planner, segments: LatentSegments, rows: list[int], seed: int = 0) -> np.ndarray:
    """[R, 8, 2] waypoints the planner plans from the cached start and goal latents; each query its own noise."""
    return plan_cached_sources(planner, segments, rows, seed, (planner.action_source,))[planner.action_source]


def plan_cached_sources(
    planner: Planner,
    segments: LatentSegments,
    rows: list[int],
    seed: int = 0,
    sources: tuple[str, ...] = ACTION_SOURCES,
) -> dict[str, np.ndarray]:
    """{action source: [R, 8, 2] waypoints} from one denoising pass per query: VGAR's and the diffusion's own
    actions."""
    use_depth = planner.model.config.use_depth
    planned = {source: [] for source in sources}
    for row in rows:
        batch = segments.batch(torch.tensor([row]), planner.device)
        denoised = planner.denoise_latents(
            batch["start_rgb"],
            batch["goal_rgb"],
            batch["start_depth"] if use_depth else None,
            batch["goal_depth"] if use_depth else None,
            query_seed(seed, segments.ids[row]),
            final_tokens="vgar" in sources,
        )
        for source in sources:
            planned[source].append(
                actions_to_plan_arrays(
                    planner.refine(denoised.actions, denoised.action_tokens, denoised.visual_tokens, source), 1.0
                )[1]
            )
    return {source: np.stack(waypoints) for source, waypoints in planned.items()}


def val_ate_check(val: LatentSegments, vae, scheduler, queries: int, device: str = "cpu") -> Callable:
    """The study rule's val score of a SWAM model in training: the mean ATE of its plans (sampling seed 0) on `queries`
    val queries, evenly spread, with the better of its action sources (the one it plans with is chosen on val after
    training)."""
    rows = planning_rows(val, queries)
    truth = true_waypoints(val, rows)

    def score(model) -> float:
        planner = Planner(model, vae, scheduler, float(val.spacing[0]), device=str(device))
        sources = ACTION_SOURCES if model.config.use_vgar else ("diffusion",)
        return min(
            mean_ate(waypoints, truth) for waypoints in plan_cached_sources(planner, val, rows, 0, sources).values()
        )

    return score


def choose_action_source(planner: Planner, val: LatentSegments, limit: int = CHOICE_QUERIES, seed: int = 0) -> dict:
    """The action source whose plans have the lower ATE on the val queries of `val`, with both ATEs. VGAR is a head
    learned with the run, so whether its actions beat the diffusion's own depends on the run: each checkpoint's source
    is chosen on its own val (on one style the diffusion's won in each of three runs, on the mix of four VGAR's)."""
    rows = planning_rows(val, limit)
    truth = true_waypoints(val, rows)
    planned = plan_cached_sources(planner, val, rows, seed)
    ates = {source: mean_ate(waypoints, truth) for source, waypoints in planned.items()}
    return {"action_source": min(ates, key=ates.get), "val_ate": ates, "val_queries": len(rows)}


def record_action_source(
    checkpoint: pathlib.Path, load_val: Callable[[], LatentSegments | None], device: str = "cpu"
) -> dict | None:
    """Chooses on the val queries `load_val` gives which actions the checkpoint plans with, VGAR's or the diffusion's
    own, and records it in its planner.json ("sampling"; the stages that plan default to it). None, and nothing
    written, when the choice is already recorded or there are no val queries."""
    info_path = checkpoint / PLANNER_FILE
    info = json.loads(info_path.read_text())
    if "action_source" in (info.get("sampling") or {}):
        return None
    val = load_val()
    if val is None or not len(val):
        return None
    planner = Planner.from_pretrained(checkpoint, device=str(device))
    with torch.no_grad():
        choice = choose_action_source(planner, val)
    info["sampling"] = {**(info.get("sampling") or {}), "action_source": choice["action_source"]}
    info["action_source_choice"] = {"val_ate": choice["val_ate"], "val_queries": choice["val_queries"]}
    atomic_write_text(info_path, json.dumps(info, indent=2))
    return choice


def goals_replaced(segments: LatentSegments, rows: list[int]) -> LatentSegments:
    """The segments with the goal of each of `rows` replaced by the next row's (the last by the first's): the
    start-only control, whose plans a planner that reads the goal gets clearly worse."""
    frames = list(segments.frames)
    for i, row in enumerate(rows):
        replaced = segments.frames[row].clone()
        replaced[-1] = segments.frames[rows[(i + 1) % len(rows)]][-1]
        frames[row] = replaced
    return dataclasses.replace(segments, frames=frames)
