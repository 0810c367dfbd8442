"""The live bridge under hostile traffic: resident memory before and after, still planning, a valid recording.

    python bench/bench_live_soak.py [--ckpt runs/synthetic_mix/ckpt | --streamed-depth] [--payloads 100000]
        [--unpaired-depth 140 --depth-mb 8]

Starts `swam live` (recording) on loopback, warms it up with real frames, then publishes the
hostile payloads in turn on the camera, goal and depth keys: random bytes, another message type,
images whose header claims a huge size (JPEG, a JPEG with a fill byte before its frame header,
PNG), formats the bridge does not take (WebP, TIFF), damaged JPEGs, depth maps of the wrong
encoding or size, and a few payloads over the size limit. Then it sends large valid depth maps
whose image never comes (--unpaired-depth on each depth key, camera and goal): a checkpoint with its
own depth estimator records them and holds none; one that takes streamed depth (--streamed-depth:
an untrained tiny checkpoint without an estimator) holds at most its byte budget per key. It prints
the bridge's resident memory (VmRSS) after the warm-up, after each flood and at the end, checks
that real frames are still planned, and runs mcapcheck --strict on the recording when MCAPCHECK
names the checker. Target: within 50 MB of the warmed-up memory after 100,000 payloads and the
unpaired depth maps, still planning, the recording valid.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import itertools
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import threading
import time
import zlib

import numpy as np
import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_live import micro_world_decoded, untrained_checkpoint  # noqa: E402
from stages.live_bench import close_bridge, free_endpoint, spacing_arguments, start_bridge  # noqa: E402
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402
from swam_pipeline import channels  # noqa: E402
from swam_pipeline.live import ReplayOptions, replay, zenoh_config  # noqa: E402
from swam_pipeline.mcap_io import ChannelReader  # noqa: E402
from swam_pipeline.messages import compressed_image, depth_image, encode_jpeg  # noqa: E402
from swam_pipeline.proto.swam.plan_pb2 import Plan  # noqa: E402


def rss_mb(pid: int) -> float:
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def hostile_payloads(rng: np.random.Generator):
    """(channel, payload, encoding) forever, cycling through the categories."""
    jpeg = encode_jpeg((rng.random((64, 64, 3)) * 255).astype(np.uint8))
    sof = jpeg.index(b"\xff\xc0")
    huge_jpeg = jpeg[: sof + 5] + (30000).to_bytes(2, "big") * 2 + jpeg[sof + 9 :]
    fill_jpeg = jpeg[:sof] + b"\xff" + huge_jpeg[sof:]
    header = b"IHDR" + (60000).to_bytes(4, "big") * 2 + b"\x08\x02\x00\x00\x00"
    huge_png = b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0d" + header + zlib.crc32(header).to_bytes(4, "big") + bytes(64)
    webp = b"RIFF\x24\x00\x00\x00WEBPVP8 \x18\x00\x00\x00" + bytes(64)
    tiff = b"II*\x00\x08\x00\x00\x00" + bytes(64)
    image_encoding = channels.zenoh_encoding(channels.CAMERA_IMAGE)
    depth_encoding = channels.zenoh_encoding(channels.CAMERA_DEPTH)
    while True:
        for key in (channels.CAMERA_IMAGE, channels.GOAL_IMAGE):
            yield key, rng.bytes(int(rng.integers(1, 4096))), None
            yield key, Plan(id="x" * 100).SerializeToString(), channels.zenoh_encoding(channels.PLAN)
            for data in (huge_jpeg, fill_jpeg, huge_png, webp, tiff):
                yield key, compressed_image(1, "camera", data, "jpeg").SerializeToString(), image_encoding
            damaged = bytearray(jpeg)
            damaged[int(rng.integers(sof, len(jpeg) - 2))] ^= 0x5A
            yield key, compressed_image(2, "camera", bytes(damaged), "jpeg").SerializeToString(), image_encoding
        bad_depth = depth_image(3, "camera", np.ones((4, 4), np.float32))
        bad_depth.encoding = "16UC1"
        yield channels.CAMERA_DEPTH, bad_depth.SerializeToString(), depth_encoding
        huge_depth = depth_image(3, "camera", np.ones((2, 2), np.float32))
        huge_depth.width, huge_depth.height = 50000, 50000
        yield channels.CAMERA_DEPTH, huge_depth.SerializeToString(), depth_encoding


def send_unpaired_depth(session: zenoh.Session, count: int, megabytes: float) -> float:
    """Valid metric depth maps on the camera and goal depth keys whose stamps no image carries; seconds taken."""
    width = 2048
    height = max(1, round(megabytes * 1e6 / 4 / width))
    depth = np.full((height, width), 3.0, np.float32)
    publishers = [
        session.declare_publisher(
            channels.zenoh_key(channel),
            encoding=channels.zenoh_encoding(channel),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        for channel in (channels.CAMERA_DEPTH, channels.GOAL_DEPTH)
    ]
    began = time.perf_counter()
    for i in range(count):
        for publisher in publishers:
            # stamps far after the replayed frames' (seconds since the epoch) and never repeated
            publisher.put(depth_image(4_000_000_000 * 10**9 + i, "camera", depth).SerializeToString())
    for publisher in publishers:
        publisher.undeclare()
    return time.perf_counter() - began


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ckpt", type=pathlib.Path, default=DEFAULT_RUN_DIR / "ckpt")
    parser.add_argument("--decoded", type=pathlib.Path, default=DEFAULT_RUN_DIR / "01_decoded.mcap")
    parser.add_argument(
        "--streamed-depth",
        action="store_true",
        help="plan with an untrained tiny checkpoint that takes streamed depth (no estimator) instead of --ckpt",
    )
    parser.add_argument(
        "--unpaired-depth", type=int, default=140, help="depth maps without an image, on each depth key"
    )
    parser.add_argument("--depth-mb", type=float, default=8.0, help="size of each unpaired depth map (float32)")
    parser.add_argument("--spacing", type=float, help="metres per waypoint unit (default: the checkpoint's first)")
    parser.add_argument("--payloads", type=int, default=100_000)
    parser.add_argument(
        "--oversized", type=int, default=5, help="payloads over the size limit (17 MiB each) among them"
    )
    parser.add_argument(
        "--ros2",
        choices=["bridge", "rmw_zenoh"],
        help="flood the ROS 2 path instead (`swam live --ros2 LAYOUT`): hostile CDR, then valid CDR frames",
    )
    parser.add_argument("--ros2-messages", type=int, default=10_000, help="hostile samples, then valid frames")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    scratch = tempfile.TemporaryDirectory()
    folder = pathlib.Path(scratch.name)
    use_given = not args.streamed_depth and (args.ckpt / "planner.json").is_file()
    ckpt = args.ckpt if use_given else untrained_checkpoint(folder / "ckpt")
    decoded = args.decoded if args.decoded.is_file() else micro_world_decoded(folder)
    record = folder / "live.mcap"
    endpoint = free_endpoint()
    if args.ros2:
        ros2_soak(args, ckpt, decoded, record, endpoint)
        scratch.cleanup()
        return
    bridge, log = start_bridge(ckpt, endpoint, ["--record", str(record), *spacing_arguments(ckpt, args.spacing)])

    zenoh.init_log_from_env_or("error")
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    plans: list[float] = []
    subscriber = session.declare_subscriber(
        channels.zenoh_key(channels.PLAN), lambda sample: plans.append(time.perf_counter())
    )
    time.sleep(1.0)
    reader = ChannelReader(decoded)

    def real_frames(seconds: float) -> int:
        stop = threading.Event()
        timer = threading.Timer(seconds, stop.set)
        timer.start()
        before = len(plans)
        replay(session, reader, ReplayOptions(hz=4.0, loops=1000), stop)
        time.sleep(1.5)
        timer.cancel()
        return len(plans) - before

    try:
        warm_plans = real_frames(8.0)
        time.sleep(1.0)
        warm = rss_mb(bridge.pid)
        rng = np.random.default_rng(0)
        payloads = hostile_payloads(rng)
        publishers = {}
        began = time.perf_counter()
        oversized_every = max(1, args.payloads // max(1, args.oversized)) if args.oversized else 0
        for i in range(args.payloads):
            channel, payload, encoding = next(payloads)
            if oversized_every and i % oversized_every == oversized_every // 2:
                channel, payload, encoding = channels.CAMERA_IMAGE, b"\x00" * (17 * 2**20), None
            publisher = publishers.get((channel.topic, encoding))
            if publisher is None:
                kwargs = {"encoding": encoding} if encoding else {}
                publisher = publishers[channel.topic, encoding] = session.declare_publisher(
                    channels.zenoh_key(channel), congestion_control=zenoh.CongestionControl.BLOCK, **kwargs
                )
            publisher.put(payload)
        sent_s = time.perf_counter() - began
        time.sleep(3.0)
        flooded = rss_mb(bridge.pid)
        peak, sampling = [0.0], threading.Event()

        def sample_peak() -> None:
            while not sampling.wait(0.1):
                peak[0] = max(peak[0], rss_mb(bridge.pid))

        sampler = threading.Thread(target=sample_peak, daemon=True)
        sampler.start()
        depth_s = send_unpaired_depth(session, args.unpaired_depth, args.depth_mb)
        time.sleep(3.0)
        sampling.set()
        sampler.join()
        depth_flooded = rss_mb(bridge.pid)
        after_plans = real_frames(8.0)
        time.sleep(1.0)
        final = rss_mb(bridge.pid)
    finally:
        close_bridge(session, subscriber, bridge)
    time.sleep(0.5)
    stopped = next((line for line in reversed(log) if "stopped:" in line), "").strip()
    print(f"checkpoint: {ckpt if use_given else 'untrained tiny, streamed depth (no estimator)'}")
    print(f"warm-up: {warm_plans} plans from real frames; resident memory {warm:.0f} MB")
    print(
        f"{args.payloads} hostile payloads ({args.oversized} of 17 MiB) sent in {sent_s:.1f} s; resident memory after "
        f"them {flooded:.0f} MB "
        f"({flooded - warm:+.0f} MB)"
    )
    print(
        f"{2 * args.unpaired_depth} unpaired depth maps of {args.depth_mb:g} MB "
        f"({args.unpaired_depth} on each depth key) "
        f"sent in {depth_s:.1f} s; resident memory at most {peak[0]:.0f} MB ({peak[0] - warm:+.0f} MB) "
        "while they came, "
        f"{depth_flooded:.0f} MB ({depth_flooded - warm:+.0f} MB) 3 s after"
    )
    print(f"afterwards: {after_plans} plans from real frames; resident memory {final:.0f} MB ({final - warm:+.0f} MB)")
    print(f"bridge: {stopped}")
    check_recording(record)
    scratch.cleanup()


def check_recording(record: pathlib.Path) -> None:
    counted = ChannelReader(record).metadata("swam.live") or {}
    print(
        f"recording {record.stat().st_size / 1e6:.1f} MB; payloads rejected (recording metadata): "
        f"{counted.get('rejected')}"
    )
    checker = os.environ.get("MCAPCHECK")
    if checker:
        result = subprocess.run(["node", checker, str(record), "--strict"], capture_output=True, text=True)
        print(
            f"mcapcheck --strict on the recording: exit {result.returncode}; "
            f"{result.stdout.strip().splitlines()[-1] if result.stdout.strip() else ''}"
        )


def hostile_cdr(codec, rng: np.random.Generator, jpeg: bytes):
    """(ROS type, CDR payload) forever, cycling through what a broken or hostile ROS 2 publisher sends."""
    from swam_pipeline.ros2 import COMPRESSED_IMAGE, IMAGE, POSE_STAMPED

    sof = jpeg.index(b"\xff\xc0")
    huge = jpeg[: sof + 5] + (60000).to_bytes(2, "big") * 2 + jpeg[sof + 9 :]
    header = codec.header(1_000_000_000, "camera")

    def compressed(data: bytes, fmt: str = "jpeg") -> bytes:
        image = codec.types[COMPRESSED_IMAGE](header=header, format=fmt, data=np.frombuffer(data, np.uint8))
        return bytes(codec.store.serialize_cdr(image, COMPRESSED_IMAGE))

    def raw(width: int, height: int, encoding: str, size: int) -> bytes:
        image = codec.types[IMAGE](
            header=header,
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=width * 3,
            data=np.zeros(size, np.uint8),
        )
        return bytes(codec.store.serialize_cdr(image, IMAGE))

    valid = compressed(jpeg)
    kinds = [
        lambda: (COMPRESSED_IMAGE, rng.bytes(int(rng.integers(1, 4096)))),
        lambda: (COMPRESSED_IMAGE, valid[: int(rng.integers(4, len(valid) - 1))]),
        lambda: (COMPRESSED_IMAGE, compressed(huge)),
        lambda: (COMPRESSED_IMAGE, compressed(rng.bytes(2048), "png")),
        lambda: (COMPRESSED_IMAGE, compressed(jpeg[: len(jpeg) // 2])),
        lambda: (IMAGE, raw(64, 64, "rgb8", 100)),
        lambda: (IMAGE, raw(60000, 60000, "rgb8", 64)),
        lambda: (IMAGE, raw(64, 64, "yuv422", 64 * 64 * 3)),
        lambda: (
            POSE_STAMPED,
            bytes(codec.store.serialize_cdr(codec.pose_stamped(header, 1.0, 2.0, 0.5), POSE_STAMPED)),
        ),
    ]
    for i in itertools.count():
        yield kinds[i % len(kinds)]()


def ros2_soak(args, ckpt: pathlib.Path, decoded: pathlib.Path, record: pathlib.Path, endpoint: str) -> None:
    """The ROS 2 path (`swam live --ros2 LAYOUT`) flooded: --ros2-messages hostile CDR samples on the camera and goal
    keys, then as many valid camera frames; the bridge's resident memory after each, against the warmed-up one."""
    from swam_pipeline.messages import read_image
    from swam_pipeline.ros2 import COMPRESSED_IMAGE, IMAGE, AttachmentWriter, Ros2Layout, Ros2Topics

    layout = Ros2Layout(args.ros2)
    topics = Ros2Topics(layout)
    extra = ["--ros2", args.ros2, *spacing_arguments(ckpt, args.spacing)]
    if not json.loads((ckpt / "planner.json").read_text()).get("depth_backend"):
        # ROS 2 streams no depth: an untrained checkpoint plans with an untrained depth network of the tiny preset
        from swam_pipeline.depth.mono import MonoDepthNet

        depth = ckpt.parent / "depth_model"
        MonoDepthNet().save_pretrained(depth)
        extra += ["--depth-backend", "learned", "--depth-weights", str(depth)]
    bridge, log = start_bridge(ckpt, endpoint, ["--record", str(record), *extra])
    zenoh.init_log_from_env_or("error")
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    plans: list[float] = []
    plan_key, _ = topics.output_keys()
    subscriber = session.declare_subscriber(plan_key, lambda sample: plans.append(time.perf_counter()))
    attachment = AttachmentWriter()
    publishers = {}

    def put(topic: str, typename: str, payload: bytes) -> None:
        key = layout.key(topic, typename, topics.codec.store)
        if key not in publishers:
            publishers[key] = session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        kwargs = {"attachment": attachment.next()} if layout.layout == "rmw_zenoh" else {}
        publishers[key].put(payload, **kwargs)

    frames = [r.message for r in ChannelReader(decoded).messages([channels.CAMERA_IMAGE.topic])]

    def compressed_cdr(message) -> bytes:
        image = topics.codec.types[COMPRESSED_IMAGE](
            header=topics.codec.header(int(time.time_ns()), message.frame_id),
            format=message.format,
            data=np.frombuffer(message.data, np.uint8),
        )
        return bytes(topics.codec.store.serialize_cdr(image, COMPRESSED_IMAGE))

    rgb = read_image(bytes(frames[0].data))

    def raw_cdr() -> bytes:
        """The first frame as a camera driver's raw sensor_msgs/Image (bgr8): the bridge records it as a PNG."""
        height, width, _ = rgb.shape
        image = topics.codec.types[IMAGE](
            header=topics.codec.header(int(time.time_ns()), "camera"),
            height=height,
            width=width,
            encoding="bgr8",
            is_bigendian=0,
            step=width * 3,
            data=np.ascontiguousarray(rgb[..., ::-1]).reshape(-1),
        )
        return bytes(topics.codec.store.serialize_cdr(image, IMAGE))

    def valid_frames(count: int, hz: float | None) -> int:
        """`count` camera frames (every other one a raw Image) towards the last frame as the goal."""
        before = len(plans)
        put(topics.goal, COMPRESSED_IMAGE, compressed_cdr(frames[-1]))
        for i in range(count):
            if i % 2:
                put(topics.camera, IMAGE, raw_cdr())
            else:
                put(topics.camera, COMPRESSED_IMAGE, compressed_cdr(frames[i % len(frames)]))
            if hz:
                time.sleep(1.0 / hz)
        time.sleep(2.0)
        return len(plans) - before

    time.sleep(1.0)
    try:
        warm_plans = valid_frames(32, 4.0)
        time.sleep(1.0)
        warm = rss_mb(bridge.pid)
        rng = np.random.default_rng(0)
        hostile = hostile_cdr(topics.codec, rng, bytes(frames[0].data))
        began = time.perf_counter()
        for i in range(args.ros2_messages):
            typename, payload = next(hostile)
            put(topics.camera if i % 2 else topics.goal, typename, payload)
        hostile_s = time.perf_counter() - began
        time.sleep(3.0)
        after_hostile = rss_mb(bridge.pid)
        began = time.perf_counter()
        flood_plans = valid_frames(args.ros2_messages, None)
        valid_s = time.perf_counter() - began
        time.sleep(3.0)
        after_valid = rss_mb(bridge.pid)
        final_plans = valid_frames(32, 4.0)
        final = rss_mb(bridge.pid)
    finally:
        close_bridge(session, subscriber, bridge)
    stopped = next((line for line in reversed(log) if "stopped:" in line), "").strip()
    print(f"ROS 2 layout {args.ros2}; checkpoint {ckpt}")
    print(f"warm-up: {warm_plans} plans from 32 frames at 4 Hz; resident memory {warm:.0f} MB")
    print(
        f"{args.ros2_messages} hostile CDR samples in {hostile_s:.1f} s: resident memory {after_hostile:.0f} MB "
        f"({after_hostile - warm:+.0f} MB)"
    )
    print(
        f"{args.ros2_messages} valid camera frames as fast as they go ({valid_s:.1f} s, {flood_plans} plans): "
        f"resident memory {after_valid:.0f} MB ({after_valid - warm:+.0f} MB)"
    )
    print(
        f"afterwards: {final_plans} plans from 32 frames at 4 Hz; resident memory {final:.0f} MB "
        f"({final - warm:+.0f} MB)"
    )
    print(f"bridge: {stopped}")
    check_recording(record)


if __name__ == "__main__":
    main()
