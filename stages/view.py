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
from typing import Callable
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
    parser.add_argument(
        "--beside",
        type=pathlib.Path,
        action="append",
        default=[],
        help="another file whose messages at FILE's stamps join it (05_plan.mcap --beside 01_decoded.mcap: the true "
        "frames beside the predicted ones)",
    )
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


def copy_messages(path: pathlib.Path, target: pathlib.Path, keep: Callable[[str, int], bool]) -> pathlib.Path:
    """A copy of the file with the messages `keep(topic, log time in ns)` accepts, their channels and schemas as they
    are, with CRCs (as every file swam writes, so its readers take it)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    target.parent.mkdir(parents=True, exist_ok=True)
    staging = target.with_name(f".{target.name}.partial")
    with path.open("rb") as source, staging.open("wb") as stream:
        writer = Writer(stream, enable_data_crcs=True)
        writer.start()
        schemas, channels = {}, {}
        for schema, channel, message in make_reader(source).iter_messages():
            if not keep(channel.topic, message.log_time):
                continue
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas.get(channel.schema_id, 0), channel.metadata
                )
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    staging.replace(target)
    return target


def _log_times(path: pathlib.Path, topics: set[str]) -> set[int]:
    from mcap.reader import make_reader

    with path.open("rb") as source:
        return {message.log_time for _, _, message in make_reader(source).iter_messages(topics=sorted(topics))}


def _convert(path: pathlib.Path, rrd: pathlib.Path, recording: str, durations: bool) -> None:
    command = [rerun_command(), "mcap", "convert", str(path), "-o", f"{rrd}.partial"]
    command += ["--application-id", recording, "--recording-id", recording]
    if durations:
        command += ["--timeline-type", "duration"]
    converted = subprocess.run(command, capture_output=True, text=True)
    if converted.returncode != 0:
        pathlib.Path(f"{rrd}.partial").unlink(missing_ok=True)
        last = (converted.stderr.strip().splitlines() or ["no message"])[-1]
        raise InputError(path, f"Rerun's MCAP loader refused it: {last}")
    pathlib.Path(f"{rrd}.partial").replace(rrd)


def write_plots(path: pathlib.Path, rrd: pathlib.Path, recording: str, durations: bool) -> pathlib.Path:
    """The PLOTTED messages' numbers as Rerun scalars under /plots, in the file's recording and timeline."""
    import rerun as rr

    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.viewer import PLOTTED, TIMELINE, plotted_series

    reader = ChannelReader(path)
    topics = [topic for topic in reader.topics() if topic in PLOTTED]
    stream = rr.RecordingStream(application_id=recording, recording_id=recording)
    partial = rrd.with_name(f".{rrd.name}.partial")
    stream.save(str(partial))
    for record in reader.messages(topics):
        if durations:
            stream.set_time(TIMELINE, duration=record.log_time_ns * 1e-9)
        else:
            stream.set_time(TIMELINE, timestamp=np.datetime64(record.log_time_ns, "ns"))
        topic = record.channel.topic
        for name, value in plotted_series(topic, record.message).items():
            stream.log(f"/plots/{PLOTTED[topic]}/{name}", rr.Scalars(value))
    stream.flush()
    stream.disconnect()
    partial.replace(rrd)
    return rrd


def prepare(
    path: pathlib.Path, out: pathlib.Path, beside: list[pathlib.Path] = ()
) -> tuple[list[pathlib.Path], pathlib.Path, object]:
    """FILE.rrd (Rerun's conversion; with `beside`, their messages at FILE's stamps in one recording with it, e.g. the
    true frames beside the predicted ones) and FILE.rbl (the blueprint) in `out`, and the layout they hold."""
    from swam_pipeline.viewer import blueprint, layout

    topics, start = file_channels(path)
    durations = start is not None and start < EPOCH_STAMPS_FROM_NS
    out.mkdir(parents=True, exist_ok=True)
    rrds = [out / f"{path.stem}.rrd"]
    _convert(path, rrds[0], path.stem, durations)
    samples = depth_samples(path, topics)
    if beside:
        from swam_pipeline.viewer import IMAGE_SCHEMAS

        # the other files' images at the stamps of this file's images (a predicted frame's is the true frame's)
        stamps = _log_times(path, {t for t, schema in topics.items() if schema in IMAGE_SCHEMAS})
        for other in beside:
            images = {t for t, schema in file_channels(other)[0].items() if schema in IMAGE_SCHEMAS}
            keep = lambda topic, stamp: topic in images and stamp in stamps  # noqa: E731
            picked = copy_messages(other, out / "beside" / other.name, keep)
            other_topics, _ = file_channels(picked)
            topics = {**other_topics, **topics}
            samples |= depth_samples(picked, other_topics)
            rrds.append(out / f"{path.stem}+{other.stem}.rrd")
            _convert(picked, rrds[-1], path.stem, durations)
    plan = layout(topics, samples)
    if plan.plots:
        rrds.append(write_plots(path, out / f"{path.stem}+plots.rrd", path.stem, durations))
    rbl = out / f"{path.stem}.rbl"
    staging = out / f".{path.stem}.partial.rbl"
    blueprint(plan).save(path.stem, str(staging))
    staging.replace(rbl)
    return rrds, rbl, plan


def run(args: argparse.Namespace) -> int:
    if not args.file.is_file():
        raise InputError(args.file, "not found")
    out = args.out or args.file.parent / "viewer"
    for other in args.beside:
        if not other.is_file():
            raise InputError(other, "not found")
    rrds, rbl, plan = prepare(args.file, out, args.beside)
    report(NAME, f"wrote {', '.join(map(str, rrds))} and {rbl}: panels {', '.join(plan.panels) or 'none'}")
    if args.prepare_only:
        return 0
    command = [rerun_command(), *map(str, rrds), str(rbl)]
    if args.web:
        command[1:1] = ["--serve-web", "--web-viewer-port", str(args.web_viewer_port), "--port", str(args.port)]
        report(NAME, f"open http://127.0.0.1:{args.web_viewer_port} (Ctrl-C stops the viewer)")
    return subprocess.run(command).returncode
