"""Per-query scores: each plan against the true path of its query (the NWM protocol), and the oracles' beside them.

A query is a decoded run's segment of one split whose goal is `horizon` steps ahead of its start
(swam_pipeline.datasets.splits.selects). Its truth is the path the robot drove, in waypoint units
of its episode's spacing, read from the decoded poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swam_pipeline import channels
from swam_pipeline.baselines.oracle import oracle_plans
from swam_pipeline.datasets.actions import HORIZON, segment_waypoints
from swam_pipeline.datasets.splits import selects
from swam_pipeline.errors import InputError
from swam_pipeline.evaluation.scores import QueryScore, aggregate
from swam_pipeline.frames import mean_training_path, segment_poses, true_path
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.metrics import SUCCESS_THRESHOLDS

# The keys of each method kept in a longer horizon's summary.
HORIZON_KEYS = (
    "ate",
    "ate_std",
    "rpe",
    *(f"success@{tau}" for tau in SUCCESS_THRESHOLDS),
    "time_s",
    "queries",
    "seeds",
    "headroom_share",
)


@dataclass
class QueryTruth:
    """A query's true path (waypoint units), its start frame's log time and the heading change at its goal."""

    waypoints: np.ndarray
    time_ns: int
    heading_change: float
    reverse: np.ndarray  # the path from the goal back to the start (the diagnostics' swapped query)


def query_truth(decoded: ChannelReader, split: str = "test", horizon: int = HORIZON) -> dict[str, QueryTruth]:
    """Query id -> its truth, for the queries of `split` with the goal `horizon` steps ahead."""
    episodes = {episode.name: episode for episode in decoded.episodes()}
    truth = {}
    for record in decoded.messages([channels.SEGMENT.topic]):
        query = record.message
        if selects(query, split, horizon):
            episode = episodes[query.episode]
            spacing = episode.metric_waypoint_spacing
            position, yaw, waypoints = true_path(segment_poses(decoded, episode, query), spacing)
            truth[query.id] = QueryTruth(
                waypoints,
                record.log_time_ns,
                float(np.angle(np.exp(1j * (yaw[-1] - yaw[0])))),
                segment_waypoints(position[::-1], yaw[::-1], 0, len(position) - 1, spacing),
            )
    return truth


def truth_waypoints(truth: dict[str, QueryTruth]) -> dict[str, np.ndarray]:
    return {query_id: t.waypoints for query_id, t in truth.items()}


def plan_waypoints(plan) -> np.ndarray:
    return np.array([[w.x, w.y] for w in plan.waypoints_units])


def plan_scores(plans, true_waypoints: dict[str, np.ndarray], run: str = "0") -> list[QueryScore]:
    """Each swam.Plan's score against its query's true waypoints."""
    stray = sorted({p.id for p in plans} - set(true_waypoints))
    if stray:
        raise ValueError(f"plans for queries that are not queries of this split and horizon: {', '.join(stray[:3])}")
    return [
        QueryScore(
            p.id,
            p.method or "swam",
            int(p.seed),
            plan_waypoints(p),
            true_waypoints[p.id],
            float(p.planning_latency_s),
            run=run,
            time_breakdown={part.name: part.seconds for part in p.time_breakdown},
        )
        for p in plans
    ]


def oracle_scores(truth: dict[str, QueryTruth], ids: list[str], mean_path: np.ndarray) -> list[QueryScore]:
    """The oracles' scores on the queries `ids` (swam_pipeline.baselines.oracle: from the true goal pose)."""
    return [
        QueryScore(i, name, 0, path, truth[i].waypoints, 0.0)
        for i in ids
        for name, path in oracle_plans(truth[i].waypoints, truth[i].heading_change, mean_path).items()
    ]


def horizon_summary(decoded: ChannelReader, plans_by_horizon: dict[int, tuple[object, list]]) -> dict:
    """scores.json's `horizons`: per plan horizon, the scores of its plans on the test queries with the goal that far
    ahead, beside the training episodes' mean path at that horizon and the oracles. `plans_by_horizon` maps each
    horizon to (where its plans come from, for errors; the plans)."""
    summary = {}
    for horizon, (source, plans) in plans_by_horizon.items():
        truth = query_truth(decoded, "test", horizon)
        try:
            scores = plan_scores(plans, truth_waypoints(truth))
        except ValueError as error:
            raise InputError(source, f"{error} (horizon {horizon})") from None
        floor = mean_training_path(decoded, horizon)
        if floor is not None:
            ids = sorted({p.id for p in plans})
            scores += [QueryScore(i, "mean_path", 0, floor, truth[i].waypoints, 0.0) for i in ids]
            scores += oracle_scores(truth, ids, floor)
        summary[str(horizon)] = {name: {k: m.get(k) for k in HORIZON_KEYS} for name, m in aggregate(scores).items()}
    return summary


@dataclass
class PlanSet:
    """Plans of one training run read from one place (a file's name, for errors)."""

    source: object
    plans: list
    run: str = "0"


def score_plans(
    decoded: ChannelReader,
    plan_sets: list[PlanSet],
    split: str = "test",
    truth: dict[str, QueryTruth] | None = None,
) -> list[QueryScore]:
    """Every plan's score on the `split` queries of a decoded run, in the order given, followed by the oracles' on
    the queries planned (beside the mean path: a plan set's own mean_path plans, else the training episodes' mean)."""
    truth = query_truth(decoded, split) if truth is None else truth
    waypoints, scores = truth_waypoints(truth), []
    for plan_set in plan_sets:
        try:
            scores += plan_scores(plan_set.plans, waypoints, plan_set.run)
        except ValueError as error:
            raise InputError(plan_set.source, f"{error} ({split} queries of the decoded run)") from None
    mean_path = next((s.pred_xy for s in scores if s.method == "mean_path"), None)
    if mean_path is None:
        mean_path = mean_training_path(decoded, HORIZON)
    if mean_path is not None:
        scores += oracle_scores(truth, sorted({s.id for s in scores}), mean_path)
    return scores


def attach_frame_metrics(scores: list[QueryScore], image: dict) -> None:
    """Frame metrics by (method, query id, seed), joined to training run 0's scores (the frames scored are its)."""
    for score in scores:
        if score.run == "0":
            score.image = image.get((score.method, score.id, score.seed), {})
