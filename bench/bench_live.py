"""Live planning over zenoh: end-to-end latency, sustained plans per second, frames dropped.

    python bench/bench_live.py [--ckpt runs/synthetic_mix/ckpt] [--decoded runs/synthetic_mix/01_decoded.mcap]
        [--spacing M] [--seconds 20]
    python bench/bench_live.py --ckpt runs/synthetic_mix/ckpt_distilled      # a `swam distill` student
    python bench/bench_live.py --ros2 bridge      # the ROS 2 path: CompressedImage CDR in, nav_msgs/Path out

Starts `swam live` in its own process on loopback, replays camera frames (with their goal and
depth) at 4, 10 and 30 Hz from this process, and times each plan from the moment its camera
frame was published to the moment the plan arrived back. Without a trained checkpoint it builds
the tiny preset untrained (planning time does not depend on the weights) and renders the micro
world. A checkpoint trained on a mix of waypoint spacings (the default run's) plans at `--spacing`, by
default the first it was trained on (the outdoor style's, whose frames the replay starts with); `--steps N` samples
in N steps (what a distilled student costs); `--threads`, `--spin` pass on to `swam live`. On the ROS 2 path a frame's
plan is found by the Path's stamp, and frames without a plan count as dropped (a Path carries no breakdown of the
bridge's time). Targets (tiny, 2 cores): at
least 2 plans/s sustained; a student: at least 10 plans/s with p90 latency under 0.15 s at 10 Hz.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import itertools
import json
import pathlib
import sys
import tempfile
import time

import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402
from stages.live_bench import WARM_UP_S, close_bridge, free_endpoint, spacing_arguments, start_bridge  # noqa: E402
from swam_pipeline.live import zenoh_config  # noqa: E402
from swam_pipeline import channels  # noqa: E402
from swam_pipeline.live_rate import (  # noqa: E402
    PART_ORDER,
    PlanListener,
    Ros2PlanListener,
    measure_rate,
    measure_ros2_rate,
)
from swam_pipeline.mcap_io import ChannelReader  # noqa: E402


def untrained_checkpoint(folder: pathlib.Path) -> pathlib.Path:
    from swam_pipeline.model import SWAMTransformer
    from swam_pipeline.model.training import TRAIN_PRESETS, make_scheduler
    from swam_pipeline.planner import PLANNER_FILE
    from swam_pipeline.vae import VAE_PRESETS

    SWAMTransformer(**SWAMTransformer.load_config_from_preset("tiny")).save_pretrained(folder / "model")
    make_scheduler(TRAIN_PRESETS["tiny"]).save_pretrained(folder / "scheduler")
    VAE_PRESETS["tiny"].build().save_pretrained(folder / "vae")
    (folder / PLANNER_FILE).write_text(json.dumps({"vae": str(folder / "vae"), "metric_waypoint_spacing": 0.25}))
    return folder


def micro_world_decoded(folder: pathlib.Path) -> pathlib.Path:
    from stages.cli import main

    assert main(["world", "--preset", "micro", "--out", str(folder / "world")]) == 0
    assert (
        main(["decode", "--data", "synthetic", "--data-dir", str(folder / "world"), "--run-dir", str(folder / "run")])
        == 0
    )
    return folder / "run" / "01_decoded.mcap"


# The default run of `make pipeline` (DATA=synthetic, its mix of styles).
DEFAULT_RUN = DEFAULT_RUN_DIR


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ckpt", type=pathlib.Path, default=DEFAULT_RUN / "ckpt")
    parser.add_argument("--decoded", type=pathlib.Path, default=DEFAULT_RUN / "01_decoded.mcap")
    parser.add_argument("--spacing", type=float, help="metres per waypoint unit (default: the checkpoint's first)")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds of input at each rate")
    parser.add_argument("--rates", type=float, nargs="+", default=[4.0, 10.0, 30.0])
    parser.add_argument("--steps", type=int, help="sampling steps of swam live (default: the checkpoint's)")
    parser.add_argument("--threads", type=int, help="torch threads of swam live (default: its own)")
    parser.add_argument("--spin", type=float, help="swam live --spin S: poll for the next frame S seconds")
    parser.add_argument("--record", type=pathlib.Path, help="swam live records the session here (default: nothing)")
    parser.add_argument(
        "--ros2",
        choices=["bridge", "rmw_zenoh"],
        help="the ROS 2 path: frames in as sensor_msgs/CompressedImage, plans out as nav_msgs/Path, on this layout",
    )
    return parser.parse_args(argv)


def live_arguments(args: argparse.Namespace, ckpt: pathlib.Path) -> list[str]:
    """`swam live`'s options beyond --ckpt and --listen."""
    return [
        *(["--record", str(args.record)] if args.record else ["--no-record"]),
        *spacing_arguments(ckpt, args.spacing),
        *(["--steps", str(args.steps)] if args.steps else []),
        *(["--threads", str(args.threads)] if args.threads else []),
        *(["--spin", str(args.spin)] if args.spin else []),
        *(["--ros2", args.ros2] if args.ros2 else []),
    ]


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    scratch = tempfile.TemporaryDirectory()
    ckpt = (
        args.ckpt
        if (args.ckpt / "planner.json").is_file()
        else untrained_checkpoint(pathlib.Path(scratch.name) / "ckpt")
    )
    decoded = args.decoded if args.decoded.is_file() else micro_world_decoded(pathlib.Path(scratch.name))
    untrained = " (untrained tiny preset)" if ckpt != args.ckpt else ""
    print(f"checkpoint {ckpt}{untrained}; frames from {decoded}; swam live {' '.join(live_arguments(args, ckpt))}")

    endpoint = free_endpoint()
    bridge, _ = start_bridge(ckpt, endpoint, live_arguments(args, ckpt))

    zenoh.init_log_from_env_or("error")
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    reader = ChannelReader(decoded)
    if args.ros2:
        from swam_pipeline.ros2 import Ros2Layout, Ros2Topics

        topics = Ros2Topics(Ros2Layout(args.ros2))
        listener = Ros2PlanListener(session, topics)
        frames = [r.message for r in itertools.islice(reader.messages([channels.CAMERA_IMAGE.topic]), 200)]
        measure = lambda hz, seconds: measure_ros2_rate(session, topics, frames, hz, seconds, listener)  # noqa: E731
    else:
        listener = PlanListener(session)
        measure = lambda hz, seconds: measure_rate(session, reader, hz, seconds, listener)  # noqa: E731
    time.sleep(1.0)
    try:
        measure(4.0, WARM_UP_S)  # warm-up: first plans load kernels
        rows = [measure(hz, args.seconds) for hz in args.rates]
        print(
            f"{'input':>8} {'frames':>7} {'plans':>6} {'plans/s':>8} {'dropped':>8} {'e2e median':>11} {'e2e p90':>8} "
            f"{'bridge median':>14}"
        )
        for r in rows:
            summary = {k: float("nan") if v is None else v for k, v in r.summary().items()}
            print(
                f"{r.hz:>6.0f}Hz {r.sent:>7} {len(r.plans):>6} {summary['plans_per_s']:>8.2f} {r.dropped:>8} "
                f"{summary['latency_median_s']:>10.3f}s {summary['latency_p90_s']:>7.3f}s "
                f"{summary['bridge_median_s']:>13.3f}s"
            )
        # where a plan's time went inside the bridge (the plans' time_breakdown), median of each part
        names = [name for name in PART_ORDER if any(name in r.part_medians for r in rows)]
        if names:
            print(f"{'input':>8} " + " ".join(f"{name:>9}" for name in names))
            for r in rows:
                parts = (f"{r.part_medians.get(name, float('nan')):>8.3f}s" for name in names)
                print(f"{r.hz:>6.0f}Hz " + " ".join(parts))
    finally:
        close_bridge(session, listener, bridge)
        scratch.cleanup()


if __name__ == "__main__":
    main()
