"""Rerun's view of a run's files: a blueprint for the channels a file holds, so that Rerun (`swam view FILE.mcap`, or
its web viewer) opens it with the camera image beside its depth under a colormap and a stated range, the predicted
frames beside each other, the plans drawn as points in 3D over the ground beside the true path, and every other
message in a table.

Rerun's MCAP loader turns Foxglove's schemas into its own archetypes (a RawImage into an Image, a PosesInFrame into
InstancePoses3D); the blueprint maps those components onto the archetype that draws them (a DepthImage for depth,
Points3D for the poses), which Rerun calls a visualizer override. Requires the `viewer` extra (rerun-sdk).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from swam_pipeline import channels

# Depth stored as metres (+inf: no return) and as the model's normalised inverse depth ([-1, 1], near = +1).
METRIC_DEPTH = {channels.CAMERA_DEPTH.topic, channels.GOAL_DEPTH.topic}
INVERSE_DEPTH = {channels.DEPTH_IMAGE.topic, channels.PLAN_DEPTH.topic}
INVERSE_DEPTH_RANGE = (-1.0, 1.0)
# Poses drawn as points in 3D: the plan (blue), the true path (green), the robot, the closed loop's plans.
POSE_COLOURS = {
    channels.PLAN_POSES.topic: (70, 130, 255),
    channels.PLAN_TRUE_POSES.topic: (60, 200, 90),
    channels.ROBOT_POSE.topic: (255, 170, 40),
    channels.NAVIGATION_PLAN.topic: (70, 130, 255),
}
# Images and poses as Foxglove's schemas carry them, and as ROS 2's (a session of `swam live --ros2` records both).
IMAGE_SCHEMAS = {
    "foxglove.CompressedImage",
    "foxglove.RawImage",
    "sensor_msgs/msg/CompressedImage",
    "sensor_msgs/msg/Image",
}
ROS2_POSES = {"geometry_msgs/msg/PoseStamped": (230, 80, 200)}
# Rerun's MCAP loader names the log time's timeline so (a timestamp, or a duration for stamps from zero).
TIMELINE = "message_log_time"
# Channels Rerun's loader cannot draw (foxglove.SceneUpdate) or that only place others (transforms, calibration).
NOT_IN_THE_TABLE = {"foxglove.SceneUpdate", "foxglove.FrameTransform", "foxglove.CameraCalibration"}
# Colour-mapped previews for Foxglove, left out where the depth they show is drawn under the colormap itself.
PREVIEW_OF = {
    channels.DEPTH_PREVIEW.topic: channels.DEPTH_IMAGE.topic,
    channels.PLAN_DEPTH_PREVIEW.topic: channels.PLAN_DEPTH.topic,
}


# Messages whose numbers are plotted (Rerun's loader keeps a protobuf message as one struct, which its plots do not
# read): each query's scores per method, each training step's losses; under /plots/<group>/<series>.
PLOTTED = {channels.QUERY_METRICS.topic: "scores", channels.TRAINING_STEP.topic: "training"}
PLOTTED_METRICS = ("ate",)
TRAINING_SERIES = ("loss", "loss_rgb", "loss_depth", "loss_actions", "loss_vgar", "loss_tsr", "loss_condition")


def plotted_series(topic: str, message) -> dict[str, float]:
    """{series: value} of a PLOTTED message: a query's ATE by method, a step's losses."""
    if topic == channels.QUERY_METRICS.topic:
        return {
            f"{metric.name}/{message.method}": metric.value
            for metric in message.metrics
            if metric.name in PLOTTED_METRICS and metric.available
        }
    return {name: getattr(message, name) for name in TRAINING_SERIES if getattr(message, name)}


@dataclasses.dataclass(frozen=True)
class Layout:
    """The panels a file's blueprint holds: 2D images (depth ones with their range), the 3D poses and the table."""

    images: tuple[str, ...]
    depth: dict[str, tuple[float, float]]
    poses: tuple[str, ...]
    table: tuple[str, ...]
    plots: tuple[str, ...] = ()

    @property
    def panels(self) -> list[str]:
        """Every panel's name, in the order the blueprint lays them out."""
        plots = [f"plots: {group}" for group in self.plots]
        return [*self.images, *(["3D"] if self.poses else []), *plots, *(["messages"] if self.table else [])]


def metric_depth_range(values: np.ndarray) -> tuple[float, float]:
    """0 to the 98th percentile of the finite depths (metres): the far tail and +inf (no return) would otherwise take
    the colormap, and near and far would look alike."""
    finite = values[np.isfinite(values) & (values > 0)]
    return (0.0, float(np.percentile(finite, 98)) if finite.size else 1.0)


def layout(topics: dict[str, str], depth_samples: dict[str, np.ndarray] | None = None) -> Layout:
    """The panels for a file's channels ({topic: schema name}); `depth_samples`: some of each metric depth channel's
    values, for its range."""
    depth_samples = depth_samples or {}
    drawn = {t for t, schema in topics.items() if schema in IMAGE_SCHEMAS and PREVIEW_OF.get(t) not in topics}
    images = tuple(sorted(drawn, key=lambda t: (t in METRIC_DEPTH | INVERSE_DEPTH, t)))  # each image above its depth
    depth = {}
    for topic in images:
        if topic in INVERSE_DEPTH:
            depth[topic] = INVERSE_DEPTH_RANGE
        elif topic in METRIC_DEPTH:
            depth[topic] = metric_depth_range(depth_samples.get(topic, np.array([])))
    poses = tuple(t for t in sorted(topics) if t in POSE_COLOURS or topics[t] in ROS2_POSES)
    table = tuple(
        t
        for t, schema in sorted(topics.items())
        if schema not in IMAGE_SCHEMAS | NOT_IN_THE_TABLE and t not in poses and t not in PREVIEW_OF
    )
    plots = tuple(PLOTTED[t] for t in sorted(topics) if t in PLOTTED)
    return Layout(images, depth, poses, table, plots)


def blueprint(plan: Layout):
    """The Rerun blueprint of `plan`: images in a grid on the left (depth under the Turbo colormap with its range), the
    3D poses (points, over the ground grid) and the table of other messages on the right."""
    import rerun as rr
    import rerun.blueprint as rrb
    from rerun.blueprint.encodings import ComponentSourceKind, VisualizerComponentMapping

    def mapped(archetype: str, pairs: dict[str, str]) -> list:
        return [
            VisualizerComponentMapping(
                f"{archetype}:{target}", ComponentSourceKind.SourceComponent, source_component=source
            )
            for target, source in pairs.items()
        ]

    views = []
    for topic in plan.images:
        overrides = {}
        if topic in plan.depth:
            depth = rr.DepthImage.from_fields(meter=1.0, colormap="Turbo", depth_range=plan.depth[topic])
            overrides[topic] = depth.visualizer(
                mappings=mapped("DepthImage", {"buffer": "Image:buffer", "format": "Image:format"})
            )
        views.append(rrb.Spatial2DView(name=_panel_name(topic, plan), origin=topic, overrides=overrides))
    right = []
    if plan.poses:
        overrides = {
            topic: rr.Points3D.from_fields(
                colors=[POSE_COLOURS.get(topic, ROS2_POSES["geometry_msgs/msg/PoseStamped"])], radii=[-4.0]
            ).visualizer(mappings=mapped("Points3D", {"positions": "InstancePoses3D:translations"}))
            for topic in plan.poses
        }
        # the robot's whole path so far, where it has one; a plan is its query's alone
        whole = rrb.VisibleTimeRange(
            TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
        )
        right.append(
            rrb.Spatial3DView(
                name="3D",
                origin="/",
                contents=list(plan.poses),
                overrides=overrides,
                time_ranges=[whole] if channels.ROBOT_POSE.topic in plan.poses else None,
            )
        )
    everything = rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    for group in plan.plots:  # over the whole file: every query, every step
        right.append(rrb.TimeSeriesView(name=f"plots: {group}", origin=f"/plots/{group}", time_ranges=[everything]))
    if plan.table:
        query = rrb.archetypes.DataframeQuery(timeline=TIMELINE)
        right.append(rrb.DataframeView(name="messages", origin="/", contents=list(plan.table), query=query))
    columns = []
    if views:
        columns.append(rrb.Grid(*views, grid_columns=2) if len(views) > 3 else rrb.Vertical(*views))
    if right:
        columns.append(rrb.Vertical(*right))
    return rrb.Blueprint(rrb.Horizontal(*columns), rrb.TimePanel(state="collapsed"), collapse_panels=True)


def _panel_name(topic: str, plan: Layout) -> str:
    if topic in plan.depth:
        low, high = plan.depth[topic]
        unit = "normalised inverse depth" if topic in INVERSE_DEPTH else "m"
        return f"{topic} ({low:g} to {high:.3g} {unit})"
    return topic
