"""Reading and writing protobuf-typed MCAP channels.

The writer never leaves a half-written file: it writes to a temporary file beside the target,
and only a complete, indexed file is renamed into place. The reader streams messages by topic
and time from one file or from several part files as if they were one, and groups them by
episode.

Nothing corrupt is read as if it were whole: the writer stores the CRCs of the data section,
every chunk and the summary; the reader checks the summary's and the data section's once per file
(`verify_file`), every chunk's as it reads it, and on a full read of a topic the message count
against the summary's. Any mismatch is an InputError naming the file.
"""

from __future__ import annotations

import contextlib
import glob
import heapq
import os
import pathlib
import re
import struct
import zlib
from dataclasses import dataclass
from typing import Iterable, Iterator

from google.protobuf.message import DecodeError, Message
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.reader import SeekingReader
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema

from swam_pipeline import __version__, channels
from swam_pipeline.atomic import OUTPUT_ERRNOS, STAGING, output_lock
from swam_pipeline.channels import Channel
from swam_pipeline.errors import InputError

NS_PER_S = 1_000_000_000
TEMP_MARK = STAGING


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
        self._writer: McapWriter | None = None
        self._channel_ids: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> "ChannelWriter":
        # a second writer of this path would remove this one's temporary file as stale: refused while it writes
        self._lock = output_lock(self.path)
        self._lock.__enter__()
        try:
            for stale in self.path.parent.glob(f".{glob.escape(self.path.name)}{TEMP_MARK}*"):
                stale.unlink(missing_ok=True)
            self._file = open(self._temp_path, "wb")
        except OSError as error:
            self._lock.__exit__(None, None, None)
            raise InputError(self.path.parent, f"cannot write here ({error.strerror})") from None
        self._writer = McapWriter(
            self._file,
            chunk_size=self._chunk_size,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile="", library=f"swam-pipeline {__version__}")
        return self

    def write(self, channel: Channel, message: Message, log_time_ns: int) -> None:
        if not isinstance(message, channel.message_type):
            raise TypeError(f"{channel.topic} carries {channel.schema_name}, not {type(message).DESCRIPTOR.full_name}")
        self.write_raw(channel, message.SerializeToString(), log_time_ns)

    def write_raw(self, channel: Channel, data: bytes, log_time_ns: int) -> None:
        """A registered channel's message as it was serialized (a part file's, merged): no decoding, no re-encoding."""
        channel_id = self._channel_ids.get(channel.topic)
        if channel_id is None:
            schema_id = register_schema(self._writer, channel.message_type)
            channel_id = self._channel_ids[channel.topic] = self._writer.register_channel(
                channel.topic, MessageEncoding.Protobuf, schema_id
            )
        self._writer.add_message(channel_id, log_time=log_time_ns, data=data, publish_time=log_time_ns)
        self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1

    def write_foreign(
        self, topic: str, schema: tuple[str, str, bytes], message_encoding: str, data: bytes, log_time_ns: int
    ) -> None:
        """A message of a channel outside the registry, kept as it came (a ROS 2 robot's CDR, with its `ros2msg`
        schema): `schema` is (name, encoding, data)."""
        if topic in channels.REGISTRY:
            raise ValueError(f"{topic} is a registered channel: write() it")
        name, encoding, schema_data = schema
        key = f"{topic}\0{name}"  # a topic may carry several types (a ROS camera's CompressedImage and Image)
        channel_id = self._channel_ids.get(key)
        if channel_id is None:
            schema_id = self._writer.register_schema(name=name, encoding=encoding, data=schema_data)
            channel_id = self._channel_ids[key] = self._writer.register_channel(topic, message_encoding, schema_id)
        self._writer.add_message(channel_id, log_time=log_time_ns, data=data, publish_time=log_time_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._writer.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
                self._file.close()
                os.replace(self._temp_path, self.path)
        except OSError as error:
            raise InputError(self.path, f"cannot write ({error.strerror})") from None
        finally:
            self._file.close()
            self._temp_path.unlink(missing_ok=True)  # gone already once renamed into place
            self._lock.__exit__(None, None, None)
        if isinstance(exc, OSError) and exc.errno in OUTPUT_ERRNOS:
            raise InputError(self.path, f"cannot write ({exc.strerror})") from None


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
        raise InputError(
            path,
            f"incomplete part files: shards {missing} of {num_shards} are missing"
            if missing
            else f"part files of different shard counts {sorted(parts)}",
        )
    return [part_path(path, k, num_shards) for k in range(num_shards)]


class ChannelReader:
    """Reads registered channels from an MCAP file or from its part files as one stream."""

    def __init__(self, path: str | os.PathLike | Iterable[str | os.PathLike]):
        if isinstance(path, (str, os.PathLike)):
            self.source = pathlib.Path(path)
            self.paths = part_files(path)
        else:
            self.paths = [pathlib.Path(p) for p in path]
            self.source = self.paths[0]
        self._verified = {p: verify_file(p) for p in self.paths}

    def identity(self) -> list[dict]:
        """What tells these files from any other version of them: each one's name, size and data-section CRC (what a
        store derived from them records, to know when it is stale)."""
        return [{"name": p.name, "size": v.size, "data_crc": v.data_crc} for p, v in self._verified.items()]

    def require_crcs(self) -> None:
        """InputError naming the first file whose writer stored no CRCs: damage to it cannot be told from data, so
        no stage (nor a replay) reads it."""
        unchecked = self.files_without_crcs()
        if unchecked:
            raise InputError(
                unchecked[0],
                "has no CRCs, so damage to it cannot be told from data: every file swam writes has them (write it "
                "again with the stage that wrote it)",
            )

    def files_without_crcs(self) -> list[pathlib.Path]:
        """The files whose writer stored no data-section or summary CRC (valid MCAP, but never this project's own:
        damage to them cannot be told from data)."""
        return [p for p, v in self._verified.items() if not (v.data_crc_checked and v.summary_crc_checked)]

    def topics(self) -> dict[str, int]:
        """Message count per topic, over all files."""
        counts: dict[str, int] = {}
        for verified in self._verified.values():
            for topic, count in _message_counts(verified.summary).items():
                counts[topic] = counts.get(topic, 0) + count
        return counts

    def metadata(self, name: str) -> dict[str, str] | None:
        """The first metadata record called `name`, from the first file that has one."""
        for path in self.paths:
            with _as_input_error(path, "corrupt metadata"), open(path, "rb") as f:
                for record in _seeking_reader(f, self._verified[path]).iter_metadata():
                    if record.name == name:
                        return dict(record.metadata)
        return None

    def metadata_records(self) -> list[tuple[str, dict[str, str], bool]]:
        """Every metadata record of the first file, in order: (name, data, whether it comes before the first chunk of
        messages: a stage writes such records before its messages, the others after them)."""
        path = self.paths[0]
        verified = self._verified[path]
        first_chunk = min((c.chunk_start_offset for c in verified.summary.chunk_indexes), default=None)
        offsets = [index.offset for index in verified.summary.metadata_indexes]
        with _as_input_error(path, "corrupt metadata"), open(path, "rb") as f:
            records = list(_seeking_reader(f, verified).iter_metadata())
        return [
            (record.name, dict(record.metadata), first_chunk is None or offset < first_chunk)
            for record, offset in zip(records, offsets)
        ]

    def _iter_file(
        self, path: pathlib.Path, topics, start_ns, end_ns, raw: bool = False, file_order: bool = False
    ) -> Iterator[Record]:
        verified = self._verified[path]
        whole = start_ns is None and end_ns is None
        counts: dict[str, int] = {}
        with _as_input_error(path, "corrupt MCAP data"), open(path, "rb") as f:
            for schema, mcap_channel, message in _seeking_reader(f, verified).iter_messages(
                topics=topics, starting_at=start_ns, ending_at=end_ns, log_time_order=not file_order
            ):
                channel = channels.REGISTRY.get(mcap_channel.topic)
                where = f"{path} {mcap_channel.topic} at {message.log_time} ns"
                if channel is None and topics is None and mcap_channel.message_encoding != MessageEncoding.Protobuf:
                    # a foreign channel kept as it came (write_foreign): counted, not decoded
                    counts[mcap_channel.topic] = counts.get(mcap_channel.topic, 0) + 1
                    continue
                if channel is None:
                    raise InputError(where, "unknown channel (not in swam_pipeline.channels)")
                if schema is None or schema.name != channel.schema_name:
                    raise InputError(
                        where, f"schema {schema.name if schema else None!r}, expected {channel.schema_name}"
                    )
                if raw:
                    decoded = message.data
                else:
                    try:
                        decoded = channel.message_type.FromString(message.data)
                    except DecodeError as error:
                        raise InputError(where, f"cannot decode {channel.schema_name}: {error}") from None
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                yield Record(channel, decoded, message.log_time)
        if whole:
            expected = _message_counts(verified.summary)
            for topic in expected if topics is None else topics:
                if counts.get(topic, 0) != expected.get(topic, 0):
                    raise InputError(
                        path,
                        f"{topic}: read {counts.get(topic, 0)} messages, the file's summary counts "
                        f"{expected.get(topic, 0)} (corrupt file)",
                    )

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
        raw: bool = False,
    ) -> Iterator[Record]:
        """Messages of `topics` (all when None) with start_ns <= log time <= end_ns, in log-time order (messages of
        one time in file order, and the files' in the order given); with `raw`, each Record's message is its
        serialized bytes."""
        topic_list = None if topics is None else list(topics)
        streams = [self._iter_file(p, topic_list, start_ns, end_ns, raw) for p in self.paths]
        if len(streams) == 1:
            return streams[0]
        return heapq.merge(*streams, key=lambda record: record.log_time_ns)

    def episodes(self) -> list:
        """The /episode messages, read once per version of the files in a process (every chunk that holds one is
        read: an episode of small frames shares its chunk with the next episodes')."""
        key = tuple(_file_key(path) for path in self.paths)
        if key not in _episodes:
            _episodes[key] = [record.message.SerializeToString() for record in self.messages([channels.EPISODE.topic])]
        return [channels.EPISODE.message_type.FromString(data) for data in _episodes[key]]

    def iter_episodes(
        self, topics: Iterable[str], episodes: Iterable | None = None
    ) -> Iterator[tuple[object, dict[str, list[Record]]]]:
        """(episode, {topic: records}) for every episode (or those given), streaming one episode at a time.

        Episodes that follow one another closely in time are read in one pass: the MCAP reader parses every record
        of each chunk a query touches, and one query per episode parsed a chunk of small frames once for each of the
        many episodes it holds."""
        topic_list = list(topics)
        spans = [
            (episode, from_timestamp(episode.start), from_timestamp(episode.end))
            for episode in (self.episodes() if episodes is None else episodes)
        ]
        for run in _time_runs(spans):
            position, grouped = 0, {topic: [] for topic in topic_list}
            for record in self.messages(topic_list, run[0][1], run[-1][2]):
                while record.log_time_ns > run[position][2]:
                    yield run[position][0], grouped
                    position, grouped = position + 1, {topic: [] for topic in topic_list}
                if record.log_time_ns >= run[position][1]:
                    grouped[record.channel.topic].append(record)
            for episode, _, _ in run[position:]:
                yield episode, grouped
                grouped = {topic: [] for topic in topic_list}


def merge_files(
    sources: list[str | os.PathLike],
    path: str | os.PathLike,
    metadata: list[tuple[str, dict, bool]] = (),
    blocks: list[tuple[int, int, int]] | None = None,
) -> dict[str, int]:
    """The registered channels' messages of `sources` as one file at `path`, each as it was serialized; `metadata`:
    (name, data, before the messages) records. The counts written, by topic.

    Without `blocks` the messages go in log-time order (the sources' order at equal times). With `blocks`, (source,
    start_ns, end_ns) in the order to write them: each block is its source's next messages in file order whose log
    times lie in [start_ns, end_ns] (an episode of a part written episode by episode), so that parts written by shards
    merge into the file one writer would have written; a message left over is an InputError."""
    reader = ChannelReader(sources)
    with ChannelWriter(path) as writer:
        for name, data, at_start in metadata:
            if at_start:
                writer.add_metadata(name, data)
        for record in reader.messages(raw=True) if blocks is None else _in_blocks(reader, blocks):
            writer.write_raw(record.channel, record.message, record.log_time_ns)
        for name, data, at_start in metadata:
            if not at_start:
                writer.add_metadata(name, data)
    return dict(writer.counts)


def _in_blocks(reader: ChannelReader, blocks: list[tuple[int, int, int]]) -> Iterator[Record]:
    streams = [reader._iter_file(p, None, None, None, raw=True, file_order=True) for p in reader.paths]
    pending: list[Record | None] = [next(stream, None) for stream in streams]
    for source, start_ns, end_ns in blocks:
        while pending[source] is not None and start_ns <= pending[source].log_time_ns <= end_ns:
            yield pending[source]
            pending[source] = next(streams[source], None)
    for source, record in enumerate(pending):
        if record is not None:
            raise InputError(
                reader.paths[source], f"a message at {record.log_time_ns} ns lies outside the blocks it is merged by"
            )


def _time_runs(spans: list[tuple]) -> list[list[tuple]]:
    """(episode, start_ns, end_ns) in their order, cut into runs each read in one query: within a run every episode
    starts after the one before it ends, and the gap is at most the longer of the two (a run never spans much that was
    not asked for)."""
    runs: list[list[tuple]] = []
    for span in spans:
        _, start, end = span
        if runs:
            _, last_start, last_end = runs[-1][-1]
            if last_end < start and start - last_end <= max(last_end - last_start, end - start):
                runs[-1].append(span)
                continue
        runs.append([span])
    return runs


def _message_counts(summary) -> dict[str, int]:
    counts: dict[str, int] = {}
    for channel_id, channel in summary.channels.items():
        counts[channel.topic] = counts.get(channel.topic, 0) + summary.statistics.channel_message_counts.get(
            channel_id, 0
        )
    return counts


@contextlib.contextmanager
def _as_input_error(path: pathlib.Path, what: str):
    """Whatever a damaged file makes the MCAP library or zstd raise becomes one InputError naming the file."""
    try:
        yield
    except InputError:
        raise
    except Exception as error:  # noqa: BLE001 - struct.error, zstd's, CRC and record errors: all mean a damaged file
        detail = (
            error.strerror if isinstance(error, OSError) and error.strerror else (str(error) or type(error).__name__)
        )
        raise InputError(path, f"{what} ({detail})") from None


@dataclass(frozen=True)
class VerifiedFile:
    """What verify_file found: the file's summary, and whether its whole data section was checked against its CRC
    (then a read need not check each chunk's CRC again)."""

    summary: object
    data_crc_checked: bool
    summary_crc_checked: bool = False
    size: int = 0
    data_crc: int = 0  # the data section's CRC-32 as its writer stored it (0: none)


def _seeking_reader(stream, verified: VerifiedFile) -> SeekingReader:
    reader = SeekingReader(stream, validate_crcs=not verified.data_crc_checked)
    reader._summary = verified.summary  # verified once by verify_file: not parsed again on every read
    return reader


# MCAP's footer record: opcode, length, summary_start, summary_offset_start, summary_crc; then the magic.
_FOOTER = struct.Struct("<BQQQI")
_MAGIC = b"\x89MCAP0\r\n"
_DATA_END_SIZE = 1 + 8 + 4
_DATA_END_OPCODE = 0x0F
_verified: dict[tuple, VerifiedFile] = {}
_episodes: dict[tuple, list[bytes]] = {}


def _file_key(path: pathlib.Path) -> tuple:
    """What tells one version of a file from another in this process: its path, size, modification time and inode."""
    stat = path.stat()
    return (str(path.resolve()), stat.st_size, stat.st_mtime_ns, stat.st_ino)


def verify_file(path: str | os.PathLike) -> VerifiedFile:
    """The file's summary, once its magic, summary CRC and data section CRC (where the writer stored them) are checked.

    Raises InputError naming the file for anything that is not a complete, undamaged MCAP file. The
    result is cached by (path, size, mtime), so a file is read through once however often it is opened.
    """
    path = pathlib.Path(path)
    try:
        stat = path.stat()
    except OSError as error:
        raise InputError(path, f"cannot read ({error.strerror})") from None
    key = _file_key(path)
    if key in _verified:
        return _verified[key]
    with _as_input_error(path, "not a readable MCAP file"), open(path, "rb") as f:
        size = stat.st_size
        if size < 2 * len(_MAGIC) + _FOOTER.size:
            raise InputError(path, f"not a readable MCAP file (only {size} bytes)")
        head = f.read(len(_MAGIC))
        f.seek(size - _FOOTER.size - len(_MAGIC))
        footer = f.read(_FOOTER.size + len(_MAGIC))
        if head != _MAGIC:
            raise InputError(path, "not a readable MCAP file (no MCAP magic at its start)")
        if footer[-len(_MAGIC) :] != _MAGIC:
            raise InputError(path, "MCAP file is truncated (no magic at its end: was it written completely?)")
        _, _, summary_start, _, summary_crc = _FOOTER.unpack(footer[: _FOOTER.size])
        if summary_start == 0:
            raise InputError(path, "MCAP file has no summary section (was it written completely?)")
        if not len(_MAGIC) + _DATA_END_SIZE <= summary_start <= size - _FOOTER.size - len(_MAGIC):
            raise InputError(path, f"corrupt MCAP footer (summary offset {summary_start} outside the file)")
        if summary_crc:
            f.seek(summary_start)
            covered = f.read(size - len(_MAGIC) - 4 - summary_start)
            if zlib.crc32(covered) != summary_crc:
                raise InputError(path, "corrupt MCAP summary (CRC mismatch)")
        f.seek(summary_start - _DATA_END_SIZE)
        data_end = f.read(_DATA_END_SIZE)
        if data_end[0] != _DATA_END_OPCODE or struct.unpack("<Q", data_end[1:9])[0] != 4:
            raise InputError(path, "corrupt MCAP file (no data-end record before the summary)")
        data_crc = struct.unpack("<I", data_end[-4:])[0]
        if data_crc:
            f.seek(0)
            crc, remaining = 0, summary_start - _DATA_END_SIZE
            while remaining:
                block = f.read(min(remaining, 1 << 22))
                if not block:
                    raise InputError(path, "MCAP file is truncated")
                crc, remaining = zlib.crc32(block, crc), remaining - len(block)
            if crc != data_crc:
                raise InputError(path, "corrupt MCAP data section (CRC mismatch)")
        f.seek(0)
        verified = VerifiedFile(SeekingReader(f).get_summary(), bool(data_crc), bool(summary_crc), size, data_crc)
    _verified[key] = verified
    return verified
