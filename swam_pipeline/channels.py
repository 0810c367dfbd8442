"""The one registry of MCAP channels: topic -> message type.

Every stage writes and reads through these definitions, so a topic name or its type is stated
once. Foxglove's well-known schemas are used wherever Foxglove can show the data; the project's
own messages (swam.*) carry the rest.
"""

from __future__ import annotations

from dataclasses import dataclass

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import Message

from swam_pipeline.proto.swam.denoised_pb2 import DenoisedSample
from swam_pipeline.proto.swam.episode_pb2 import Episode, Segment
from swam_pipeline.proto.swam.latents_pb2 import LatentFrame, LatentSegment
from swam_pipeline.proto.swam.metrics_pb2 import QueryMetrics
from swam_pipeline.proto.swam.navigation_pb2 import NavigationOutcome
from swam_pipeline.proto.swam.plan_pb2 import Plan
from swam_pipeline.proto.swam.training_pb2 import TrainingStep

# Coordinate frames (x forward, y left, z up for the robot; the camera frame follows the optical
# convention z forward, x right, y down, which Foxglove's image and 3D panels expect).
WORLD_FRAME = "world"
BASE_FRAME = "base_link"
CAMERA_FRAME = "camera"


@dataclass(frozen=True)
class Channel:
    topic: str
    message_type: type[Message]
    description: str

    @property
    def schema_name(self) -> str:
        return self.message_type.DESCRIPTOR.full_name


REGISTRY: dict[str, Channel] = {}


def register(topic: str, message_type: type[Message], description: str) -> Channel:
    if topic in REGISTRY:
        raise ValueError(f"channel {topic} is registered twice")
    channel = Channel(topic, message_type, description)
    REGISTRY[topic] = channel
    return channel


def lookup(topic: str) -> Channel:
    try:
        return REGISTRY[topic]
    except KeyError:
        raise KeyError(f"unknown channel {topic!r}; registered: {', '.join(sorted(REGISTRY))}") from None


# Decoded dataset (stage 01).
EPISODE = register("/episode", Episode, "one per trajectory, at its first frame")
SEGMENT = register("/segments", Segment, "training segments and evaluation queries, at their start frame")
CAMERA_IMAGE = register("/camera/image", CompressedImage, "the RGB camera frame, JPEG bytes as recorded")
CAMERA_DEPTH = register(
    "/camera/depth", RawImage, "metric z-depth shipped with the dataset (32FC1, metres, +inf: no return)"
)
CAMERA_CALIBRATION = register(
    "/camera/calibration", CameraCalibration, "pinhole intrinsics, where the dataset states them"
)
ROBOT_POSE = register("/robot/pose", PoseInFrame, "the robot's pose in the world frame")
TF = register("/tf", FrameTransform, "world -> base_link per frame; base_link -> camera once per episode")

# Pseudo-depth (stage 02).
DEPTH_IMAGE = register(
    "/depth/image",
    RawImage,
    "normalised inverse depth the model sees (32FC1, [-1, 1], near = +1), one per camera frame",
)
DEPTH_PREVIEW = register("/depth/preview", CompressedImage, "colour-mapped preview of /depth/image (near: bright)")

# Latent cache (stage 03).
LATENT_FRAME = register(
    "/latents/frame", LatentFrame, "VAE latents of every frame (RGB and depth), each encoded as a one-frame clip"
)
LATENT_SEGMENT = register(
    "/latents/segment",
    LatentSegment,
    "training segments and queries: normalised actions, goal position, clip latents (4x temporal VAE)",
)

# Training log (beside the checkpoint).
TRAINING_STEP = register(
    "/train/step", TrainingStep, "loss terms, learning rate and throughput of every training step"
)
TRAINING_PREVIEW = register(
    "/train/preview", CompressedImage, "decoded RGB predictions (x0 estimates) beside the true frames, now and then"
)

# Joint denoising (stage 04) and VGAR refinement (stage 05).
DENOISED = register(
    "/denoised",
    DenoisedSample,
    "per query: denoised latents, actions and final-layer tokens X_v, X_a, with sampler and seed",
)
PLAN = register(
    "/plan", Plan, "per query: the planned actions and trajectory in the start frame (metres and waypoint units)"
)
PLAN_POSES = register("/plan/poses", PosesInFrame, "the planned trajectory as poses in the start frame")
PLAN_TRUE_POSES = register("/plan/true_poses", PosesInFrame, "the true trajectory of the query, in the start frame")
PLAN_SCENE = register(
    "/plan/scene", SceneUpdate, "planned (blue) and true (green) trajectories as lines, for the 3D panel"
)
PLAN_TF = register("/plan/tf", FrameTransform, "world -> start frame of each query, so the 3D panel places the plan")
PLAN_RGB = register(
    "/plan/rgb", CompressedImage, "decoded predicted RGB frames, each at the stamp of the frame it predicts"
)
PLAN_DEPTH = register(
    "/plan/depth", RawImage, "decoded predicted normalised inverse depth (32FC1), at the predicted frames' stamps"
)
PLAN_DEPTH_PREVIEW = register("/plan/depth_preview", CompressedImage, "colour-mapped preview of /plan/depth")

# The world-model baselines (05_baselines.mcap): the frames their world model predicts for the path they chose.
WORLD_MODEL_ROLLOUT = register(
    "/baselines/rollout",
    DenoisedSample,
    "per query and seed: the world model's predicted latents for the path nwm_nomad_x16 and nwm_cem chose",
)

# Scoring (stage 06).
QUERY_METRICS = register(
    "/scores/query", QueryMetrics, "per query, method and seed: ATE, RPE, final distance, time and image metrics"
)

# Live planning (swam live / swam replay): the goal the planner is steered to.
GOAL_IMAGE = register("/goal/image", CompressedImage, "live: the goal observation, RGB")
GOAL_DEPTH = register(
    "/goal/depth",
    RawImage,
    "live: metric depth of the goal observation (32FC1, metres), for depth models without an estimator",
)

# Closed-loop navigation (swam navigate, 07_navigate.mcap): each method's episodes one after another on the
# timeline, with the robot's frames on /camera/image and its poses on /robot/pose.
NAVIGATION_OUTCOME = register(
    "/navigate/outcome", NavigationOutcome, "per method and episode, at its last step: success, SPL, collisions"
)
NAVIGATION_GOAL = register("/navigate/goal", CompressedImage, "the goal image of each episode, at its first step")
NAVIGATION_PLAN = register("/navigate/plan", PosesInFrame, "each step's plan, in the world frame (m)")
NAVIGATION_SCENE = register(
    "/navigate/scene",
    SceneUpdate,
    "each episode's obstacles, route (green) and driven path (blue, at its last step), in the world frame",
)

# A channel's zenoh key: "swam" + its topic (/camera/image <-> swam/camera/image).
ZENOH_PREFIX = "swam"


def zenoh_key(channel: Channel) -> str:
    return ZENOH_PREFIX + channel.topic


def zenoh_encoding(channel: Channel) -> str:
    """The encoding a live message is published with: protobuf and the message's full name."""
    return f"application/protobuf;{channel.schema_name}"
