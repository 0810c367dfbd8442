"""A live session's plans scored against the path the robot then drove (/robot/pose at the 8 next 4 Hz stamps)."""

from __future__ import annotations

import pathlib

from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.evaluation.queries import plan_scores
from swam_pipeline.evaluation.scores import machine_description, scores_document
from swam_pipeline.frames import true_path
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.messages import PLAN_STEP_PERIOD_NS


def score_recording(recording: pathlib.Path) -> dict:
    """scores.json's document for the plans of a `swam live` recording; run.unscored_plans counts the plans whose
    following path was not recorded (the end of the session)."""
    reader = ChannelReader(recording)
    poses = {from_timestamp(r.message.timestamp): r.message.pose for r in reader.messages([channels.ROBOT_POSE.topic])}
    plans = [r.message for r in reader.messages([channels.PLAN.topic])]
    if not plans or not poses:
        raise InputError(
            recording,
            f"scoring a recording needs /plan and /robot/pose messages ({len(plans)} plans, {len(poses)} poses)",
        )
    truth, scored = {}, []
    for plan in plans:
        source = from_timestamp(plan.source_stamp)
        stamps = [source + k * PLAN_STEP_PERIOD_NS for k in range(len(plan.waypoints_units) + 1)]
        if all(stamp in poses for stamp in stamps):
            truth[plan.id] = true_path([poses[stamp] for stamp in stamps], plan.actions.metric_waypoint_spacing)[2]
            scored.append(plan)
    if not scored:
        raise InputError(recording, f"none of the {len(plans)} plans has the 8 recorded poses after its frame")
    scores = plan_scores(scored, truth)
    stats = reader.metadata("swam.live") or {}
    info = {
        "dataset": f"live recording {recording.name}",
        "queries": len(scores),
        "unscored_plans": len(plans) - len(scored),
        "machine": machine_description(),
        "live": ", ".join(f"{k} {v}" for k, v in stats.items()),
        "lpips_note": "no frames are scored for a recording",
    }
    return scores_document(scores, info)
