"""Reading and writing protobuf-typed MCAP channels.

The writer never leaves a half-written file: it writes to a temporary file beside the target,
and only a complete, indexed file is renamed into place. The reader streams messages by topic
and time from one file or from several part files as if they were one, and groups them by
episode.
"""

from __future__ import annotations

import glob
import heapq
import os
import pathlib
import re
from dataclasses import dataclass
from typing import Iterable, Iterator

from google.protobuf.message import DecodeError, Message
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_protobuf.writer import Writer

from swam_pipeline import channels
from swam_pipeline.channels import Channel
from swam_pipeline.errors import InputError

NS_PER_S = 1_000_000_000
TEMP_MARK = ".tmp-"


def to_timestamp(time_ns: int) -> Timestamp:
    return Timestamp(seconds=time_ns // NS_PER_S, nanos=time_ns % NS_PER_S)


def from_timestamp(stamp: Timestamp) -> int:
    return stamp.seconds * NS_PER_S + stamp.nanos


def seconds_to_ns(seconds: float) -> int:
    return int(round(seconds * NS_PER_S))


class ChannelWriter:
    """Writes registered channels to `path` atomically; use as a context manager.

    On an exception inside the `with` block the temporary file is removed and `path` is left as
    it was (absent, or the previous complete file).
    """

    def __init__(self, path: str | os.PathLike, chunk_size: int = 4 * 1024 * 1024):
        self.path = pathlib.Path(path)
        self._chunk_size = chunk_size
        self._temp_path = self.path.with_name(f".{self.path.name}{TEMP_MARK}{os.getpid()}")
        self._file = None
        self._writer: Writer | None = None
        self.counts: dict[str, int] = {}

    def __enter__(self) -> "ChannelWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for stale in self.path.parent.glob(f".{glob.escape(self.path.name)}{TEMP_MARK}*"):
            stale.unlink(missing_ok=True)
        self._file = open(self._temp_path, "wb")
        self._writer = Writer(self._file, chunk_size=self._chunk_size, compression=CompressionType.ZSTD)
        return self

    def write(self, channel: Channel, message: Message, log_time_ns: int) -> None:
        if not isinstance(message, channel.message_type):
            raise TypeError(f"{channel.topic} carries {channel.schema_name}, not {type(message).DESCRIPTOR.full_name}")
        self._writer.write_message(channel.topic, message, log_time=log_time_ns, publish_time=log_time_ns)
        self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
        finally:
            self._file.close()
            if exc_type is None:
                os.replace(self._temp_path, self.path)
            else:
                self._temp_path.unlink(missing_ok=True)


@dataclass(frozen=True)
class Record:
    channel: Channel
    message: Message
    log_time_ns: int


def part_path(path: str | os.PathLike, shard: int, num_shards: int) -> pathlib.Path:
    """Where shard `shard` of `num_shards` writes its part of `path`."""
    path = pathlib.Path(path)
    return path.with_name(f"{path.stem}.part-{shard}-of-{num_shards}{path.suffix}")


_PART = re.compile(r"\.part-(\d+)-of-(\d+)$")


def part_files(path: str | os.PathLike) -> list[pathlib.Path]:
    """The file itself, or the complete set of part files written in its place by shards."""
    path = pathlib.Path(path)
    if path.exists():
        return [path]
    parts: dict[int, set[int]] = {}
    for candidate in path.parent.glob(f"{glob.escape(path.stem)}.part-*-of-*{path.suffix}"):
        match = _PART.search(candidate.name[: -len(path.suffix)] if path.suffix else candidate.name)
        if match:
            parts.setdefault(int(match.group(2)), set()).add(int(match.group(1)))
    if not parts:
        raise InputError(path, "no such file (nor part files of it)")
    num_shards = max(parts)
    missing = sorted(set(range(num_shards)) - parts[num_shards])
    if len(parts) > 1 or missing:
        raise InputError(path, f"incomplete part files: shards {missing} of {num_shards} are missing" if missing else f"part files of different shard counts {sorted(parts)}")
    return [part_path(path, k, num_shards) for k in range(num_shards)]


class ChannelReader:
    """Reads registered channels from an MCAP file or from its part files as one stream."""

    def __init__(self, path: str | os.PathLike | Iterable[str | os.PathLike]):
        if isinstance(path, (str, os.PathLike)):
            self.paths = part_files(path)
        else:
            self.paths = [pathlib.Path(p) for p in path]
        for p in self.paths:
            self._summary(p)  # fail early, with the file's name, on a file that is not MCAP

    def _summary(self, path: pathlib.Path):
        try:
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
        except (McapError, OSError, ValueError, EOFError) as error:
            raise InputError(path, f"not a readable MCAP file ({error})") from None
        if summary is None:
            raise InputError(path, "MCAP file has no summary section (was it written completely?)")
        return summary

    def topics(self) -> dict[str, int]:
        """Message count per topic, over all files."""
        counts: dict[str, int] = {}
        for path in self.paths:
            summary = self._summary(path)
            for channel_id, channel in summary.channels.items():
                counts[channel.topic] = counts.get(channel.topic, 0) + summary.statistics.channel_message_counts.get(channel_id, 0)
        return counts

    def metadata(self, name: str) -> dict[str, str] | None:
        """The first metadata record called `name`, from the first file that has one."""
        for path in self.paths:
            with open(path, "rb") as f:
                for record in make_reader(f).iter_metadata():
                    if record.name == name:
                        return dict(record.metadata)
        return None

    def _iter_file(self, path: pathlib.Path, topics, start_ns, end_ns) -> Iterator[Record]:
        with open(path, "rb") as f:
            reader = make_reader(f)
            try:
                for schema, mcap_channel, message in reader.iter_messages(topics=topics, starting_at=start_ns, ending_at=end_ns, log_time_order=True):
                    channel = channels.REGISTRY.get(mcap_channel.topic)
                    where = f"{path} {mcap_channel.topic} at {message.log_time} ns"
                    if channel is None:
                        raise InputError(where, "unknown channel (not in swam_pipeline.channels)")
                    if schema is None or schema.name != channel.schema_name:
                        raise InputError(where, f"schema {schema.name if schema else None!r}, expected {channel.schema_name}")
                    try:
                        decoded = channel.message_type.FromString(message.data)
                    except DecodeError as error:
                        raise InputError(where, f"cannot decode {channel.schema_name}: {error}") from None
                    yield Record(channel, decoded, message.log_time)
            except McapError as error:
                raise InputError(path, f"corrupt MCAP data ({error})") from None

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None) -> Iterator[Record]:
        """Messages of `topics` (all when None) with start_ns <= log time <= end_ns, in log-time order."""
        topic_list = None if topics is None else list(topics)
        streams = [self._iter_file(p, topic_list, start_ns, end_ns) for p in self.paths]
        if len(streams) == 1:
            return streams[0]
        return heapq.merge(*streams, key=lambda record: record.log_time_ns)

    def episodes(self) -> list:
        return [record.message for record in self.messages([channels.EPISODE.topic])]

    def iter_episodes(self, topics: Iterable[str], episodes: Iterable | None = None) -> Iterator[tuple[object, dict[str, list[Record]]]]:
        """(episode, {topic: records}) for every episode (or those given), streaming one episode at a time."""
        topic_list = list(topics)
        for episode in self.episodes() if episodes is None else episodes:
            grouped: dict[str, list[Record]] = {topic: [] for topic in topic_list}
            start, end = from_timestamp(episode.start), from_timestamp(episode.end)
            for record in self.messages(topic_list, start, end):
                grouped[record.channel.topic].append(record)
            yield episode, grouped
