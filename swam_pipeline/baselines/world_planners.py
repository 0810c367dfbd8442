"""The world model's planners over a set of planning queries: NWM+NoMaD at 2 to 16 candidates and NWM's CEM, each
query's plan with its time in parts, and the chosen rollouts kept for the report's world-model frames."""

from __future__ import annotations

import json
import pathlib
from typing import Callable

import numpy as np
from tqdm import tqdm

from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.nomad import NoMaDPolicy
from swam_pipeline.baselines.nwm import (
    CANDIDATE_COUNTS,
    CEM_METHOD,
    CEM_SETTINGS,
    METHOD_PREFIX,
    PREVIOUS_CANDIDATE_TEMPERATURE,
    PREVIOUS_RULE_METHOD,
    CEMPlanner,
    NWMPlanner,
    ssim_distance,
)
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.sampling import query_seed

# The world-model planners whose chosen rollout is kept for Table 1.
ROLLOUT_METHODS = (f"{METHOD_PREFIX}16", CEM_METHOD)


def world_model_planners(
    world,
    queries: PlanningSet,
    world_model: pathlib.Path,
    nomad: NoMaDPolicy | None = None,
    prior: tuple[np.ndarray, np.ndarray] | None = None,
    candidate_temperature: Callable[[NWMPlanner], tuple[float, str]] | None = None,
    seeds: int = 3,
    cem_seeds: int = 1,
    sequential_timing: int = 10,
    lpips=None,
    log: Callable[[str], None] = print,
) -> tuple[dict, dict, dict]:
    """The world model's planners on `queries`: nwm_nomad_x2..x16 with `nomad`'s candidates (one set of 16 rollouts
    per query and seed serves all four; `candidate_temperature` sets their temperature from the planner and says how
    it was chosen) and nwm_cem with `prior` (each left out when its part is None). Returns {method: (seeds,
    plan(row, seed) -> (waypoints, time breakdown))}, the chosen rollouts' latents by (method, row, seed) (filled as
    they plan) and the metadata saying how they plan, for the report (its "batched_seconds", each method's mean time
    a query with the rollouts batched, fills as they plan). With `sequential_timing` > 0, the rollouts of
    that many queries are timed one after another, as the paper times them, and each plan is charged at that rate;
    ranking by LPIPS with its model `lpips`, else by 1 - SSIM."""
    distance = (
        ssim_distance
        if lpips is None
        else (lambda frames, goal: lpips.rgb_distance(frames, np.repeat(goal[None], len(frames), axis=0)))
    )

    def world_frame(frame_row: int) -> np.ndarray:
        """One [H, W, 3] frame at the world model's size."""
        return fit_to_size(queries.frames[[frame_row]], world.image_size)[0]

    ranking = "LPIPS" if lpips is not None else "1 - SSIM (no LPIPS weights)"
    note = {
        "world_model": str(world_model.resolve()),
        "planner": f"rollouts by {world_model} ({world.sampler}, {world.num_steps} steps, {world.timestep_spacing} "
        f"spacing), ranked by {ranking} "
        "of the last predicted frame to the goal",
    }
    planners, rollouts, seeds = {}, {}, list(range(seeds))
    nwm = NWMPlanner(nomad, world, distance) if nomad is not None else None
    if nwm is not None:
        nwm.temperature, choice_note = candidate_temperature(nwm)
    cem = None
    if prior is not None:
        cem = CEMPlanner(world, *prior, distance)
        note["nwm_cem"] = (
            f"cross-entropy method over straight lines: {CEM_SETTINGS.samples} samples a round, top "
            f"{CEM_SETTINGS.top_k} refit, "
            f"{CEM_SETTINGS.iterations} rounds ({CEM_SETTINGS.samples * CEM_SETTINGS.iterations} rollouts a query; "
            f"NWM: 120 samples, top 5, "
            f"1 round), prior from the training paths (mean {np.round(prior[0], 3).tolist()}, std "
            f"{np.round(prior[1], 3).tolist()})"
        )
    if nwm is not None:
        note["nwm_nomad"] = f"candidates from nomad at temperature {nwm.temperature:g}{choice_note}"
    cache = {}

    def nwm_plan(planner: NWMPlanner, row: int, seed: int):
        """NWMPlanner.plan on query `row` with its own noise for `seed`."""
        return planner.plan(
            *queries.images(row),
            world_frame(queries.start_rows[row]),
            world_frame(queries.goal_rows[row]),
            query_seed(seed, queries.ids[row]),
        )

    def nwm_result(row, seed):
        """One set of 16 rollouts per query and seed serves x2..x16 (planned one method after another: kept for
        all)."""
        if (row, seed) not in cache:
            cache[row, seed] = nwm_plan(nwm, row, seed)
        return cache[row, seed]

    per_rollout = None
    if sequential_timing > 0:
        # The paper's timing: its x2..x16 times grow in proportion to N, so its rollouts run one after another.
        one_by_one = (
            NWMPlanner(nomad, world, distance, rollout_batch=1, temperature=nwm.temperature)
            if nwm is not None
            else CEMPlanner(world, *prior, distance, rollout_batch=1)
        )
        timed = []
        for row in tqdm(
            range(min(sequential_timing, len(queries))),
            desc="world-model rollouts one after another",
            unit="query",
            leave=False,
        ):
            if nwm is not None:
                timed.append(
                    one_by_one.plan(
                        *queries.images(row),
                        world_frame(queries.start_rows[row]),
                        world_frame(queries.goal_rows[row]),
                        0,
                    ).seconds_per_rollout
                )
            else:
                result = one_by_one.plan(world_frame(queries.start_rows[row]), world_frame(queries.goal_rows[row]), 0)
                timed.append(result.time_breakdown["rollouts"] / result.rollouts)
        per_rollout = float(np.mean(timed))
        note |= {"sequential_seconds_per_rollout": f"{per_rollout:.9f}", "sequential_queries": str(len(timed))}
        log(f"world model: a rollout takes {per_rollout:.3f} s one after another ({len(timed)} queries)")
    note["timing"] = (
        "rollouts one after another, as the paper times them"
        if per_rollout is not None
        else "rollouts batched, each charged its share (--sequential-timing 0)"
    )

    batched: dict[str, tuple[float, int]] = {}  # method -> (seconds, plans) with the rollouts batched

    def charged(method: str, breakdown: dict, count: int) -> dict:
        """A plan's time in parts as charged: its `count` rollouts at the sequential rate where one was timed. Keeps
        its batched time beside it (note["batched_seconds"])."""
        seconds, plans = batched.get(method, (0.0, 0))
        batched[method] = seconds + sum(breakdown.values()), plans + 1
        note["batched_seconds"] = json.dumps({m: round(t / n, 4) for m, (t, n) in batched.items()})
        return breakdown | ({"rollouts": count * per_rollout} if per_rollout is not None else {})

    if nwm is not None:

        def plan_nwm(row, seed, n):
            result = nwm_result(row, seed)
            breakdown = charged(f"{METHOD_PREFIX}{n}", result.time_breakdown[n], n)
            if f"{METHOD_PREFIX}{n}" in ROLLOUT_METHODS:
                rollouts[f"{METHOD_PREFIX}{n}", row, seed] = result.latents[n]
            return result.waypoints[n], breakdown

        planners |= {
            f"{METHOD_PREFIX}{n}": (seeds, lambda row, seed, n=n: plan_nwm(row, seed, n)) for n in CANDIDATE_COUNTS
        }
        if nwm.temperature != PREVIOUS_CANDIDATE_TEMPERATURE:
            previous = NWMPlanner(nomad, world, distance, counts=(16,), temperature=PREVIOUS_CANDIDATE_TEMPERATURE)

            def plan_previous_rule(row, seed):
                result = nwm_plan(previous, row, seed)
                return result.waypoints[16], charged(PREVIOUS_RULE_METHOD, result.time_breakdown[16], 16)

            planners[PREVIOUS_RULE_METHOD] = ([0], plan_previous_rule)
            note["nwm_nomad_previous_rule"] = (
                f"{PREVIOUS_RULE_METHOD}: x16 with candidates at temperature {PREVIOUS_CANDIDATE_TEMPERATURE:.1f}, "
                "the rule before the candidate temperature was chosen on val; one sampling seed"
            )
    if cem is not None:

        def plan_cem(row, seed):
            result = cem.plan(
                world_frame(queries.start_rows[row]),
                world_frame(queries.goal_rows[row]),
                query_seed(seed, queries.ids[row]),
            )
            rollouts[CEM_METHOD, row, seed] = result.latents
            return result.waypoints, charged(CEM_METHOD, result.time_breakdown, result.rollouts)

        planners[CEM_METHOD] = (list(range(cem_seeds)), plan_cem)
    log(f"world-model planners: {note['planner']}")
    return planners, rollouts, note
