"""A driven episode as records: its line of navigate.json (and sim.json), and its channels on the recording's timeline
(goal, poses, frames, plans, the scene and the outcome)."""

from __future__ import annotations

import numpy as np

from swam_pipeline import channels
from swam_pipeline.mcap_io import to_timestamp
from swam_pipeline.messages import compressed_image, encode_jpeg, pose_in_frame, poses_in_frame, world_scene
from swam_pipeline.navigation.loop import Outcome, to_world
from swam_pipeline.proto.swam.navigation_pb2 import NavigationOutcome

# Between two episodes on a recording's timeline.
EPISODE_GAP_NS = 1_000_000_000


def episode_record(method: str, outcome: Outcome) -> dict:
    """One episode's line of navigate.json (and sim.json)."""
    episode = outcome.episode
    return {
        "method": method,
        "episode": episode.id,
        "band": episode.band,
        "scene_seed": episode.scene_seed,
        "success": outcome.success,
        "collided": outcome.collided,
        "steps": outcome.steps,
        "spl": outcome.spl,
        "final_distance_m": outcome.final_distance_m,
        "driven_m": outcome.driven_m,
        "route_length_m": episode.route_length_m,
        "rejected_plans": outcome.rejected_plans,
    }


def navigation_document(
    split: str, spacing: float | list[float], settings: dict, results: dict, records: list[dict]
) -> dict:
    return {
        "format": 1,
        "split": split,
        "metric_waypoint_spacing": spacing,
        "config": settings,
        "oracle_note": "oracle knows the robot's pose and follows the route: a ceiling, not a method",
        "methods": results,
        "episodes": records,
    }


def _outcome_message(time_ns: int, method: str, split: str, outcome: Outcome) -> NavigationOutcome:
    episode = outcome.episode
    return NavigationOutcome(
        timestamp=to_timestamp(time_ns),
        method=method,
        episode=episode.id,
        split=split,
        band=episode.band,
        scene_seed=episode.scene_seed,
        success=outcome.success,
        collided=outcome.collided,
        steps=outcome.steps,
        spl=outcome.spl,
        final_distance_m=outcome.final_distance_m,
        driven_m=outcome.driven_m,
        route_length_m=episode.route_length_m,
        planning_s_per_step=float(np.mean(outcome.planning_seconds)) if outcome.planning_seconds else 0.0,
    )


def record_episode(
    writer, method: str, split: str, outcome: Outcome, scene, world, spacing: float, began_ns: int, frames: bool
) -> int:
    """Write one episode from `began_ns`; returns the time after its last step."""
    dt_ns = int(1e9 / world.rate_hz)
    episode = outcome.episode
    goal = compressed_image(began_ns, method, encode_jpeg(outcome.goal_rgb), "jpeg")
    writer.write(channels.NAVIGATION_GOAL, goal, began_ns)
    for step, pose in enumerate(outcome.path):
        time_ns = began_ns + step * dt_ns
        writer.write(channels.ROBOT_POSE, pose_in_frame(time_ns, channels.WORLD_FRAME, *pose), time_ns)
    if frames:  # the frames the robot saw, at the steps it saw them
        for step, frame in zip(outcome.frame_steps, outcome.frames):
            time_ns = began_ns + step * dt_ns
            writer.write(channels.CAMERA_IMAGE, compressed_image(time_ns, method, encode_jpeg(frame), "jpeg"), time_ns)
    for step, plan in zip(outcome.plan_steps, outcome.plans):  # each plan from the pose of the frame it was made from
        world_points = to_world(plan * spacing, outcome.path[min(step, len(outcome.path) - 1)])
        time_ns = began_ns + int(step) * dt_ns
        writer.write(channels.NAVIGATION_PLAN, poses_in_frame(time_ns, channels.WORLD_FRAME, world_points), time_ns)
    end_ns = began_ns + max(len(outcome.path) - 1, 0) * dt_ns
    lines = [(episode.route, (0.2, 0.8, 0.3, 1.0)), (outcome.path[:, :2], (0.2, 0.4, 1.0, 1.0))]
    update = world_scene(
        end_ns,
        channels.WORLD_FRAME,
        f"{method}/{episode.id}",
        (scene.circ_c, scene.circ_r),
        (scene.seg_a, scene.seg_b),
        lines,
    )
    writer.write(channels.NAVIGATION_SCENE, update, end_ns)
    writer.write(channels.NAVIGATION_OUTCOME, _outcome_message(end_ns, method, split, outcome), end_ns)
    return end_ns + EPISODE_GAP_NS
