"""The latent cache as columns on disk: what training and planning read, in memory that does not grow with the cache.

A latent cache (an MCAP file of /latents/frame and /latents/segment records, or its part files) is read through once
into a folder of `.npy` columns beside it, `<name>.arrays/`: every frame's latents and stamps, and every segment's
frame rows, actions, goal, ids and Segment message. Frame latents are then read by rows on demand (arrays.RowReader),
the per-segment columns of the segments asked for are read whole. The folder records the size and data CRC of the files
it was read from, and each column's size and CRC-32: a store of another version of the cache is read again, a damaged
one refused.
"""

from __future__ import annotations

import array
import json
import pathlib
import time

import numpy as np

from swam_pipeline import channels
from swam_pipeline.arrays import RowReader, RowWriter, write_column
from swam_pipeline.atomic import atomic_folder, recover_folder
from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.errors import InputError
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.proto.swam.episode_pb2 import Segment
from swam_pipeline.tensors import from_tensor

STORE_KIND = "swam latent store"
STORE_VERSION = 1
MANIFEST = "manifest.json"
SPLIT_CODES = {"train": 1, "val": 2, "test": 3}
# How long a reader waits for another process that is building the same store.
BUILD_WAIT_S = 6 * 3600.0


def store_folder(source: pathlib.Path) -> pathlib.Path:
    """`<name>.arrays` beside the latent cache (beside the file a link points to: a run that links another's cache
    shares its store)."""
    source = pathlib.Path(source)
    resolved = source.resolve() if source.is_symlink() or source.exists() else source.parent.resolve() / source.name
    return resolved.with_name(f"{resolved.stem}.arrays")


class LatentStore:
    """An opened store: frame latents by rows, per-segment columns read on demand."""

    def __init__(self, folder: pathlib.Path, manifest: dict):
        self.folder, self.manifest = folder, manifest
        self._columns = manifest["columns"]
        self.frame_rgb = self.reader("frame_rgb")
        self.frame_depth = self.reader("frame_depth")
        self.has_clips = "clip_rgb" in self._columns

    def reader(self, name: str) -> RowReader:
        return RowReader(self.folder / f"{name}.npy", self._columns[name])

    def column(self, name: str, rows=None) -> np.ndarray:
        """A per-segment (or per-frame) column, whole or at `rows`."""
        reader = self.reader(name)
        return np.asarray(reader) if rows is None else reader[np.asarray(rows, np.int64)]

    def rows_of(self, split: str, horizon: int = HORIZON) -> np.ndarray:
        """The segments of `split` (as splits.selects chooses them), in the cache's order."""
        kind = self.column("segment_kind")
        if split == "train":
            return np.flatnonzero(kind == Segment.TRAIN)
        steps = self.column("segment_goal_index").astype(np.int64) - self.column("segment_start_index")
        return np.flatnonzero(
            (kind == Segment.QUERY) & (self.column("segment_split") == SPLIT_CODES[split]) & (steps == horizon)
        )

    def crc_check(self) -> None:
        """Every column read through against its recorded CRC-32 (InputError naming the first that differs)."""
        for name, expected in self._columns.items():
            if self.reader(name).crc32() != expected["crc32"]:
                raise InputError(
                    self.folder / f"{name}.npy", "corrupt (CRC-32 mismatch): remove the folder to rebuild"
                )


_checked: set[tuple] = set()


def open_latent_store(reader: ChannelReader, announce=lambda text: None, check: bool = True) -> LatentStore:
    """The store of the latent cache `reader` reads, built (or built again, when it is of another version of the
    cache) first; checked against its CRCs once per process (unless not `check`)."""
    folder = store_folder(reader.source)
    identity = reader.identity()
    waited = 0.0
    while True:
        store = _open_if_current(folder, identity)
        if store is not None:
            break
        try:
            announce(f"reading {reader.source} into {folder} (once: later readers take its columns)")
            build_latent_store(reader, folder)
        except InputError as error:
            if "is being written by process" not in error.fault or waited > BUILD_WAIT_S:
                raise
            time.sleep(2.0)  # another process builds it: its store is taken once complete
            waited += 2.0
    stat = (folder / MANIFEST).stat()
    key = (str(folder), stat.st_mtime_ns, stat.st_ino)
    if check and key not in _checked:
        store.crc_check()
        _checked.add(key)
    return store


def _open_if_current(folder: pathlib.Path, identity: list[dict]) -> LatentStore | None:
    recover_folder(folder)
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("kind") != STORE_KIND:
        return None
    if manifest.get("version") != STORE_VERSION or manifest.get("source") != identity:
        return None
    return LatentStore(folder, manifest)


class _Growing:
    """Per-segment scalars gathered compactly (array.array, not a list of Python objects) until written."""

    def __init__(self, typecode: str):
        self.values = array.array(typecode)

    def add(self, value) -> None:
        self.values.append(value)

    def numpy(self, dtype) -> np.ndarray:
        return (
            np.frombuffer(self.values, dtype=self.values.typecode).astype(dtype) if self.values else np.zeros(0, dtype)
        )


def build_latent_store(reader: ChannelReader, folder: pathlib.Path) -> None:
    """Read the latent cache through once (frames and segments in one pass) into the columns of `folder`."""
    where = reader.source
    count = reader.topics().get(channels.LATENT_FRAME.topic, 0)
    if not count:
        raise InputError(where, "no /latents/frame records")
    with atomic_folder(folder, "latent store") as staging:
        column = lambda name, shape=None, dtype=None: RowWriter(staging / f"{name}.npy", shape, dtype)  # noqa: E731
        writers = {
            "frame_stamps": column("frame_stamps", (), np.int64),
            "frame_rgb": column("frame_rgb"),
            "frame_depth": column("frame_depth"),
            "segment_frame_stamps": column("segment_frame_stamps", (), np.int64),
            "segment_actions": column("segment_actions", (2,), np.float32),
            "segment_proto_blob": column("segment_proto_blob", (), np.uint8),
            "segment_id_blob": column("segment_id_blob", (), np.uint8),
            "rescaled_actions": column("rescaled_actions", (HORIZON, 2), np.float32),
            "clip_rgb": column("clip_rgb"),
            "clip_depth": column("clip_depth"),
        }
        per_segment = {
            name: _Growing(code)
            for name, code in (
                ("segment_kind", "b"),
                ("segment_split", "b"),
                ("segment_start_index", "q"),
                ("segment_goal_index", "q"),
                ("segment_time", "q"),
                ("segment_frame_count", "q"),
                ("segment_proto_length", "q"),
                ("segment_id_length", "q"),
                ("segment_episode", "q"),
                ("goal_x", "d"),
                ("goal_y", "d"),
                ("spacing", "d"),
                ("clip_length", "q"),
                ("rescaled_segment", "q"),
                ("rescaled_goal_stamp", "q"),
                ("rescaled_steps", "q"),
            )
        }
        episodes: dict[str, int] = {}
        previous, segments = None, 0
        for record in reader.messages([channels.LATENT_FRAME.topic, channels.LATENT_SEGMENT.topic]):
            message = record.message
            if record.channel is channels.LATENT_FRAME:
                here = f"{where} /latents/frame at {record.log_time_ns} ns"
                if previous is not None and record.log_time_ns <= previous:
                    raise InputError(here, "two frame latents at one stamp, or out of order")
                previous = record.log_time_ns
                rgb, depth = _latents(message.rgb, here), _latents(message.depth, here)
                for name, latents in (("frame_rgb", rgb), ("frame_depth", depth)):
                    writer = writers[name]
                    if writer.row_shape is not None and latents.shape != writer.row_shape:
                        raise InputError(
                            here, f"latents of shape {latents.shape}, the cache's first are {writer.row_shape}"
                        )
                    writer.append_row(latents)
                writers["frame_stamps"].append_row(record.log_time_ns)
                continue
            _add_segment(message, record.log_time_ns, where, writers, per_segment, episodes)
            segments += 1
        closed = {name: writer.close() for name, writer in writers.items() if writer.row_shape is not None}
        for unused in ("clip_rgb", "clip_depth"):
            if unused not in closed:
                (staging / f"{unused}.npy").unlink()
        columns = dict(closed)
        frame_stamps = np.asarray(RowReader(staging / "frame_stamps.npy"))
        columns["segment_frame_rows"] = write_column(
            staging / "segment_frame_rows.npy",
            _rows_of_stamps(frame_stamps, staging / "segment_frame_stamps.npy", where, "a segment's frame"),
        )
        rescaled_stamps = per_segment.pop("rescaled_goal_stamp").numpy(np.int64)
        columns["rescaled_goal_row"] = write_column(
            staging / "rescaled_goal_row.npy", _stamps_to_rows(frame_stamps, rescaled_stamps, where, "a rescaled goal")
        )
        (staging / "segment_frame_stamps.npy").unlink()
        del columns["segment_frame_stamps"]
        dtypes = {"b": np.int8, "q": np.int64, "d": np.float64}
        for name, growing in per_segment.items():
            columns[name] = write_column(staging / f"{name}.npy", growing.numpy(dtypes[growing.values.typecode]))
        names = list(episodes)
        encoded = [n.encode("utf-8", "surrogateescape") for n in names]
        columns["episode_name_blob"] = write_column(
            staging / "episode_name_blob.npy", np.frombuffer(b"".join(encoded), np.uint8)
        )
        columns["episode_name_length"] = write_column(
            staging / "episode_name_length.npy", np.array([len(e) for e in encoded], np.int64)
        )
        manifest = {
            "kind": STORE_KIND,
            "version": STORE_VERSION,
            "source": reader.identity(),
            "frames": int(len(frame_stamps)),
            "segments": segments,
            "columns": columns,
        }
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=1))


def _latents(tensor, where: str) -> np.ndarray:
    try:
        values = from_tensor(tensor)
    except ValueError as error:
        raise InputError(where, str(error)) from None
    if not np.isfinite(values).all():
        raise InputError(where, "non-finite latents")
    return values


def _add_segment(message, time_ns: int, where, writers: dict, per_segment: dict, episodes: dict) -> None:
    segment = message.segment
    here = f"{where} segment {segment.id}"
    actions = np.array([[d.x, d.y] for d in message.actions.deltas], np.float32).reshape(-1, 2)
    if not np.isfinite(actions).all():
        raise InputError(here, "non-finite actions")
    stamps = [from_timestamp(s) for s in message.frame_stamps]
    if len(actions) != len(stamps) - 1:
        raise InputError(here, f"{len(actions)} actions for {len(stamps)} frames")
    row = len(per_segment["segment_kind"].values)
    writers["segment_frame_stamps"].append(np.array(stamps, np.int64))
    writers["segment_actions"].append(actions)
    proto, identifier = segment.SerializeToString(), segment.id.encode("utf-8", "surrogateescape")
    writers["segment_proto_blob"].append(np.frombuffer(proto, np.uint8))
    writers["segment_id_blob"].append(np.frombuffer(identifier, np.uint8))
    add = lambda name, value: per_segment[name].add(value)  # noqa: E731
    add("segment_kind", int(segment.kind))
    add("segment_split", SPLIT_CODES.get(segment.split or "test", 0))
    add("segment_start_index", segment.start_index)
    add("segment_goal_index", segment.goal_index)
    add("segment_time", time_ns)
    add("segment_frame_count", len(stamps))
    add("segment_proto_length", len(proto))
    add("segment_id_length", len(identifier))
    add("segment_episode", episodes.setdefault(segment.episode, len(episodes)))
    add("goal_x", message.goal_position.x)
    add("goal_y", message.goal_position.y)
    add("spacing", message.actions.metric_waypoint_spacing)
    for extra in message.rescaled_goals:
        deltas = np.array([[d.x, d.y] for d in extra.actions.deltas], np.float32).reshape(-1, 2)
        if len(deltas) != HORIZON or not np.isfinite(deltas).all():
            raise InputError(here, f"its goal {extra.steps} frames ahead has not {HORIZON} finite actions")
        writers["rescaled_actions"].append_row(deltas)
        add("rescaled_segment", row)
        add("rescaled_goal_stamp", from_timestamp(extra.goal_stamp))
        add("rescaled_steps", extra.steps)
    if message.rgb_clip.data:
        rgb, depth = _latents(message.rgb_clip, here), _latents(message.depth_clip, here)
        for name, clip in (("clip_rgb", rgb), ("clip_depth", depth)):
            writer = writers[name]
            if writer.row_shape is not None and clip.shape[1:] != writer.row_shape:
                raise InputError(
                    here, f"clip latents of shape {clip.shape[1:]}, the cache's first are {writer.row_shape}"
                )
            writer.append(clip)
        add("clip_length", len(rgb))
    else:
        add("clip_length", 0)


def _stamps_to_rows(frame_stamps: np.ndarray, stamps: np.ndarray, where, what: str) -> np.ndarray:
    rows = np.searchsorted(frame_stamps, stamps)
    found = (rows < len(frame_stamps)) & (frame_stamps[np.minimum(rows, len(frame_stamps) - 1)] == stamps)
    if not found.all():
        missing = int(stamps[np.flatnonzero(~found)[0]])
        raise InputError(where, f"{what} at {missing} ns has no latent record")
    return rows.astype(np.int64)


def _rows_of_stamps(frame_stamps: np.ndarray, path: pathlib.Path, where, what: str) -> np.ndarray:
    stamps = RowReader(path)
    block = 1 << 20
    return np.concatenate(
        [_stamps_to_rows(frame_stamps, stamps[i : i + block], where, what) for i in range(0, len(stamps), block)]
        or [np.zeros(0, np.int64)]
    )
