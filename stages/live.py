"""swam live: plan on camera frames streamed over zenoh, publish plans, record everything to MCAP.

Subscribes swam/camera/image and swam/goal/image (foxglove.CompressedImage); a depth model also
takes swam/camera/depth and swam/goal/depth (foxglove.RawImage 32FC1, metric, stamped like the
images) unless --depth-backend estimates depth. Publishes swam/plan (swam.Plan) and, with
--publish-frames, the predicted frames on swam/plan/rgb. SIGINT or SIGTERM stop it cleanly.

With --ros2 bridge|rmw_zenoh it speaks ROS 2 instead, as zenoh's ROS 2 bridges lay it out (swam_pipeline.ros2): the
camera and goal topics' sensor_msgs CompressedImage or Image (CDR) in, nav_msgs/Path and the first waypoint as
geometry_msgs/PoseStamped out, in --plan-frame (the robot's body frame), stamped like the image each answers.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import pathlib
import signal
import threading
import time

import torch

from stages.arguments import (
    add_action_source_argument,
    add_device_argument,
    add_precision_argument,
    add_sampling_arguments,
    sampling_settings,
    non_negative_float,
    non_negative_int,
    positive_float,
)
from stages.distill import DISTILL_REPORT, DISTILLED
from stages.progress import report
from stages.run_folder import CHECKPOINT
from stages._zenoh import add_ros2_arguments, add_zenoh_arguments, open_session, ros2_topics
from swam_pipeline import channels
from swam_pipeline.depth import BACKENDS, load_backend
from swam_pipeline.live import LiveBridge
from swam_pipeline.mcap_io import ChannelWriter
from swam_pipeline.errors import InputError
from swam_pipeline.planner import (
    Planner,
    trained_spacings,
)

NAME = "live"
STATUS_EVERY_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    model = parser.add_mutually_exclusive_group(required=True)
    model.add_argument(
        "--ckpt", type=pathlib.Path, help="a `swam train` or `swam distill` checkpoint, e.g. runs/synthetic/ckpt"
    )
    model.add_argument(
        "--run-dir",
        type=pathlib.Path,
        help="plan with the run's live model: its distilled student when val shows it plans as well as its teacher "
        "(ckpt_distilled/distill_report.json), else its ckpt",
    )
    parser.add_argument("--vae", type=pathlib.Path, help="VAE folder (default: the one the checkpoint names)")
    add_zenoh_arguments(parser, "listen on")
    parser.add_argument(
        "--record",
        type=pathlib.Path,
        help="MCAP file recording every message in and out (default: runs/live/live-<time>.mcap)",
    )
    parser.add_argument("--no-record", action="store_true")
    parser.add_argument(
        "--publish-frames",
        action="store_true",
        help="also decode and publish the 8 predicted RGB frames on swam/plan/rgb",
    )
    parser.add_argument(
        "--depth-backend",
        choices=sorted(set(BACKENDS) - {"dataset"}),
        help="estimate depth of live frames with this backend (default: the checkpoint's own estimator; a model "
        "trained on a dataset's "
        "own depth has none and takes swam/camera/depth)",
    )
    parser.add_argument("--depth-weights", type=pathlib.Path, help="the depth backend's local model folder")
    add_sampling_arguments(parser)
    add_precision_argument(parser)
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument(
        "--spacing",
        type=positive_float,
        help="metres per waypoint unit of the robot streaming (default: the training data's; required for a model "
        "trained on a mix of datasets)",
    )
    parser.add_argument(
        "--duration", type=positive_float, help="stop after this many seconds (default: until SIGINT/SIGTERM)"
    )
    parser.add_argument(
        "--threads",
        type=non_negative_int,
        default=0,
        help="torch CPU threads (0: one a core but one, which the bridge keeps for receiving and publishing)",
    )
    parser.add_argument(
        "--spin",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="after each plan, poll for the next frame for S seconds before sleeping (a busy core; 0: sleep at once)",
    )
    add_action_source_argument(parser)
    add_device_argument(parser)
    add_ros2_arguments(parser, "talk to a ROS 2 robot through zenoh-bridge-ros2dds or rmw_zenoh")


def live_threads() -> int:
    """torch's threads for the bridge: every core but one, which its reader threads and zenoh's keep."""
    return max(1, (os.cpu_count() or 1) - 1)


def live_checkpoint(run_dir: pathlib.Path) -> tuple[pathlib.Path, str]:
    """(the checkpoint a run plans with live, why): its distilled student where `swam distill` found it planning as
    well as its teacher on val, else its own checkpoint."""
    teacher, student = run_dir / CHECKPOINT, run_dir / DISTILLED
    if not (student / DISTILL_REPORT).is_file():
        return teacher, "the run's checkpoint (no distilled student)"
    try:
        choice = json.loads((student / DISTILL_REPORT).read_text()).get("live_model")
    except (OSError, ValueError, AttributeError) as error:
        raise InputError(student / DISTILL_REPORT, f"unreadable ({type(error).__name__}: {error})") from None
    if choice is None:
        return teacher, "the run's checkpoint (its student was distilled before students were compared on val)"
    if not isinstance(choice, dict) or choice.get("model") not in ("student", "teacher"):
        raise InputError(student / DISTILL_REPORT, f"live_model is {choice!r}, not a choice of student or teacher")
    if choice["model"] == "student":
        return student, f"the distilled student ({choice.get('reason', 'distill_report.json')})"
    return teacher, f"the run's checkpoint, not its student ({choice.get('reason', 'distill_report.json')})"


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads or live_threads())
    if args.ckpt is None:
        args.ckpt, why = live_checkpoint(args.run_dir)
        report(NAME, f"planning with {args.ckpt}: {why}")
    spacings = trained_spacings(args.ckpt)
    if len(spacings) > 1 and args.spacing is None:
        raise InputError(
            args.ckpt,
            f"trained on a mix of waypoint spacings ({', '.join(f'{s:g}' for s in spacings)} m): give --spacing, the "
            "metres per waypoint unit of the robot streaming",
        )
    planner = Planner.from_pretrained(
        args.ckpt,
        vae=args.vae,
        spacing=args.spacing,
        device=args.device,
        precision=args.precision,
        **sampling_settings(args, args.ckpt, ddpm_every_step=False),  # live: a plan per frame, never 1,000 steps
    )
    depth_backend = (
        load_backend(args.depth_backend, args.depth_weights, device=args.device) if args.depth_backend else None
    )
    record = (
        None
        if args.no_record
        else args.record or pathlib.Path("runs/live") / f"live-{datetime.datetime.now():%Y%m%d-%H%M%S}.mcap"
    )

    ros2 = ros2_topics(args)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    session = open_session(args, "listen on")
    try:
        writer = ChannelWriter(record) if record else None
        with writer if writer else contextlib.nullcontext():
            try:
                bridge = LiveBridge(
                    session,
                    planner,
                    writer,
                    depth_backend=depth_backend,
                    publish_frames=args.publish_frames,
                    seed=args.seed,
                    log=lambda text: report(NAME, text),
                    ros2=ros2,
                    spin_s=args.spin,
                )
            except ValueError as error:  # a model this wire cannot feed
                raise InputError(args.ckpt, str(error)) from None
            needs = (
                ""
                if not bridge.streamed_depth
                else f"; this model plans with depth: publish metric depth on "
                f"{channels.zenoh_key(channels.CAMERA_DEPTH)} and {channels.zenoh_key(channels.GOAL_DEPTH)}, "
                f"stamped like the images"
            )
            outputs = list(ros2.output_keys()) if ros2 else [channels.zenoh_key(channels.PLAN)]
            report(
                NAME,
                f"ready: subscribed to {', '.join(bridge.keys.values())}; publishing {', '.join(outputs)}"
                f"{' and ' + channels.zenoh_key(channels.PLAN_RGB) if args.publish_frames else ''}; "
                f"recording to {record or 'nothing'}{needs}",
            )
            began, last_status, last_frames = time.monotonic(), time.monotonic(), -1
            while not stop.wait(0.2):
                now = time.monotonic()
                if args.duration is not None and now - began >= args.duration:
                    break
                if now - last_status >= STATUS_EVERY_S and bridge.stats.frames != last_frames:
                    report(NAME, bridge.stats.describe())
                    last_status, last_frames = now, bridge.stats.frames
            bridge.close()
            if writer:
                stats = bridge.stats
                writer.add_metadata(
                    "swam.live",
                    {
                        "frames": str(stats.frames),
                        "plans": str(stats.planned),
                        "dropped": str(stats.dropped),
                        "without_goal": str(stats.without_goal),
                        "rejected": str(sum(stats.rejected.values())),
                        **{f"rejected {key} {reason}": str(n) for (key, reason), n in sorted(stats.rejected.items())},
                    },
                )
    finally:
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    report(NAME, f"stopped: {bridge.stats.describe()}{f'; recorded {record}' if record else ''}")
    return 0
