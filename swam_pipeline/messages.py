"""Building Foxglove well-known messages from arrays, and reading arrays back out of them."""

from __future__ import annotations

import math
import zlib

import cv2
import numpy as np
import simplejpeg
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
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


# Images the pipeline accepts, checked from the header before anything is decoded (a 2 KB payload may claim
# 60000x60000): JPEG and PNG, each side at least MIN_IMAGE_SIDE and at most MAX_IMAGE_PIXELS pixels in all.
MIN_IMAGE_SIDE = 8
MAX_IMAGE_PIXELS = 4096 * 4096


class ImageError(ValueError):
    """Bytes that are not a whole, acceptable image; the text says why."""


def image_format(data: bytes) -> str | None:
    """ "jpeg" or "png" from the magic bytes, None for anything else."""
    if data[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    return None


def image_dimensions(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's (libjpeg-turbo's header reader) or PNG's (IHDR) header; None when it cannot be
    read."""
    fmt = image_format(data)
    if fmt == "png":
        if len(data) < 33 or data[12:16] != b"IHDR" or zlib.crc32(data[12:29]) != int.from_bytes(data[29:33], "big"):
            return None
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if fmt == "jpeg":
        try:
            height, width, _, _ = simplejpeg.decode_jpeg_header(data)
        except ValueError:
            return None
        return width, height
    return None


def read_image(data: bytes) -> np.ndarray:
    """RGB uint8 [H, W, 3] of a JPEG or PNG, its size checked from the header first; ImageError says what is wrong.

    JPEGs are decoded strictly (libjpeg-turbo through simplejpeg): damage that the decoder notices (a truncated or
    garbled entropy-coded segment, extraneous bytes) is an error, not a silently wrong frame.
    """
    fmt = image_format(data)
    if fmt is None:
        raise ImageError(f"not a JPEG or PNG image ({len(data)} bytes)")
    if fmt == "jpeg" and b"\xff\xd9" not in data[-16:]:
        raise ImageError("truncated JPEG (no end-of-image marker)")
    size = image_dimensions(data)
    if size is None:
        raise ImageError(f"unreadable {fmt.upper()} header")
    width, height = size
    if width * height > MAX_IMAGE_PIXELS:
        raise ImageError(f"a {width}x{height} image, over the {MAX_IMAGE_PIXELS} pixel limit")
    if min(width, height) < MIN_IMAGE_SIDE:
        raise ImageError(f"a {width}x{height} image, under the {MIN_IMAGE_SIDE} pixel minimum side")
    try:
        if fmt == "jpeg":
            rgb = simplejpeg.decode_jpeg(data, colorspace="RGB", strict=True)
        else:
            bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
            rgb = None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    except (ValueError, cv2.error) as error:
        raise ImageError(f"corrupt {fmt.upper()} ({str(error).strip().splitlines()[0][:120]})") from None
    if rgb is None:
        raise ImageError(f"corrupt {fmt.upper()} (cannot be decoded)")
    if rgb.shape[:2] != (height, width):
        raise ImageError(
            f"corrupt {fmt.upper()} (the header says {width}x{height}, the data {rgb.shape[1]}x{rgb.shape[0]})"
        )
    return rgb


def compressed_image(time_ns: int, frame_id: str, data: bytes, fmt: str) -> CompressedImage:
    return CompressedImage(timestamp=to_timestamp(time_ns), frame_id=frame_id, data=data, format=fmt)


def encode_jpeg(rgb: np.ndarray, quality: int = 95) -> bytes:
    return encode_image(rgb, "jpeg", quality)


def encode_image(rgb: np.ndarray, fmt: str, quality: int = 95) -> bytes:
    """RGB uint8 [H, W, 3] as JPEG (at `quality`) or PNG (lossless) bytes."""
    extension, options = {"jpeg": (".jpg", [cv2.IMWRITE_JPEG_QUALITY, quality]), "png": (".png", [])}[fmt]
    ok, buffer = cv2.imencode(extension, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), options)
    if not ok:
        raise ValueError(f"{fmt} encoding failed")
    return buffer.tobytes()


def decode_image(data: bytes) -> np.ndarray | None:
    """RGB uint8 [H, W, 3], or None when the bytes are not an acceptable, whole image (read_image says why)."""
    try:
        return read_image(data)
    except ImageError:
        return None


def depth_image(time_ns: int, frame_id: str, depth: np.ndarray) -> RawImage:
    """A float32 metric depth map as RawImage 32FC1 (little-endian, rows packed)."""
    depth = np.ascontiguousarray(depth, dtype="<f4")
    height, width = depth.shape
    return RawImage(
        timestamp=to_timestamp(time_ns),
        frame_id=frame_id,
        width=width,
        height=height,
        encoding="32FC1",
        step=4 * width,
        data=depth.tobytes(),
    )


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


def frame_transform(
    time_ns: int, parent: str, child: str, translation: tuple[float, float, float], rotation: Quaternion
) -> FrameTransform:
    x, y, z = translation
    return FrameTransform(
        timestamp=to_timestamp(time_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=float(x), y=float(y), z=float(z)),
        rotation=rotation,
    )


def camera_calibration(
    time_ns: int, frame_id: str, width: int, height: int, fx: float, fy: float, cx: float, cy: float
) -> CameraCalibration:
    return CameraCalibration(
        timestamp=to_timestamp(time_ns),
        frame_id=frame_id,
        width=width,
        height=height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[fx, 0, cx, 0, fy, cy, 0, 0, 1],
        R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
        P=[fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0],
    )


def poses_in_frame(time_ns: int, frame_id: str, points: np.ndarray) -> PosesInFrame:
    """Planar points [N, 2] as poses heading along the path (the last keeps the previous heading)."""
    points = np.asarray(points, np.float64)
    steps = np.diff(np.concatenate([np.zeros((1, 2)), points]), axis=0)
    headings = np.arctan2(steps[:, 1], steps[:, 0])
    return PosesInFrame(
        timestamp=to_timestamp(time_ns),
        frame_id=frame_id,
        poses=[planar_pose(x, y, h) for (x, y), h in zip(points, headings)],
    )


def path_lines(
    time_ns: int,
    frame_id: str,
    entity_id: str,
    paths: list[tuple[np.ndarray, tuple[float, float, float, float]]],
    lifetime_s: float = 2.0,
) -> SceneUpdate:
    """A SceneUpdate with one line strip per (points [N, 2], rgba) path, starting from the frame's origin."""
    lines = []
    for points, (r, g, b, a) in paths:
        route = np.concatenate([np.zeros((1, 2)), np.asarray(points, np.float64)])
        lines.append(
            LinePrimitive(
                type=LinePrimitive.LINE_STRIP,
                pose=planar_pose(0, 0, 0),
                thickness=0.04,
                scale_invariant=False,
                points=[Point3(x=float(x), y=float(y), z=0.02) for x, y in route],
                color=Color(r=r, g=g, b=b, a=a),
            )
        )
    seconds = int(lifetime_s)
    entity = SceneEntity(
        timestamp=to_timestamp(time_ns),
        frame_id=frame_id,
        id=entity_id,
        lifetime=Duration(seconds=seconds, nanos=int((lifetime_s - seconds) * 1e9)),
        frame_locked=True,
        lines=lines,
    )
    return SceneUpdate(entities=[entity])


def world_scene(
    time_ns: int,
    frame_id: str,
    entity_id: str,
    circles: tuple[np.ndarray, np.ndarray],
    segments: tuple[np.ndarray, np.ndarray],
    lines: list[tuple[np.ndarray, tuple[float, float, float, float]]],
    height_m: float = 1.0,
) -> SceneUpdate:
    """A SceneUpdate of a world's obstacles in `frame_id`: cylinders (centres [C, 2], radii [C]), wall segments
    (ends [S, 2] and [S, 2]) as lines, and world-frame polylines (points [N, 2], rgba) such as a route and a path."""
    grey = Color(r=0.55, g=0.55, b=0.6, a=0.8)
    cylinders = [
        CylinderPrimitive(
            pose=planar_pose(float(x), float(y), 0.0, z=height_m / 2),
            size=Vector3(x=2 * float(r), y=2 * float(r), z=height_m),
            bottom_scale=1.0,
            top_scale=1.0,
            color=grey,
        )
        for (x, y), r in zip(*circles)
    ]
    walls = LinePrimitive(
        type=LinePrimitive.LINE_LIST,
        pose=planar_pose(0, 0, 0),
        thickness=0.05,
        scale_invariant=False,
        points=[Point3(x=float(x), y=float(y), z=0.05) for a, b in zip(*segments) for x, y in (a, b)],
        color=grey,
    )
    strips = [
        LinePrimitive(
            type=LinePrimitive.LINE_STRIP,
            pose=planar_pose(0, 0, 0),
            thickness=0.04,
            scale_invariant=False,
            points=[Point3(x=float(x), y=float(y), z=0.03) for x, y in np.asarray(points, np.float64)],
            color=Color(r=r, g=g, b=b, a=a),
        )
        for points, (r, g, b, a) in lines
    ]
    entity = SceneEntity(
        timestamp=to_timestamp(time_ns),
        frame_id=frame_id,
        id=entity_id,
        frame_locked=False,
        cylinders=cylinders,
        lines=([walls] if len(segments[0]) else []) + strips,
    )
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


# A plan's waypoints and predicted frames are 4 Hz steps after its source frame.
PLAN_STEP_PERIOD_NS = 250_000_000


def plan_message(
    time_ns: int,
    plan_id: str,
    source_stamp_ns: int,
    seed: int,
    actions: np.ndarray,
    waypoints_units: np.ndarray,
    waypoints_m: np.ndarray,
    spacing: float,
    latency_s: float,
    method: str = "swam",
    frames_dropped: int = 0,
    time_breakdown: dict[str, float] | None = None,
    goal_stamp_ns: int | None = None,
) -> Plan:
    """A swam.Plan: normalised actions, the waypoints in waypoint units and metres, the planning latency (and its
    parts)."""
    require_finite(
        f"plan {plan_id} (seed {seed})", actions=actions, waypoints=waypoints_units, metric_waypoints=waypoints_m
    )
    return Plan(
        timestamp=to_timestamp(time_ns),
        id=plan_id,
        source_stamp=to_timestamp(source_stamp_ns),
        method=method,
        seed=int(seed),
        actions=ActionSequence(
            timestamp=to_timestamp(time_ns),
            id=plan_id,
            units=ActionSequence.NORMALIZED,
            deltas=vectors(actions),
            metric_waypoint_spacing=spacing,
        ),
        waypoints_m=vectors(waypoints_m),
        waypoints_units=vectors(waypoints_units),
        planning_latency_s=latency_s,
        frames_dropped=frames_dropped,
        time_breakdown=time_parts(time_breakdown or {}),
        goal_stamp=None if goal_stamp_ns is None else to_timestamp(goal_stamp_ns),
    )
