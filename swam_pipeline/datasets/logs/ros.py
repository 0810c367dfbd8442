"""ROS 1 bags and ROS 2 bags (SQLite or MCAP storage), read with the rosbags package."""

from __future__ import annotations

import pathlib

import cv2
import numpy as np

from swam_pipeline.datasets.logs.sampling import RateSampler, SampledLog, prepare_frame, quaternion_yaw
from swam_pipeline.datasets.spool import Spool
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.messages import MAX_IMAGE_PIXELS, MIN_IMAGE_SIDE, decode_image

IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped", "geometry_msgs/msg/PoseStamped")
# Raw image encodings and the OpenCV conversion of each to RGB.
RAW_ENCODINGS = {
    "rgb8": None,
    "bgr8": cv2.COLOR_BGR2RGB,
    "rgba8": cv2.COLOR_RGBA2RGB,
    "bgra8": cv2.COLOR_BGRA2RGB,
    "mono8": cv2.COLOR_GRAY2RGB,
    "8UC1": cv2.COLOR_GRAY2RGB,
    "8UC3": cv2.COLOR_BGR2RGB,
}
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8UC1": 1, "8UC3": 3}


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingResourceError(
            "reading ROS bags needs the rosbags package: pip install 'swam-pipeline[logs]'"
        ) from None
    return AnyReader, get_typestore(Stores.ROS2_HUMBLE)


def image_to_rgb(message, msgtype: str) -> np.ndarray | None:
    """RGB uint8 [H, W, 3] of a sensor_msgs image, None when its bytes do not decode."""
    if msgtype.endswith("CompressedImage"):
        return decode_image(bytes(message.data))
    channels = _CHANNELS[message.encoding]
    if message.width * message.height > MAX_IMAGE_PIXELS or min(message.width, message.height) < MIN_IMAGE_SIDE:
        return None
    data = np.frombuffer(bytes(message.data), np.uint8)
    if message.step < message.width * channels or len(data) < message.step * message.height:
        return None
    pixels = data[: message.step * message.height].reshape(message.height, message.step)[:, : message.width * channels]
    pixels = pixels.reshape(message.height, message.width, channels)
    conversion = RAW_ENCODINGS[message.encoding]
    return np.ascontiguousarray(pixels) if conversion is None else cv2.cvtColor(pixels, conversion)


def planar_pose(message, msgtype: str) -> tuple[float, float, float]:
    pose = message.pose if msgtype.endswith("PoseStamped") else message.pose.pose
    q = pose.orientation
    return float(pose.position.x), float(pose.position.y), quaternion_yaw(q.x, q.y, q.z, q.w)


def _pick_topic(path, connections, wanted: tuple[str, ...], types: tuple[str, ...], what: str, flag: str):
    available = {c.topic: c.msgtype for c in connections}
    for topic in wanted:
        if topic in available:
            if available[topic] not in types:
                raise InputError(
                    path, f"{what} topic {topic} has type {available[topic]}; expected one of {', '.join(types)}"
                )
            return [c for c in connections if c.topic == topic]
    listing = ", ".join(f"{t} ({m})" for t, m in sorted(available.items())) or "none"
    raise InputError(
        path, f"no {what} topic: looked for {', '.join(wanted)} ({flag} chooses another); the bag has: {listing}"
    )


def read_ros_log(
    path: pathlib.Path,
    image_topics: tuple[str, ...],
    pose_topics: tuple[str, ...],
    yaw_offset: float,
    rate_hz: float,
    max_skew_s: float,
    image_size: tuple[int, int],
    spool: Spool | None = None,
) -> SampledLog:
    """The log's (image, pose) pairs sampled at `rate_hz` on the bag's receive times, frames prepared (into `spool`,
    on disk)."""
    any_reader, typestore = _rosbags()
    from rosbags.highlevel import AnyReaderError

    try:
        reader = any_reader([path], default_typestore=typestore)
        reader.open()
    except (AnyReaderError, OSError, ValueError, KeyError) as error:
        raise InputError(path, f"cannot read the bag ({error})") from None
    try:
        if not reader.connections or reader.message_count == 0:
            raise InputError(path, "empty bag: it holds no messages")
        image_connections = _pick_topic(path, reader.connections, image_topics, IMAGE_TYPES, "image", "--image-topic")
        pose_connections = _pick_topic(path, reader.connections, pose_topics, POSE_TYPES, "odometry", "--odom-topic")
        image_type, pose_type = image_connections[0].msgtype, pose_connections[0].msgtype
        image_ids = {id(c) for c in image_connections}
        period_ns = int(round(1e9 / rate_hz))
        sampler = RateSampler(period_ns, int(max_skew_s * 1e9), reader.start_time)
        log = SampledLog(spool)
        try:
            for connection, time_ns, raw in reader.messages(connections=image_connections + pose_connections):
                pair = sampler.offer(time_ns, id(connection) in image_ids, raw)
                if pair is None:
                    continue
                _, image_raw, pose_raw = pair
                image = reader.deserialize(image_raw, image_type)
                if image_type.endswith("/Image") and image.encoding not in RAW_ENCODINGS:
                    raise InputError(
                        path,
                        f"image topic {image_connections[0].topic} has encoding {image.encoding}; expected one of "
                        f"{', '.join(RAW_ENCODINGS)}",
                    )
                rgb = image_to_rgb(image, image_type)
                x, y, yaw = planar_pose(reader.deserialize(pose_raw, pose_type), pose_type)
                log.append(time_ns, None if rgb is None else prepare_frame(rgb, image_size), x, y, yaw + yaw_offset)
        except InputError:
            raise
        except Exception as error:  # rosbags raises many types for damaged data; the bag's name must reach the user
            raise InputError(
                path, f"cannot read the bag past {len(log)} samples ({type(error).__name__}: {error})"
            ) from None
        if not len(log):
            raise InputError(
                path,
                f"no image on {image_connections[0].topic} is within {max_skew_s} s of a pose on "
                f"{pose_connections[0].topic}: the streams are not synchronised",
            )
        log.unsynchronised = sampler.unsynchronised
        return log
    finally:
        reader.close()
