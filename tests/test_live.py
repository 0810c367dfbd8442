"""The live bridge with real zenoh sessions in separate processes on loopback."""

import swam_pipeline  # noqa: F401

import json
import os
import signal
import subprocess
import time
import zlib

import numpy as np
import pytest
import zenoh

from conftest import ROOT, SWAM, Bridge, free_endpoint, micro_run, small_world
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.live import ReplayOptions, replay_messages, zenoh_config
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.messages import compressed_image, depth_image
from swam_pipeline.proto.swam.plan_pb2 import Plan

SMALL = small_world(test_trajectories=2, queries=3)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return micro_run(tmp_path_factory.mktemp("live"), SMALL, "train")


class PlanListener:
    def __init__(self, endpoint):
        self.session = zenoh.open(zenoh_config(connect=[endpoint]))
        self.plans: list[Plan] = []
        self.frames = 0
        self._subscribers = [
            self.session.declare_subscriber(
                channels.zenoh_key(channels.PLAN), lambda s: self.plans.append(Plan.FromString(s.payload.to_bytes()))
            ),
            self.session.declare_subscriber(
                channels.zenoh_key(channels.PLAN_RGB), lambda s: setattr(self, "frames", self.frames + 1)
            ),
        ]
        deadline = time.monotonic() + 10
        while not list(self.session.info.peers_zid()) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)  # let the subscriptions reach the bridge

    def wait_for_plans(self, count: int, timeout: float = 30) -> None:
        deadline = time.monotonic() + timeout
        while len(self.plans) < count and time.monotonic() < deadline:
            time.sleep(0.05)

    def close(self):
        self.session.close()


def replay(run_dir, endpoint, *extra) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*SWAM, "replay", str(run_dir / "01_decoded.mcap"), "--connect", endpoint, *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def camera_stamps(run_dir) -> set[int]:
    return {
        from_timestamp(m.timestamp)
        for c, m, _ in replay_messages(ChannelReader(run_dir / "01_decoded.mcap"), ReplayOptions())
        if c is channels.CAMERA_IMAGE
    }


def test_frames_in_plans_out_and_the_session_is_recorded(run_dir, tmp_path, mcapcheck):
    endpoint, record = free_endpoint(), tmp_path / "live.mcap"
    bridge = Bridge(run_dir, endpoint, record, "--publish-frames")
    listener = PlanListener(endpoint)
    try:
        result = replay(run_dir, endpoint, "--hz", "8")
        assert result.returncode == 0, result.stderr
        assert "sent 20 camera frames" in result.stderr  # 5 episodes x (12 - 8) frames with a goal 8 steps ahead
        listener.wait_for_plans(1)
        time.sleep(1.0)
    finally:
        listener.close()
        code = bridge.stop(signal.SIGINT)
    assert code == 0, "".join(bridge.lines)
    stamps = camera_stamps(run_dir)
    plans = listener.plans
    assert plans and all(from_timestamp(p.source_stamp) in stamps for p in plans)
    assert all(len(p.waypoints_units) == 8 and len(p.actions.deltas) == 8 and p.planning_latency_s > 0 for p in plans)
    np.testing.assert_allclose(
        [[w.x, w.y] for w in plans[0].waypoints_m], [[w.x * 0.25, w.y * 0.25] for w in plans[0].waypoints_units]
    )
    assert listener.frames and listener.frames % 8 == 0

    reader = ChannelReader(record)  # finalised on SIGINT: summary and index present
    counts = reader.topics()
    assert counts["/camera/image"] == counts["/goal/image"] == counts["/camera/depth"] == counts["/goal/depth"] == 20
    stats = {k: int(v) for k, v in reader.metadata("swam.live").items()}
    assert (
        stats["frames"] == 20 and stats["plans"] + stats["dropped"] + stats["without_goal"] == 20
    )  # planned, or replaced by a newer frame
    assert counts["/plan"] == stats["plans"] >= len(plans) and counts["/plan/rgb"] == 8 * stats["plans"]
    assert plans[-1].frames_dropped == stats["dropped"]  # the last frame is never dropped
    recorded = {r.message.id for r in reader.messages([channels.PLAN.topic])}
    assert {p.id for p in plans} <= recorded
    mcapcheck(record)
    # the recording replays its inputs as they arrived
    replayed = list(replay_messages(reader, ReplayOptions()))
    times = [t for _, _, t in replayed]
    assert counts["/robot/pose"] == 5 * 12  # every frame's pose, also after the last planned frame of each episode
    assert (
        times == sorted(times) and len(replayed) == 4 * 20 + 60
    )  # camera, depth, goal, goal depth and poses: the plans are not replayed
    assert {c for c, _, _ in replayed} == {
        channels.CAMERA_IMAGE,
        channels.CAMERA_DEPTH,
        channels.GOAL_IMAGE,
        channels.GOAL_DEPTH,
        channels.ROBOT_POSE,
    }
    assert "stopped:" in "".join(bridge.lines)
    # the session scores offline: each plan against the path the robot drove after its frame
    assert main(["score", "--recording", str(record), "--out", str(tmp_path / "scores")]) == 0
    document = json.loads((tmp_path / "scores" / "scores.json").read_text())
    assert document["methods"]["swam"]["queries"] == stats["plans"] and document["run"]["unscored_plans"] == 0
    assert (tmp_path / "scores" / "report.md").is_file()


def test_malformed_payloads_are_skipped_and_the_bridge_keeps_serving(run_dir, tmp_path, mcapcheck):
    endpoint = free_endpoint()
    bridge = Bridge(run_dir, endpoint, tmp_path / "live.mcap")
    listener = PlanListener(endpoint)
    key, depth_key = channels.zenoh_key(channels.CAMERA_IMAGE), channels.zenoh_key(channels.CAMERA_DEPTH)
    try:
        header = b"IHDR" + (100000).to_bytes(4, "big") * 2 + b"\x08\x02\x00\x00\x00"
        huge_png = b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\x0d" + header + zlib.crc32(header).to_bytes(4, "big")
        bad = [
            (b"\xff\xfe not protobuf \x00\x01", None),
            (Plan(id="x").SerializeToString(), channels.zenoh_encoding(channels.PLAN)),
            (
                compressed_image(1, "camera", huge_png, "png").SerializeToString(),
                channels.zenoh_encoding(channels.CAMERA_IMAGE),
            ),
            (
                compressed_image(1, "camera", b"\xff\xd8\xff garbage", "jpeg").SerializeToString(),
                channels.zenoh_encoding(channels.CAMERA_IMAGE),
            ),
            (b"\x00" * (17 * 2**20), None),
        ]
        for payload, encoding in bad:  # BLOCK: a peer's put may otherwise drop a message the link cannot take at once
            listener.session.put(key, payload, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK)
        # depth maps the checkpoint does not need (it estimates its own) are checked all the same: they are recorded
        mislabelled, oversized = (depth_image(1, "camera", np.ones((4, 4), np.float32)) for _ in range(2))
        mislabelled.encoding = "16UC1"
        oversized.width = oversized.height = 50000
        for message in (mislabelled, oversized):
            listener.session.put(
                depth_key,
                message.SerializeToString(),
                encoding=channels.zenoh_encoding(channels.CAMERA_DEPTH),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
        bridge.wait_for("(5 so far)", 20)
        bridge.wait_for(f"{depth_key}: a 50000x50000 depth map", 20)
        result = replay(run_dir, endpoint, "--hz", "8")
        assert result.returncode == 0, result.stderr
        listener.wait_for_plans(1)
    finally:
        listener.close()
        code = bridge.stop(signal.SIGTERM)
    log = "".join(bridge.lines)
    assert code == 0 and listener.plans, log
    assert "7 payloads rejected" in log.splitlines()[-1]
    for reason in (
        "not a serialized foxglove.CompressedImage",
        "a swam.Plan message; expected foxglove.CompressedImage",
        "100000x100000 image, over the",
        "truncated JPEG",
        "over the 16777216 byte limit",
    ):
        assert reason in log
    counted = ChannelReader(tmp_path / "live.mcap").metadata("swam.live")
    for reason in ("not protobuf", "wrong schema", "bad image", "too large"):
        assert int(counted[f"rejected {key} {reason}"]) >= 1, counted
    assert int(counted["rejected"]) == 7 and int(counted[f"rejected {depth_key} bad depth"]) == 2
    mcapcheck(tmp_path / "live.mcap")  # the rejected payloads were not recorded on typed channels


@pytest.mark.parametrize("spin", [[], ["--spin", "0.5"]], ids=["sleeping", "polling"])
def test_a_publisher_that_comes_back_is_served_again(run_dir, tmp_path, spin):
    """Whether the planner thread sleeps between frames or polls for the next one (--spin)."""
    endpoint = free_endpoint()
    bridge = Bridge(run_dir, endpoint, tmp_path / "live.mcap", *spin)
    listener = PlanListener(endpoint)
    try:
        assert replay(run_dir, endpoint, "--hz", "8").returncode == 0
        listener.wait_for_plans(1)
        time.sleep(0.5)
        first = len(listener.plans)
        assert first >= 1
        result = replay(run_dir, endpoint, "--hz", "8")  # a new process, a new zenoh session
        assert result.returncode == 0, result.stderr
        listener.wait_for_plans(first + 1)
        assert len(listener.plans) > first
    finally:
        listener.close()
        assert bridge.stop(signal.SIGTERM) == 0


def test_depth_maps_waiting_for_their_image_are_bounded_in_bytes():
    from swam_pipeline.live import Observation, _DepthPairing

    pairing = _DepthPairing(keep_bytes=10 * 2**20)
    big = np.zeros((1024, 1024), np.float32)  # 4 MiB
    for stamp in range(100):
        assert pairing.add_depth(stamp, big) is None
    assert pairing.bytes <= 10 * 2**20 and list(pairing.depth_by_stamp) == [98, 99]
    complete, _ = pairing.add_image(Observation(99, 0.0, np.zeros((4, 4, 3), np.uint8)))
    assert complete is not None and complete.depth is big and pairing.bytes == big.nbytes
    pairing.add_depth(98, big)  # the same stamp again replaces, never counts twice
    assert pairing.bytes == big.nbytes


def test_depth_maps_whose_image_never_comes_are_forgotten_after_their_wait():
    from swam_pipeline.live import Observation, _DepthPairing

    pairing = _DepthPairing(keep_s=2.0)
    depth = np.zeros((64, 64), np.float32)
    for stamp in range(3):
        pairing.add_depth(stamp, depth, now=10.0 + stamp)
    assert list(pairing.depth_by_stamp) == [0, 1, 2]
    complete, _ = pairing.add_image(Observation(0, 0.0, np.zeros((4, 4, 3), np.uint8)), now=12.5)
    assert complete is None and list(pairing.depth_by_stamp) == [1, 2]  # 2.5 s old: its image will not come
    pairing.add_depth(9, depth, now=20.0)
    assert list(pairing.depth_by_stamp) == [9] and pairing.bytes == depth.nbytes


def _rewritten(source, target, crcs: bool, edit=lambda topic, data: data):
    """`source` written again message for message (metadata too), with or without CRCs, each message's data through
    edit(topic, data)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(source, "rb") as f, open(target, "wb") as out:
        reader = make_reader(f)
        writer = Writer(out, enable_crcs=crcs, enable_data_crcs=crcs)
        writer.start()
        schemas, channels_out = {}, {}
        for metadata in reader.iter_metadata():
            writer.add_metadata(metadata.name, metadata.metadata)
        for schema, channel, message in reader.iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels_out:
                channels_out[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id]
                )
            data = edit(channel.topic, message.data)
            writer.add_message(channels_out[channel.id], message.log_time, data, message.publish_time)
        writer.finish()
    return target


def test_replay_refuses_a_file_without_crcs_as_every_stage_does(run_dir, tmp_path, capsys):
    unchecked = _rewritten(run_dir / "01_decoded.mcap", tmp_path / "no_crcs.mcap", crcs=False)
    assert main(["replay", str(unchecked), "--connect", free_endpoint()]) == 2
    assert "no_crcs.mcap: has no CRCs" in capsys.readouterr().err


def test_replay_skips_a_frame_whose_header_claims_60000_by_60000(run_dir, tmp_path):
    from swam_pipeline.messages import image_dimensions

    first = []

    def claim_60000(topic, data):
        if topic != channels.CAMERA_IMAGE.topic or first:
            return data
        message = channels.CAMERA_IMAGE.message_type.FromString(data)
        jpeg = bytearray(message.data)
        marker = next(i for i in range(len(jpeg) - 1) if jpeg[i] == 0xFF and jpeg[i + 1] in (0xC0, 0xC2))
        jpeg[marker + 5 : marker + 9] = (60000).to_bytes(2, "big") * 2  # height, width of the frame header
        assert image_dimensions(bytes(jpeg)) == (60000, 60000)
        message.data = bytes(jpeg)
        first.append(message.timestamp)
        return message.SerializeToString()

    hostile = _rewritten(run_dir / "01_decoded.mcap", tmp_path / "hostile.mcap", crcs=True, edit=claim_60000)
    warnings = []
    sent = [
        from_timestamp(m.timestamp)
        for c, m, _ in replay_messages(ChannelReader(hostile), ReplayOptions(), warnings.append)
        if c is channels.CAMERA_IMAGE
    ]
    assert len(warnings) == 1 and "60000x60000" in warnings[0] and "frame skipped" in warnings[0]
    assert from_timestamp(first[0]) not in sent and len(sent) == len(camera_stamps(run_dir)) - 1
