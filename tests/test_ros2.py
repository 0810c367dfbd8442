"""`swam live --ros2`: a ROS 2 robot's side on loopback zenoh, CDR laid out as zenoh-bridge-ros2dds and rmw_zenoh lay
it out, the plans read back as a ROS 2 node reads them."""

import swam_pipeline  # noqa: F401

import signal
import time

import numpy as np
import pytest
import zenoh

pytest.importorskip("rosbags")

from conftest import Bridge, free_endpoint, micro_run, rerun_cli, rerun_entities, small_world  # noqa: E402
from swam_pipeline.live import zenoh_config  # noqa: E402
from swam_pipeline.mcap_io import ChannelReader, from_timestamp  # noqa: E402
from swam_pipeline.messages import read_image  # noqa: E402
from swam_pipeline.ros2 import (  # noqa: E402
    COMPRESSED_IMAGE,
    IMAGE,
    PATH,
    POSE_STAMPED,
    AttachmentWriter,
    Ros2Codec,
    Ros2Layout,
    dds_type,
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return micro_run(tmp_path_factory.mktemp("ros2"), small_world(test_trajectories=2, queries=3), "train")


@pytest.fixture(scope="module")
def codec():
    return Ros2Codec()


def test_keys_follow_each_bridges_layout(codec):
    assert Ros2Layout("bridge").key("/camera/image/compressed") == "camera/image/compressed"
    assert (
        Ros2Layout("bridge", namespace="/robot1").key("/camera/image/compressed") == "robot1/camera/image/compressed"
    )
    rmw = Ros2Layout("rmw_zenoh", domain=3)
    key = rmw.key("/swam/plan", PATH, codec.store)
    assert key.startswith("3/swam/plan/nav_msgs::msg::dds_::Path_/RIHS01_") and len(key.rsplit("_", 1)[1]) == 64
    assert rmw.key("/camera/image") == "3/camera/image/*/*"  # inputs: any type, any hash
    assert rmw.typename_of(f"3/camera/image/{dds_type(IMAGE)}/RIHS01_00") == IMAGE
    assert Ros2Layout("bridge").typename_of("camera/image") is None


def _raw_image(codec, rgb: np.ndarray, encoding: str, stamp_ns: int, frame_id: str, pad: int = 0) -> bytes:
    height, width, _ = rgb.shape
    pixels = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "rgba8": np.dstack([rgb, np.full((height, width), 255, np.uint8)])}[
        encoding
    ]
    rows = pixels.reshape(height, -1)
    rows = np.hstack([rows, np.zeros((height, pad), np.uint8)])
    message = codec.types[IMAGE](
        header=codec.header(stamp_ns, frame_id),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=rows.shape[1],
        data=np.ascontiguousarray(rows).reshape(-1),
    )
    return bytes(codec.store.serialize_cdr(message, IMAGE))


def _compressed_image(codec, data: bytes, stamp_ns: int, frame_id: str) -> bytes:
    message = codec.types[COMPRESSED_IMAGE](
        header=codec.header(stamp_ns, frame_id),
        format="rgb8; jpeg compressed bgr8",
        data=np.frombuffer(data, np.uint8),
    )
    return bytes(codec.store.serialize_cdr(message, COMPRESSED_IMAGE))


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8"])
def test_raw_images_become_rgb_whatever_their_channel_order_and_row_padding(codec, encoding):
    rgb = np.random.default_rng(0).integers(0, 255, (6, 5, 3), dtype=np.uint8)
    message, typename = codec.decode_image(_raw_image(codec, rgb, encoding, 7, "cam", pad=3), None)
    assert typename == IMAGE and codec.image_stamp(message) == 7
    np.testing.assert_array_equal(codec.raw_rgb(message), rgb)


def test_the_plan_is_a_path_a_ros_node_reads_back(codec):
    waypoints = np.array([[0.2 * (i + 1), 0.05 * i * i] for i in range(8)])
    path, first = codec.plan_messages(waypoints, 1_700_000_000_123_456_789, "camera_optical")
    stamp, frame_id, poses = codec.read_path(path)
    assert stamp == 1_700_000_000_123_456_789 and frame_id == "camera_optical"
    np.testing.assert_allclose(poses[:, :2], waypoints)
    steps = np.diff(np.vstack([[0, 0], waypoints]), axis=0)
    np.testing.assert_allclose(poses[:, 2], np.arctan2(steps[:, 1], steps[:, 0]))
    waypoint = codec.store.deserialize_cdr(first, POSE_STAMPED)
    assert waypoint.header.frame_id == "camera_optical" and waypoint.pose.position.x == pytest.approx(0.2)


def test_a_plan_that_stands_still_keeps_facing_where_it_turned(codec):
    waypoints = np.array([[0.2, 0.0], [0.2, 0.2], [0.2, 0.2], [0.2, 0.2]] + [[0.2, 0.2]] * 4)
    _, _, poses = codec.read_path(codec.plan_messages(waypoints, 1, "base_link")[0])
    np.testing.assert_allclose(poses[:, 2], [0.0] + [np.pi / 2] * 7)


def test_rmw_zenohs_attachment_reads_as_its_helpers_read_it():
    from zenoh.ext import Int64, UInt8, z_deserialize

    writer = AttachmentWriter()
    raw = [writer.next() for _ in range(2)]
    # rmw_zenoh's layout (attachment_helpers; ros-z writes the same): int64 sequence number and source timestamp,
    # little-endian, then the gid as a sequence of 16 bytes
    assert raw[0][:8] == (1).to_bytes(8, "little") and raw[1][:8] == (2).to_bytes(8, "little")
    assert raw[0][16] == 16 and raw[0][17:] == writer.gid and len(raw[0]) == 33
    layout = tuple[Int64, Int64, list[UInt8]]
    first, second = (z_deserialize(layout, zenoh.ZBytes(payload)) for payload in raw)
    assert (first[0], second[0]) == (1, 2) and bytes(first[2]) == writer.gid
    assert abs(first[1] - time.time_ns()) < 10e9


class Robot:
    """The robot's side: a zenoh session publishing camera and goal CDR on the bridge's keys, and listening for
    the plans as a ROS 2 node subscribed to them would receive them."""

    def __init__(self, endpoint, layout: Ros2Layout, codec: Ros2Codec):
        self.layout, self.codec = layout, codec
        self.session = zenoh.open(zenoh_config(connect=[endpoint]))
        self.paths, self.waypoints, self.attachments = [], [], []
        plan_key = layout.key("/swam/plan", PATH, codec.store)
        waypoint_key = layout.key("/swam/next_waypoint", POSE_STAMPED, codec.store)

        def on_path(sample):
            self.paths.append(codec.read_path(sample.payload.to_bytes()))
            self.attachments.append(sample.attachment)

        self._subscribers = [
            self.session.declare_subscriber(plan_key, on_path),
            self.session.declare_subscriber(
                waypoint_key,
                lambda s: self.waypoints.append(codec.store.deserialize_cdr(s.payload.to_bytes(), POSE_STAMPED)),
            ),
        ]
        deadline = time.monotonic() + 10
        while not list(self.session.info.peers_zid()) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)

    def publish(self, topic: str, typename: str, payload: bytes) -> None:
        key = self.layout.key(topic, typename, self.codec.store) if self.layout.layout == "rmw_zenoh" else None
        attachment = AttachmentWriter().next() if self.layout.layout == "rmw_zenoh" else None
        self.session.put(
            key or self.layout.key(topic),
            payload,
            attachment=attachment,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )

    def wait_for_paths(self, count: int, timeout: float = 30) -> None:
        deadline = time.monotonic() + timeout
        while len(self.paths) < count and time.monotonic() < deadline:
            time.sleep(0.05)

    def close(self):
        self.session.close()


def _frames(run_dir, count: int) -> list[tuple[int, bytes]]:
    reader = ChannelReader(run_dir / "01_decoded.mcap")
    images = [(from_timestamp(r.message.timestamp), bytes(r.message.data)) for r in reader.messages(["/camera/image"])]
    return images[:count]


@pytest.mark.parametrize("layout", ["bridge", "rmw_zenoh"])
def test_cdr_camera_frames_in_cdr_paths_out(run_dir, tmp_path, codec, mcapcheck, layout):
    endpoint, record = free_endpoint(), tmp_path / "live.mcap"
    ros = Ros2Layout(layout, domain=0, namespace="robot1" if layout == "bridge" else "")
    extra = ["--ros2", layout, "--camera-topic", "/front/image", "--goal-topic", "/goal/image/compressed"]
    bridge = Bridge(run_dir, endpoint, record, *extra, *(["--ros-namespace", "robot1"] if layout == "bridge" else []))
    robot = Robot(endpoint, ros, codec)
    frames = _frames(run_dir, 4)
    try:
        goal_stamp, goal = frames[-1]
        robot.publish("/goal/image/compressed", COMPRESSED_IMAGE, _compressed_image(codec, goal, goal_stamp, "goal"))
        robot.publish("/front/image", COMPRESSED_IMAGE, b"\x00\x01\x00\x00 not a message")  # malformed CDR
        robot.publish("/front/image", COMPRESSED_IMAGE, _compressed_image(codec, b"not an image", 5, "front"))
        time.sleep(0.5)
        stamp, data = frames[0]
        robot.publish("/front/image", COMPRESSED_IMAGE, _compressed_image(codec, data, stamp, "front_camera"))
        robot.wait_for_paths(1)
        raw_stamp = frames[1][0]
        rgb = read_image(frames[1][1])
        robot.publish("/front/image", IMAGE, _raw_image(codec, rgb, "bgr8", raw_stamp, "front_camera", pad=2))
        robot.wait_for_paths(2)
        time.sleep(0.5)
    finally:
        robot.close()
        code = bridge.stop(signal.SIGINT)
    log = "".join(bridge.lines)
    assert code == 0, log
    assert [(s, f) for s, f, _ in robot.paths] == [(stamp, "base_link"), (raw_stamp, "base_link")], log
    assert all(poses.shape == (8, 3) and np.isfinite(poses).all() for _, _, poses in robot.paths)
    assert len(robot.waypoints) == 2 and robot.waypoints[0].header.frame_id == "base_link"
    if layout == "rmw_zenoh":
        assert all(a is not None for a in robot.attachments)
    assert "2 payloads rejected" in log.splitlines()[-1] and "not cdr: 1" in log and "bad image: 1" in log
    reader = ChannelReader(record)
    counts = reader.topics()
    assert counts["/camera/image"] == 2 and counts["/goal/image"] == 1 and counts["/plan"] == 2
    recorded = [r.message for r in reader.messages(["/camera/image"])]
    assert [m.frame_id for m in recorded] == ["front_camera"] * 2 and recorded[1].format == "png"
    np.testing.assert_array_equal(read_image(recorded[1].data), rgb)  # the raw image, recorded losslessly
    # the ROS 2 messages as they came and went, CDR with their ros2msg schemas
    assert counts["/ros2/front/image"] == 2 and counts["/ros2/goal/image/compressed"] == 1
    assert counts["/ros2/swam/plan"] == counts["/ros2/swam/next_waypoint"] == 2
    report = mcapcheck(record)
    kinds = {
        (c["topic"], c["schemaName"], c["schemaEncoding"])
        for c in report["channels"]
        if c["topic"].startswith("/ros2")
    }
    assert kinds == {
        ("/ros2/front/image", COMPRESSED_IMAGE, "ros2msg"),
        ("/ros2/front/image", IMAGE, "ros2msg"),
        ("/ros2/goal/image/compressed", COMPRESSED_IMAGE, "ros2msg"),
        ("/ros2/swam/plan", PATH, "ros2msg"),
        ("/ros2/swam/next_waypoint", POSE_STAMPED, "ros2msg"),
    }
    rerun = rerun_cli()
    if rerun is not None:  # Rerun's own ros2msg decoder reads the CDR back: images, depthless frames, the waypoint
        entities = rerun_entities(rerun, record, tmp_path)
        assert entities["/ros2/front/image", "EncodedImage"] == entities["/ros2/front/image", "Image"] == 1
        assert entities["/ros2/goal/image/compressed", "EncodedImage"] == 1
        assert entities["/ros2/swam/next_waypoint", "InstancePoses3D"] == 2
        assert entities["/ros2/swam/plan", "nav_msgs.msg.Path"] == 2  # decoded by reflection on its schema


def test_the_ros2_path_is_timed_frame_by_frame(run_dir, tmp_path):
    """bench_live --ros2's measurement: frames sent as a camera driver sends them, each plan (a nav_msgs/Path)
    matched to its frame by stamp; a frame without a plan counts as dropped."""
    from swam_pipeline import channels
    from swam_pipeline.live_rate import Ros2PlanListener, measure_ros2_rate
    from swam_pipeline.ros2 import Ros2Topics

    endpoint = free_endpoint()
    bridge = Bridge(run_dir, endpoint, tmp_path / "live.mcap", "--ros2", "bridge")
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    topics = Ros2Topics(Ros2Layout("bridge"))
    listener = Ros2PlanListener(session, topics)
    reader = ChannelReader(run_dir / "01_decoded.mcap")
    frames = [r.message for r in reader.messages([channels.CAMERA_IMAGE.topic])][:20]
    try:
        time.sleep(1.0)
        measured = measure_ros2_rate(session, topics, frames, 4.0, 2.0, listener)
    finally:
        listener.undeclare()
        session.close()
        assert bridge.stop(signal.SIGINT) == 0
    summary = measured.summary()
    assert summary["frames"] in (8, 9) and summary["plans"] >= 1  # 2 s at 4 Hz
    assert summary["plans"] + summary["dropped"] == summary["frames"]
    assert all(latency > 0 for latency in measured.latencies) and len(measured.latencies) == summary["plans"]
    assert summary["bridge_median_s"] is None  # a Path carries no latency of the bridge's own
