"""swam replay: publish a recorded camera channel (and the goal) over zenoh, a live peer for tests and demos.

Replays /camera/image of a decoded run (01_decoded.mcap) or of a `swam live` recording. A decoded run
has no goal channel: each frame's goal is the frame --goal-ahead steps later in its episode (the
planning queries' rule), or the fixed --goal-image. Depth and poses go out where the file has them.
"""

from __future__ import annotations

import argparse
import pathlib
import signal
import threading
import time

from stages.arguments import non_negative_float, positive_float, positive_int
from stages.progress import Warnings, report
from stages._zenoh import add_zenoh_arguments, open_session
from swam_pipeline.errors import InputError
from swam_pipeline.live import PayloadError, ReplayOptions, replay
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.messages import image_format

NAME = "replay"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file", type=pathlib.Path, help="an MCAP file with /camera/image (01_decoded.mcap or a swam live recording)"
    )
    add_zenoh_arguments(parser, "connect to")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument(
        "--speed", type=positive_float, default=1.0, help="multiple of the recorded rate (default 1: as recorded)"
    )
    pace.add_argument("--hz", type=positive_float, help="publish camera frames at this fixed rate instead")
    pace.add_argument("--fast", action="store_true", help="as fast as possible")
    parser.add_argument(
        "--goal-ahead",
        type=positive_int,
        default=8,
        help="without a recorded goal: each frame's goal is the frame this many steps later",
    )
    parser.add_argument("--goal-image", type=pathlib.Path, help="a fixed goal image (JPEG or PNG) instead")
    parser.add_argument("--no-depth", action="store_true", help="do not publish depth")
    parser.add_argument("--loop", type=positive_int, default=1, help="times to play the file")
    parser.add_argument(
        "--wait", type=non_negative_float, default=10.0, help="seconds to wait for a subscriber before publishing"
    )


def run(args: argparse.Namespace) -> int:
    goal_image = None
    if args.goal_image:
        goal_image = args.goal_image.read_bytes() if args.goal_image.is_file() else b""
        if image_format(goal_image) not in ("jpeg", "png"):
            raise InputError(args.goal_image, "not a JPEG or PNG image")
    if args.speed is not None and not args.speed > 0:
        raise InputError(f"--speed {args.speed}", "must be positive")
    options = ReplayOptions(
        speed=None if args.fast else args.speed,
        hz=args.hz,
        goal_ahead=args.goal_ahead,
        goal_image=goal_image,
        depth=not args.no_depth,
        loops=args.loop,
    )
    reader = ChannelReader(args.file)
    reader.require_crcs()  # what no stage reads is not streamed to a bridge either
    warnings = Warnings(NAME)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    session = open_session(args, "connect to")
    began = time.perf_counter()
    try:
        report(NAME, f"publishing {args.file}" + (f" {args.loop} times" if args.loop > 1 else ""))
        sent = replay(session, reader, options, stop, wait_for_subscriber_s=args.wait, warn=warnings.warn)
    except PayloadError as error:
        raise InputError(args.file, str(error)) from None
    finally:
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    elapsed = time.perf_counter() - began
    if not sent and not stop.is_set():
        raise InputError(
            args.file, f"no camera frame to replay (episodes no longer than --goal-ahead {args.goal_ahead}?)"
        )
    report(
        NAME,
        f"sent {sent} camera frames in {elapsed:.1f} s ({sent / max(elapsed, 1e-9):.1f} frames/s); "
        f"{warnings.summary()}",
    )
    return 0
