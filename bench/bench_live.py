"""Live planning over zenoh: end-to-end latency, sustained plans per second, frames dropped.

    python bench/bench_live.py [--ckpt runs/synthetic_mix/ckpt] [--decoded runs/synthetic_mix/01_decoded.mcap]
        [--spacing M] [--seconds 20]
    python bench/bench_live.py --ckpt runs/synthetic_mix/ckpt_distilled      # a `swam distill` student

Starts `swam live` in its own process on loopback, replays camera frames (with their goal and
depth) at 4, 10 and 30 Hz from this process, and times each plan from the moment its camera
frame was published to the moment the plan arrived back. Without a trained checkpoint it builds
the tiny preset untrained (planning time does not depend on the weights) and renders the micro
world. A checkpoint trained on a mix of waypoint spacings (the default run's) plans at `--spacing`, by
default the first it was trained on (the outdoor style's, whose frames the replay starts with); `--steps N` samples
in N steps (what a distilled student costs). Targets (tiny, 2 cores): at
least 2 plans/s sustained; a student: at least 10 plans/s with p90 latency under 0.15 s at 10 Hz.
"""

from __future__ import annotations

import swam_pipeline  # noqa: F401  (first: it sets OpenMP passive waiting before torch loads)

import argparse
import json
import os
import pathlib
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import zenoh

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402
from swam_pipeline import channels  # noqa: E402
from swam_pipeline.live import ReplayOptions, replay, zenoh_config  # noqa: E402
from swam_pipeline.mcap_io import ChannelReader, from_timestamp  # noqa: E402
from swam_pipeline.proto.swam.plan_pb2 import Plan  # noqa: E402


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


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def measure(session, reader, hz: float, seconds: float, received: list, sent_at: dict) -> dict:
    received.clear()
    stop = threading.Event()
    timer = threading.Timer(seconds, stop.set)
    timer.start()
    began = time.perf_counter()
    sent = replay(
        session,
        reader,
        ReplayOptions(hz=hz, loops=1000),
        stop,
        on_frame=lambda stamp, at: sent_at.__setitem__(stamp, at),
    )
    elapsed = time.perf_counter() - began
    time.sleep(1.0)  # the last plan in flight
    timer.cancel()
    plans = list(received)
    latencies = [arrived - sent_at[stamp] for stamp, arrived, _, _, _ in plans if stamp in sent_at]
    dropped = plans[-1][3] - plans[0][3] if len(plans) > 1 else 0
    parts: dict[str, list[float]] = {}
    for _, _, _, _, breakdown in plans:
        for name, value in breakdown.items():
            parts.setdefault(name, []).append(value)
    return {
        "hz": hz,
        "sent": sent,
        "plans": len(plans),
        "seconds": elapsed,
        "plans_per_s": len(plans) / elapsed,
        "dropped": dropped,
        "latency": latencies,
        "bridge_latency": [p[2] for p in plans],
        "parts": {name: statistics.median(values) for name, values in parts.items()},
    }


# The parts of a plan's time in the bridge (swam_pipeline.live), in the order they come.
PART_ORDER = ["receive", "queue", "depth", "encode", "denoise", "vgar", "decode"]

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
    return parser.parse_args(argv)


def spacing_arguments(spacing: float | None, ckpt: pathlib.Path) -> list[str]:
    """`swam live --spacing`: a mix's checkpoint needs the spacing it plans at (default: the checkpoint's first)."""
    from swam_pipeline.planner import trained_spacings

    spacings = trained_spacings(ckpt)
    spacing = spacing if spacing is not None else (spacings[0] if len(spacings) > 1 else None)
    return ["--spacing", f"{spacing:g}"] if spacing is not None else []


def start_bridge(ckpt: pathlib.Path, endpoint: str, extra: list[str]):
    """`swam live --ckpt ckpt --listen endpoint` with `extra`, once it says it is ready: (the process, its stderr
    lines as they come)."""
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
            *extra,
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
    return bridge, log


def close_bridge(session, subscriber, bridge) -> None:
    """The bench's zenoh session closed and the bridge stopped (its summary line is then in its log)."""
    subscriber.undeclare()
    session.close()
    bridge.terminate()
    bridge.wait(60)


def live_arguments(args: argparse.Namespace, ckpt: pathlib.Path) -> list[str]:
    """`swam live`'s options beyond --ckpt and --listen."""
    return [
        "--no-record",
        *spacing_arguments(args.spacing, ckpt),
        *(["--steps", str(args.steps)] if args.steps else []),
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
    received: list = []
    sent_at: dict[int, float] = {}

    def on_plan(sample) -> None:
        plan = Plan.FromString(sample.payload.to_bytes())
        received.append(
            (
                from_timestamp(plan.source_stamp),
                time.perf_counter(),
                plan.planning_latency_s,
                plan.frames_dropped,
                {part.name: part.seconds for part in plan.time_breakdown},
            )
        )

    subscriber = session.declare_subscriber(channels.zenoh_key(channels.PLAN), on_plan)
    time.sleep(1.0)
    reader = ChannelReader(decoded)
    try:
        measure(session, reader, 4.0, 3.0, received, sent_at)  # warm-up: first plans load kernels
        rows = []
        print(
            f"{'input':>8} {'frames':>7} {'plans':>6} {'plans/s':>8} {'dropped':>8} {'e2e median':>11} {'e2e p90':>8} "
            f"{'bridge median':>14}"
        )
        for hz in args.rates:
            r = measure(session, reader, hz, args.seconds, received, sent_at)
            latency = sorted(r["latency"])
            p90 = latency[int(0.9 * (len(latency) - 1))] if latency else float("nan")
            print(
                f"{hz:>6.0f}Hz {r['sent']:>7} {r['plans']:>6} {r['plans_per_s']:>8.2f} {r['dropped']:>8} "
                f"{statistics.median(latency) if latency else float('nan'):>10.3f}s {p90:>7.3f}s "
                f"{statistics.median(r['bridge_latency']):>13.3f}s"
            )
            rows.append((hz, r))
        # where a plan's time went inside the bridge (the plans' time_breakdown), median of each part
        names = sorted({name for _, r in rows for name in r["parts"]}, key=PART_ORDER.index)
        print(f"{'input':>8} " + " ".join(f"{name:>9}" for name in names))
        for hz, r in rows:
            print(f"{hz:>6.0f}Hz " + " ".join(f"{r['parts'].get(name, float('nan')):>8.3f}s" for name in names))
    finally:
        close_bridge(session, subscriber, bridge)
        scratch.cleanup()


if __name__ == "__main__":
    main()
