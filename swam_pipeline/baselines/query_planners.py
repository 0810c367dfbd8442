"""Every baseline as a query planner over a planning set: plan(row, seed) -> (waypoints [8, 2], time breakdown), run
over each query and sampling seed, each result as the swam.Plan (and the world model's rollout) a run records."""

from __future__ import annotations

from typing import Callable, Iterator

import numpy as np
from tqdm import tqdm

from swam_pipeline import channels
from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.pretrained import timed
from swam_pipeline.datasets.actions import normalize_deltas, waypoints_to_deltas
from swam_pipeline.mcap_io import to_timestamp
from swam_pipeline.messages import plan_message
from swam_pipeline.proto.swam.denoised_pb2 import DenoisedSample
from swam_pipeline.sampling import query_seed
from swam_pipeline.tensors import to_tensor

# (sampling seeds, plan(row, seed) -> (waypoints, time breakdown))
QueryPlanner = tuple[list[int], Callable[[int, int], tuple[np.ndarray, dict]]]


def mean_path_planner(path: np.ndarray) -> QueryPlanner:
    return [0], lambda row, seed: (path, {})


def policy_planner(policy, queries: PlanningSet, seeds: int = 1, stochastic: bool = False) -> QueryPlanner:
    """A policy's plan of each query from its start and goal images; a stochastic one (NoMaD) draws each query's
    noise from query_seed(seed, query id), one sampling run per seed."""
    if stochastic:
        return list(range(seeds)), lambda row, seed: timed(
            lambda: policy.plan(*queries.images(row), seed=query_seed(seed, queries.ids[row]))[0]
        )
    return [0], lambda row, seed: timed(lambda: policy.plan(*queries.images(row))[0])


def released_planner(policy, queries: PlanningSet, seeds: int = 1) -> QueryPlanner:
    """A released model's plan of each query from its context frames and goal (official.planners.ReleasedPolicy);
    NoMaD's noise from query_seed(seed, query id), one sampling run per seed."""
    runs = list(range(seeds)) if policy.stochastic else [0]
    return runs, lambda row, seed: timed(lambda: policy.plan(queries, row, seed=query_seed(seed, queries.ids[row])))


def plan_queries(planners: dict[str, QueryPlanner], queries: PlanningSet) -> Iterator[tuple]:
    """(method, row, seed, waypoints, time breakdown) of every method on every query and seed, one method after
    another."""
    for method, (seeds, plan) in planners.items():
        pairs = [(row, seed) for row in range(len(queries)) for seed in seeds]
        for row, seed in tqdm(pairs, desc=f"baselines: plan ({method})", unit="sample", leave=False):
            yield (method, row, seed, *plan(row, seed))


def plan_record(queries: PlanningSet, row: int, seed: int, method: str, waypoints: np.ndarray, breakdown: dict):
    """(channel, swam.Plan, log time) of one planned query, at its start frame's time."""
    spacing, time_ns = float(queries.spacing[row]), int(queries.start_ns[row])
    message = plan_message(
        time_ns,
        queries.ids[row],
        time_ns,
        seed,
        normalize_deltas(waypoints_to_deltas(waypoints)),
        waypoints,
        waypoints * spacing,
        spacing,
        sum(breakdown.values()),
        method=method,
        time_breakdown=breakdown,
    )
    return channels.PLAN, message, time_ns


def rollout_record(queries: PlanningSet, row: int, seed: int, method: str, latents, world):
    """(channel, the world model's chosen rollout as a DenoisedSample, log time), which `swam score` decodes."""
    time_ns = int(queries.start_ns[row])
    sample = DenoisedSample(
        timestamp=to_timestamp(time_ns),
        segment=queries.segments[row],
        sampler=world.sampler,
        steps=world.num_steps,
        seed=seed,
        rgb=to_tensor(latents, "rgb"),
        metric_waypoint_spacing=float(queries.spacing[row]),
        method=method,
        frame_stamps=[to_timestamp(t) for t in queries.frame_stamps[row][1:]],
        timestep_spacing=world.timestep_spacing,
    )
    return channels.WORLD_MODEL_ROLLOUT, sample, time_ns
