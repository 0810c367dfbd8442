"""swam view: open a run's MCAP file in Rerun with a layout for its channels (swam_pipeline.viewer).

    swam view runs/synthetic_mix/05_plan.mcap            # Rerun's native viewer
    swam view runs/synthetic_mix/01_decoded.mcap --web   # its web viewer, for a browser: prints the address

The file is converted by Rerun's own MCAP loader into FILE.rrd beside a blueprint FILE.rbl, in --out (default:
<the file's folder>/viewer/). Stamps that start before 1973 (the synthetic world's, from zero) become durations, so
the timeline reads +00:00:12 instead of a date in 1970. Requires the viewer extra: pip install 'swam-pipeline[viewer]'.
"""

from __future__ import annotations

import argparse
import pathlib
import shutil
import subprocess
import sys

import numpy as np

from stages.progress import report
from swam_pipeline.errors import InputError, MissingResourceError

NAME = "view"
# Stamps before this (ns, 1973-03-03) are offsets from the start of a recording, not wall-clock times.
EPOCH_STAMPS_FROM_NS = 10**17
DEPTH_SAMPLES = 32


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=pathlib.Path, help="an MCAP file a stage wrote")
    parser.add_argument("--out", type=pathlib.Path, help="folder for FILE.rrd and FILE.rbl (default: <folder>/viewer)")
    parser.add_argument(
        "--web", action="store_true", help="serve Rerun's web viewer instead of opening the native one"
    )
    parser.add_argument("--web-viewer-port", type=int, default=9090)
    parser.add_argument("--port", type=int, default=9876, help="the web viewer's data port")
    parser.add_argument("--prepare-only", action="store_true", help="write FILE.rrd and FILE.rbl, open nothing")


def rerun_command() -> str:
    beside = pathlib.Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.is_file() else shutil.which("rerun")
    if found is None:
        raise MissingResourceError(
            "Rerun's viewer is not installed: pip install 'swam-pipeline[viewer]' (rerun-sdk) into this environment"
        )
    return found


def file_channels(path: pathlib.Path) -> tuple[dict[str, str], int | None]:
    """({topic: schema name} of every channel, the first message's log time) from the file's summary."""
    from mcap.reader import make_reader

    try:
        with path.open("rb") as stream:
            summary = make_reader(stream).get_summary()
    except OSError as error:
        raise InputError(path, f"cannot be read ({error.strerror or error})") from None
    except Exception as error:  # the mcap library raises its own types for a damaged file
        raise InputError(path, f"not a readable MCAP file ({type(error).__name__}: {error})") from None
    if summary is None or not summary.channels:
        raise InputError(path, "has no summary with channels (an unfinished recording?)")
    topics = {
        channel.topic: summary.schemas[channel.schema_id].name if channel.schema_id in summary.schemas else ""
        for channel in summary.channels.values()
    }
    start = summary.statistics.message_start_time if summary.statistics else None
    return topics, start


def depth_samples(path: pathlib.Path, topics: dict[str, str]) -> dict[str, np.ndarray]:
    """The values of the first DEPTH_SAMPLES messages of each metric depth channel (32FC1)."""
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.viewer import METRIC_DEPTH

    samples = {}
    reader = ChannelReader(path)
    for topic in sorted(set(topics) & METRIC_DEPTH):
        values = []
        for record in reader.messages([topic]):
            values.append(np.frombuffer(record.message.data, np.float32))
            if len(values) >= DEPTH_SAMPLES:
                break
        samples[topic] = np.concatenate(values) if values else np.array([], np.float32)
    return samples


def prepare(path: pathlib.Path, out: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path, object]:
    """FILE.rrd (Rerun's conversion) and FILE.rbl (its blueprint) in `out`, and the layout they hold."""
    from swam_pipeline.viewer import blueprint, layout

    topics, start = file_channels(path)
    plan = layout(topics, depth_samples(path, topics))
    out.mkdir(parents=True, exist_ok=True)
    rrd, rbl = out / f"{path.stem}.rrd", out / f"{path.stem}.rbl"
    command = [rerun_command(), "mcap", "convert", str(path), "-o", f"{rrd}.partial", "--application-id", path.stem]
    if start is not None and start < EPOCH_STAMPS_FROM_NS:
        command += ["--timeline-type", "duration"]
    converted = subprocess.run(command, capture_output=True, text=True)
    if converted.returncode != 0:
        pathlib.Path(f"{rrd}.partial").unlink(missing_ok=True)
        last = (converted.stderr.strip().splitlines() or ["no message"])[-1]
        raise InputError(path, f"Rerun's MCAP loader refused it: {last}")
    pathlib.Path(f"{rrd}.partial").replace(rrd)
    staging = out / f".{path.stem}.partial.rbl"
    blueprint(plan).save(path.stem, str(staging))
    staging.replace(rbl)
    return rrd, rbl, plan


def run(args: argparse.Namespace) -> int:
    if not args.file.is_file():
        raise InputError(args.file, "not found")
    out = args.out or args.file.parent / "viewer"
    rrd, rbl, plan = prepare(args.file, out)
    report(NAME, f"wrote {rrd} and {rbl}: panels {', '.join(plan.panels) or 'none'}")
    if args.prepare_only:
        return 0
    command = [rerun_command(), str(rrd), str(rbl)]
    if args.web:
        command[1:1] = ["--serve-web", "--web-viewer-port", str(args.web_viewer_port), "--port", str(args.port)]
        report(NAME, f"open http://127.0.0.1:{args.web_viewer_port} (Ctrl-C stops the viewer)")
    return subprocess.run(command).returncode
