"""The live bridge under hostile traffic: resident memory before and after, still planning, a valid recording.

    python bench/bench_live_soak.py [--ckpt runs/synthetic/ckpt] [--payloads 100000]

Starts `swam live` (recording) on loopback, warms it up with real frames, then publishes the
hostile payloads in turn on the camera, goal and depth keys: random bytes, another message type,
images whose header claims a huge size (JPEG, a JPEG with a fill byte before its frame header,
PNG), formats the bridge does not take (WebP, TIFF), damaged JPEGs, depth maps of the wrong
encoding or size, and a few payloads over the size limit. It prints the bridge's resident memory
(VmRSS) after the warm-up and after the flood, checks that real frames are still planned, and
runs mcapcheck --strict on the recording when MCAPCHECK names the checker. Target: within 50 MB of
the warmed-up memory after 100,000 payloads, still planning, the recording valid.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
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

from bench_live import free_endpoint, micro_world_decoded, untrained_checkpoint  # noqa: E402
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ckpt", type=pathlib.Path, default=ROOT / "runs/synthetic/ckpt")
    parser.add_argument("--decoded", type=pathlib.Path, default=ROOT / "runs/synthetic/01_decoded.mcap")
    parser.add_argument("--payloads", type=int, default=100_000)
    parser.add_argument(
        "--oversized", type=int, default=5, help="payloads over the size limit (17 MiB each) among them"
    )
    args = parser.parse_args()
    scratch = tempfile.TemporaryDirectory()
    folder = pathlib.Path(scratch.name)
    ckpt = args.ckpt if (args.ckpt / "planner.json").is_file() else untrained_checkpoint(folder / "ckpt")
    decoded = args.decoded if args.decoded.is_file() else micro_world_decoded(folder)
    record = folder / "live.mcap"
    endpoint = free_endpoint()
    bridge = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from stages.cli import main; sys.exit(main())",
            "live",
            "--ckpt",
            str(ckpt),
            "--listen",
            endpoint,
            "--record",
            str(record),
        ],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    log: list[str] = []
    for line in iter(bridge.stderr.readline, ""):
        log.append(line)
        if "ready:" in line:
            break
    else:
        raise SystemExit("swam live did not start:\n" + "".join(log))
    threading.Thread(
        target=lambda: [log.append(line) for line in iter(bridge.stderr.readline, "")], daemon=True
    ).start()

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
        after_plans = real_frames(8.0)
        time.sleep(1.0)
        final = rss_mb(bridge.pid)
    finally:
        subscriber.undeclare()
        session.close()
        bridge.terminate()
        bridge.wait(60)
    time.sleep(0.5)
    stopped = next((line for line in reversed(log) if "stopped:" in line), "").strip()
    print(f"warm-up: {warm_plans} plans from real frames; resident memory {warm:.0f} MB")
    print(
        f"{args.payloads} hostile payloads ({args.oversized} of 17 MiB) sent in {sent_s:.1f} s; resident memory after "
        f"them {flooded:.0f} MB "
        f"({flooded - warm:+.0f} MB)"
    )
    print(f"afterwards: {after_plans} plans from real frames; resident memory {final:.0f} MB ({final - warm:+.0f} MB)")
    print(f"bridge: {stopped}")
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
    scratch.cleanup()


if __name__ == "__main__":
    main()
