"""Evaluation: plans scored against the true paths of a split's queries (the NWM protocol), and the report.

    from swam_pipeline.evaluation import PlanSet, score_plans, scores_document
    scores = score_plans(ChannelReader("runs/synthetic_mix/01_decoded.mcap"), [PlanSet("mine", plans)])
    document = scores_document(scores, {"dataset": "synthetic"})  # scores.json's contract

Modules: queries (per-query scores, the oracles), scores (aggregation over queries, seeds and
training runs, paired intervals: scores.json), frame_metrics (PSNR, SSIM, LPIPS of predicted
frames), diagnostics (how the actions follow the conditions), memo (costly parts kept with the
digest of their inputs), recording (a live session's plans), report (report.md), figures (its
PNGs), cached (planning a split's cached queries in process, for the choices made on val).
"""

from swam_pipeline.evaluation.cached import (
    CHOICE_QUERIES,
    choose_action_source,
    mean_ate,
    query_ates,
    plan_cached,
    plan_cached_sources,
    planning_rows,
    true_waypoints,
)
from swam_pipeline.evaluation.queries import PlanSet, QueryTruth, query_truth, score_plans
from swam_pipeline.evaluation.recording import score_recording
from swam_pipeline.evaluation.scores import QueryScore, aggregate, scores_document

__all__ = [
    "CHOICE_QUERIES",
    "PlanSet",
    "QueryScore",
    "QueryTruth",
    "aggregate",
    "choose_action_source",
    "mean_ate",
    "query_ates",
    "plan_cached",
    "plan_cached_sources",
    "planning_rows",
    "query_truth",
    "score_plans",
    "score_recording",
    "scores_document",
    "true_waypoints",
]
