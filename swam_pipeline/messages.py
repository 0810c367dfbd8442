"""Building Foxglove well-known messages from arrays, and reading arrays back out of them."""

from __future__ import annotations

import math

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.duration_pb2 import Duration

from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import to_timestamp
from swam_pipeline.proto.swam.action_pb2 import ActionSequence, Vector2
from swam_pipeline.proto.swam.plan_pb2 import Plan, TimePart

# base_link (x forward, y left, z up) -> optical frame (z forward, x right, y down).
OPTICAL_ROTATION = Quaternion(x=-0.5, y=0.5, z=-0.5, w=0.5)


def image_format(data: bytes) -> str | None:
    """"jpeg", "png" or "webp" from the magic bytes, None for anything else."""
    if data[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "webp"
    return None


def image_dimensions(data: bytes) -> tuple[int, int] | None:
    """(width, height) read from a JPEG's or PNG's header without decoding it; None when it cannot be read."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] != b"\xff\xd8":
        return None
    at = 2
    while at + 9 <= len(data):
        if data[at] != 0xFF:
            return None
        marker = data[at + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            at += 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # start of frame: precision, height, width
            return int.from_bytes(data[at + 7 : at + 9], "big"), int.from_bytes(data[at + 5 : at + 7], "big")
        at += 2 + int.from_bytes(data[at + 2 : at + 4], "big")
    return None


def compressed_image(time_ns: int, frame_id: str, data: bytes, fmt: str) -> CompressedImage:
    return CompressedImage(timestamp=to_timestamp(time_ns), frame_id=frame_id, data=data, format=fmt)


def encode_jpeg(rgb: np.ndarray, quality: int = 95) -> bytes:
    ok, buffer = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buffer.tobytes()


def decode_image(data: bytes) -> np.ndarray | None:
    """RGB uint8 [H, W, 3], or None when the bytes are not a decodable image."""
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def depth_image(time_ns: int, frame_id: str, depth: np.ndarray) -> RawImage:
    """A float32 metric depth map as RawImage 32FC1 (little-endian, rows packed)."""
    depth = np.ascontiguousarray(depth, dtype="<f4")
    height, width = depth.shape
    return RawImage(timestamp=to_timestamp(time_ns), frame_id=frame_id, width=width, height=height, encoding="32FC1", step=4 * width, data=depth.tobytes())


def depth_array(image: RawImage) -> np.ndarray:
    if image.encoding != "32FC1":
        raise ValueError(f"expected a 32FC1 depth image, got {image.encoding!r}")
    rows = np.frombuffer(image.data, dtype="<f4").reshape(image.height, image.step // 4)
    return rows[:, : image.width]


def yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def planar_pose(x: float, y: float, yaw: float, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=float(x), y=float(y), z=float(z)), orientation=yaw_quaternion(float(yaw)))


def planar_position_yaw(poses) -> tuple[np.ndarray, np.ndarray]:
    """Positions [N, 2] and yaws [N] of planar foxglove Poses (the inverse of planar_pose)."""
    position = np.array([[p.position.x, p.position.y] for p in poses], dtype=np.float64).reshape(-1, 2)
    yaw = np.array([2.0 * math.atan2(p.orientation.z, p.orientation.w) for p in poses], dtype=np.float64)
    return position, yaw


def pose_in_frame(time_ns: int, frame_id: str, x: float, y: float, yaw: float) -> PoseInFrame:
    return PoseInFrame(timestamp=to_timestamp(time_ns), frame_id=frame_id, pose=planar_pose(x, y, yaw))


def frame_transform(time_ns: int, parent: str, child: str, translation: tuple[float, float, float], rotation: Quaternion) -> FrameTransform:
    x, y, z = translation
    return FrameTransform(
        timestamp=to_timestamp(time_ns), parent_frame_id=parent, child_frame_id=child,
        translation=Vector3(x=float(x), y=float(y), z=float(z)), rotation=rotation,
    )


def camera_calibration(time_ns: int, frame_id: str, width: int, height: int, fx: float, fy: float, cx: float, cy: float) -> CameraCalibration:
    return CameraCalibration(
        timestamp=to_timestamp(time_ns), frame_id=frame_id, width=width, height=height, distortion_model="plumb_bob",
        D=[0.0] * 5, K=[fx, 0, cx, 0, fy, cy, 0, 0, 1], R=[1, 0, 0, 0, 1, 0, 0, 0, 1], P=[fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0],
    )


def poses_in_frame(time_ns: int, frame_id: str, points: np.ndarray) -> PosesInFrame:
    """Planar points [N, 2] as poses heading along the path (the last keeps the previous heading)."""
    points = np.asarray(points, np.float64)
    steps = np.diff(np.concatenate([np.zeros((1, 2)), points]), axis=0)
    headings = np.arctan2(steps[:, 1], steps[:, 0])
    return PosesInFrame(timestamp=to_timestamp(time_ns), frame_id=frame_id, poses=[planar_pose(x, y, h) for (x, y), h in zip(points, headings)])


def path_lines(time_ns: int, frame_id: str, entity_id: str, paths: list[tuple[np.ndarray, tuple[float, float, float, float]]], lifetime_s: float = 2.0) -> SceneUpdate:
    """A SceneUpdate with one line strip per (points [N, 2], rgba) path, starting from the frame's origin."""
    lines = []
    for points, (r, g, b, a) in paths:
        route = np.concatenate([np.zeros((1, 2)), np.asarray(points, np.float64)])
        lines.append(LinePrimitive(type=LinePrimitive.LINE_STRIP, pose=planar_pose(0, 0, 0), thickness=0.04, scale_invariant=False,
                                   points=[Point3(x=float(x), y=float(y), z=0.02) for x, y in route], color=Color(r=r, g=g, b=b, a=a)))
    seconds = int(lifetime_s)
    entity = SceneEntity(timestamp=to_timestamp(time_ns), frame_id=frame_id, id=entity_id, lifetime=Duration(seconds=seconds, nanos=int((lifetime_s - seconds) * 1e9)),
                         frame_locked=True, lines=lines)
    return SceneUpdate(entities=[entity])


def vectors(points: np.ndarray) -> list[Vector2]:
    return [Vector2(x=float(x), y=float(y)) for x, y in points]


def time_parts(seconds: dict[str, float]) -> list[TimePart]:
    """swam.TimePart records of a planning time's parts."""
    return [TimePart(name=name, seconds=float(value)) for name, value in seconds.items()]


def require_finite(where: str, **arrays) -> None:
    """Nothing non-finite is written: an InputError naming `where` and the array at the first NaN or inf."""
    for name, array in arrays.items():
        if array is not None and not np.isfinite(np.asarray(array, np.float64)).all():
            raise InputError(where, f"non-finite {name} (NaN or inf): not written")


def plan_message(time_ns: int, plan_id: str, source_stamp_ns: int, seed: int, actions: np.ndarray, waypoints_units: np.ndarray,
                 waypoints_m: np.ndarray, spacing: float, latency_s: float, method: str = "swam", frames_dropped: int = 0,
                 time_breakdown: dict[str, float] | None = None) -> Plan:
    """A swam.Plan: normalised actions, the waypoints in waypoint units and metres, the planning latency (and its parts)."""
    require_finite(f"plan {plan_id} (seed {seed})", actions=actions, waypoints=waypoints_units, metric_waypoints=waypoints_m)
    return Plan(
        timestamp=to_timestamp(time_ns), id=plan_id, source_stamp=to_timestamp(source_stamp_ns), method=method, seed=int(seed),
        actions=ActionSequence(timestamp=to_timestamp(time_ns), id=plan_id, units=ActionSequence.NORMALIZED, deltas=vectors(actions),
                               metric_waypoint_spacing=spacing),
        waypoints_m=vectors(waypoints_m), waypoints_units=vectors(waypoints_units), planning_latency_s=latency_s, frames_dropped=frames_dropped,
        time_breakdown=time_parts(time_breakdown or {}),
    )
