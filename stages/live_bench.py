"""swam live-bench: the run's live model planning over zenoh at a camera's rates -> <run>/live_bench.json.

Starts `swam live` in its own process, as a robot's bridge runs (on loopback, recording nothing), with the run's
live model (`swam live --run-dir`: the distilled student when val found it planning as well as its teacher, else the
checkpoint), replays the run's decoded frames with their goal at each rate and times every plan from the
moment its frame went out to the moment the plan came back. The report's time table shows the figures; `bench/
bench_live.py` prints the same measurement for any checkpoint.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import socket
import subprocess
import sys
import threading
import time

from stages.arguments import non_negative_int, positive_float
from stages.live import live_checkpoint
from stages.progress import report
from stages.run_folder import DECODED, LIVE_BENCH, fingerprint, read_run_file
from swam_pipeline.atomic import atomic_write_text
from swam_pipeline.errors import InputError
from swam_pipeline.live import zenoh_config
from swam_pipeline.live_rate import PlanListener, measure_rate
from swam_pipeline.planner import trained_spacings

NAME = "live-bench"
WARM_UP_S = 3.0  # the first plans load kernels and fill caches
ROOT = pathlib.Path(__file__).resolve().parents[1]
SWAM = [sys.executable, "-c", "import sys; from stages.cli import main; sys.exit(main())"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=pathlib.Path, required=True, help="run folder holding 01_decoded.mcap")
    parser.add_argument("--ckpt", type=pathlib.Path, help="the checkpoint to bench (default: the run's live model)")
    parser.add_argument(
        "--rates", type=positive_float, nargs="+", default=[4.0, 10.0], help="camera rates to replay at (Hz)"
    )
    parser.add_argument("--seconds", type=positive_float, default=10.0, help="seconds of frames at each rate")
    parser.add_argument("--threads", type=non_negative_int, default=0, help="the bridge's torch threads (0: default)")
    parser.add_argument("--force", action="store_true")


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def spacing_arguments(ckpt: pathlib.Path, spacing: float | None = None) -> list[str]:
    """`swam live --spacing`: a mix's checkpoint plans at the spacing given, by default the first it was trained on."""
    spacings = trained_spacings(ckpt)
    spacing = spacing if spacing is not None else (spacings[0] if len(spacings) > 1 else None)
    return ["--spacing", f"{spacing:g}"] if spacing is not None else []


def start_bridge(ckpt: pathlib.Path, endpoint: str, extra: list[str]) -> tuple[subprocess.Popen, list[str]]:
    """`swam live --ckpt ckpt --listen endpoint` with `extra`, once it says it is ready: (the process, its stderr
    lines as they come)."""
    bridge = subprocess.Popen(
        [*SWAM, "live", "--ckpt", str(ckpt), "--listen", endpoint, *extra],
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
        raise InputError(ckpt, "swam live did not start: " + " ".join(line.strip() for line in log[-3:]))
    keep_reading = lambda: log.extend(iter(bridge.stderr.readline, ""))  # noqa: E731
    threading.Thread(target=keep_reading, daemon=True).start()
    return bridge, log


def close_bridge(session, listener, bridge: subprocess.Popen) -> None:
    """The bench's plan subscription (a zenoh subscriber or a live_rate.PlanListener) and session closed, then the
    bridge stopped (its summary line is then in its log)."""
    listener.undeclare()
    session.close()
    bridge.terminate()
    bridge.wait(60)


def bench_bridge(
    ckpt: pathlib.Path, decoded: pathlib.Path, rates: list[float], seconds: float, extra: list[str]
) -> list[dict]:
    """The summary of each rate's measurement (live_rate.RateMeasurement.summary) of `swam live` on `ckpt`."""
    import zenoh

    endpoint = free_endpoint()
    bridge, log = start_bridge(ckpt, endpoint, ["--no-record", *extra])
    zenoh.init_log_from_env_or("error")
    session = zenoh.open(zenoh_config(connect=[endpoint]))
    listener = PlanListener(session)
    try:
        time.sleep(1.0)  # the subscriptions reach each other
        reader = read_run_file(decoded)
        measure_rate(session, reader, 4.0, WARM_UP_S, listener)
        return [measure_rate(session, reader, hz, seconds, listener).summary() for hz in rates]
    finally:
        close_bridge(session, listener, bridge)


def run(args: argparse.Namespace) -> int:
    ckpt, why = (args.ckpt, "given") if args.ckpt else live_checkpoint(args.run_dir)
    decoded, output = args.run_dir / DECODED, args.run_dir / LIVE_BENCH
    extra = spacing_arguments(ckpt) + (["--threads", str(args.threads)] if args.threads else [])
    settings = {"ckpt": str(ckpt.resolve()), "rates": args.rates, "seconds": args.seconds, "extra": extra}
    digest = fingerprint(NAME, settings, [decoded, ckpt / "model", ckpt / "planner.json"])
    if output.exists():
        try:
            previous = json.loads(output.read_text())
        except (OSError, ValueError):
            previous = None
        if not isinstance(previous, dict) or previous.get("stage") != NAME:
            raise InputError(output, "exists and was not written by swam live-bench: refusing to replace it")
        if previous.get("fingerprint") == digest and not args.force:
            report(NAME, f"{output} is up to date")
            return 0
    report(NAME, f"benching {ckpt} ({why}) at {', '.join(f'{r:g}' for r in args.rates)} Hz, {args.seconds:g} s each")
    rates = bench_bridge(ckpt, decoded, args.rates, args.seconds, extra)
    document = {"stage": NAME, "checkpoint": str(ckpt), "why": why, "cores": os.cpu_count(), "rates": rates}
    document["fingerprint"] = digest
    atomic_write_text(output, json.dumps(document, indent=2))
    for r in rates:
        report(
            NAME,
            f"{r['input_hz']:g} Hz: {r['plans_per_s']:.2f} plans/s, {r['dropped']} of {r['frames']} frames dropped, "
            f"latency median {r['latency_median_s']} s, p90 {r['latency_p90_s']} s",
        )
    return 0
