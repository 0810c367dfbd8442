"""Small raw robot logs written in the tests themselves: ROS 1 bags, ROS 2 bags (SQLite, MCAP) and RECON HDF5."""

from __future__ import annotations

import math
import pathlib

import cv2
import numpy as np
from rosbags.typesys import Stores, get_typestore

ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_HUMBLE)


def forward_then_back_path(duration_s: float, rate_hz: float, reverse=(2.5, 3.5)):
    """Times (s), x, y, yaw of a robot driving a gentle arc at 1 m/s, reversing during `reverse`."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    speed = np.where((t >= reverse[0]) & (t < reverse[1]), -1.0, 1.0) if reverse else np.ones_like(t)
    yaw = 0.1 * t
    x = np.cumsum(speed * np.cos(yaw)) / rate_hz
    y = np.cumsum(speed * np.sin(yaw)) / rate_hz
    return t, x, y, yaw


def frame(i: int, size=(96, 64)) -> np.ndarray:
    """A BGR test frame, wider than 4:3, whose content says which frame it is."""
    width, height = size
    image = np.zeros((height, width, 3), np.uint8)
    image[:, :, 0] = (i * 37) % 256
    image[:, :, 1] = np.linspace(0, 255, width, dtype=np.uint8)[None]
    image[:, :, 2] = np.linspace(0, 255, height, dtype=np.uint8)[:, None]
    return image


def _header(store, time_ns: int, frame_id: str):
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    stamp = Time(sec=time_ns // 10**9, nanosec=time_ns % 10**9)
    if store is ROS1:
        return Header(seq=0, stamp=stamp, frame_id=frame_id)
    return Header(stamp=stamp, frame_id=frame_id)


def image_message(store, time_ns: int, i: int, compressed: bool):
    bgr = frame(i)
    if compressed:
        ok, data = cv2.imencode(".jpg", bgr)
        assert ok
        return "sensor_msgs/msg/CompressedImage", store.types["sensor_msgs/msg/CompressedImage"](
            header=_header(store, time_ns, "camera"), format="jpeg", data=np.frombuffer(data.tobytes(), np.uint8)
        )
    height, width = bgr.shape[:2]
    return "sensor_msgs/msg/Image", store.types["sensor_msgs/msg/Image"](
        header=_header(store, time_ns, "camera"),
        height=height,
        width=width,
        encoding="bgr8",
        is_bigendian=0,
        step=width * 3,
        data=bgr.reshape(-1),
    )


def odometry_message(store, time_ns: int, x: float, y: float, yaw: float):
    t = store.types
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
    )
    twist = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )
    return "nav_msgs/msg/Odometry", t["nav_msgs/msg/Odometry"](
        header=_header(store, time_ns, "odom"),
        child_frame_id="base_link",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )


def robot_messages(
    store,
    image_topic: str,
    odom_topic: str,
    compressed: bool,
    duration_s=6.0,
    image_hz=10.0,
    odom_hz=20.0,
    reverse=(2.5, 3.5),
    odom_until_s=None,
    yaw_offset=0.0,
    start_ns=1_700_000_000 * 10**9,
):
    """(topic, time_ns, msgtype, message) in time order: images at image_hz, odometry at odom_hz."""
    messages = []
    for i, time_s in enumerate(np.arange(0.0, duration_s, 1.0 / image_hz)):
        time_ns = start_ns + int(round(time_s * 1e9))
        messages.append((image_topic, time_ns, *image_message(store, time_ns, i, compressed)))
    t, x, y, yaw = forward_then_back_path(duration_s, odom_hz, reverse)
    for time_s, xi, yi, yawi in zip(t, x, y, yaw):
        if odom_until_s is not None and time_s > odom_until_s:
            break
        time_ns = start_ns + int(round(time_s * 1e9)) + 1000
        messages.append(
            (odom_topic, time_ns, *odometry_message(store, time_ns, float(xi), float(yi), float(yawi - yaw_offset)))
        )
    return sorted(messages, key=lambda m: m[1])


def _write_messages(writer, messages, store, serialize) -> None:
    connections = {}
    for topic, time_ns, msgtype, message in messages:
        if topic not in connections:
            connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
        writer.write(connections[topic], time_ns, serialize(message, msgtype))


def write_ros1_bag(path: pathlib.Path, messages) -> pathlib.Path:
    from rosbags.rosbag1 import Writer

    with Writer(path) as writer:
        _write_messages(writer, messages, ROS1, ROS1.serialize_ros1)
    return path


def write_ros2_bag(path: pathlib.Path, messages, storage: str = "mcap") -> pathlib.Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        _write_messages(writer, messages, ROS2, ROS2.serialize_cdr)
    return path


def write_recon_hdf5(path: pathlib.Path, length: int = 12, corrupt_rows=(), as_vlen=False) -> pathlib.Path:
    import h5py

    t, x, y, yaw = forward_then_back_path(length / 4.0, 4.0, reverse=None)
    jpegs = []
    for i in range(length):
        ok, data = cv2.imencode(".jpg", frame(i))
        jpegs.append(b"\xff\xd8\xffnot a jpeg" if i in corrupt_rows else data.tobytes())
    with h5py.File(path, "w") as file:
        file["jackal/position"] = np.stack([x, y, np.zeros_like(x)], axis=1)
        file["jackal/yaw"] = yaw
        if as_vlen:
            images = file.create_dataset("images/rgb_left", (length,), dtype=h5py.vlen_dtype(np.uint8))
            for i, data in enumerate(jpegs):
                images[i] = np.frombuffer(data, np.uint8)
        else:
            file["images/rgb_left"] = np.array(jpegs, dtype=f"S{max(map(len, jpegs))}")
    return path
