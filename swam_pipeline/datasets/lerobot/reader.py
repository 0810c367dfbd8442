"""A local LeRobot dataset folder (v2.1 or v3.0) as trajectories of the pipeline, read from disk only.

Each episode becomes a trajectory `episode_<index>`: its table's rows sampled at the dataset spec's rate (every
`round(fps / rate)`-th frame), each row's camera frame taken from the video at the row's timestamp (a frame further
than a quarter period from it is an error: the table and the video disagree), its planar pose from a state or action
feature (x, y, yaw, named or found from the motion) or integrated from a (forward speed, yaw rate) feature. Episodes
are split as the folder layout's trajectories are (deterministic 80/20, a tenth of train held out as val), except in
a dataset `swam export-lerobot` wrote: its episodes keep their run's names, splits, spacing, camera and queries.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import pathlib
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.datasets.gnm import (
    CameraIntrinsics,
    EvalQuery,
    SplitDataset,
    Trajectory,
    deterministic_split,
    unusable_poses,
)
from swam_pipeline.datasets.lerobot.layout import (
    DatasetError,
    EpisodeEntry,
    LeRobotInfo,
    check_exported_fields,
    read_episodes,
    read_info,
    read_parquet,
)
from swam_pipeline.datasets.lerobot.video import decode_video, require_av
from swam_pipeline.datasets.specs import DatasetSpec, dataset_spec
from swam_pipeline.datasets.spool import FrameSpool, Spool
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.messages import ImageError, encode_jpeg, read_image

MIN_FRAMES = HORIZON + 1
DEPTH_FEATURE = "observation.depth"  # what `swam export-lerobot` writes: uint16 millimetre PNGs, 0 = no return
DEPTH_SCALE_M = 1e-3
# A pose guessed from a state's columns must turn with the motion: mean cos(yaw - direction of travel) at least this.
MIN_HEADING_AGREEMENT = 0.8
MOVING_M = 1e-3  # steps shorter than this say nothing of the heading
POSE_MARGIN = 0.05  # the chosen triple must beat every other by this much, or the columns are not told apart
POSE_SEARCH_EPISODES = 32  # episodes scored for every column triple (a 32-column state has 29,760 triples)


@dataclass(frozen=True)
class LeRobotOptions:
    """Which features hold the camera and the pose; None: found from meta/info.json (see the module's text)."""

    camera: str | None = None
    pose: str | None = None  # FEATURE or FEATURE:IX,IY,IYAW
    velocity: str | None = None  # FEATURE:IV,IW: forward speed (m/s) and yaw rate (rad/s), integrated
    depth: str | None = None  # an image feature of uint16 millimetre PNGs; default DEPTH_FEATURE when present


@dataclass
class LeRobotTally:
    episodes: int = 0
    skipped_episodes: int = 0
    rows: int = 0
    frames: int = 0
    pose_note: str = ""

    def describe(self) -> str:
        return (
            f"{self.episodes} episodes read ({self.skipped_episodes} skipped), {self.rows} table rows, "
            f"{self.frames} frames sampled; pose {self.pose_note}"
        )


def _feature_columns(text: str, what: str) -> tuple[str, list[int] | None]:
    name, colon, columns = text.partition(":")
    if not colon:
        return name, None
    try:
        return name, [int(c) for c in columns.split(",")]
    except ValueError:
        raise InputError(what, f"expected FEATURE:I,J,... with column numbers, not {text!r}") from None


def _names(spec: dict) -> list[str]:
    names = spec.get("names")
    if isinstance(names, dict):  # {"motors": [...]} in the ports of Open X-Embodiment
        names = next(iter(names.values()), None)
    if isinstance(names, list) and names and isinstance(names[0], list):
        names = names[0]
    return [str(n).lower() for n in names] if isinstance(names, list) else []


def _named_pose(features: dict) -> tuple[str, list[int]] | None:
    for key in ("observation.state", "observation.pose", "action"):
        names = _names(features.get(key, {}))
        if all(n in names for n in ("x", "y", "yaw")):
            return key, [names.index("x"), names.index("y"), names.index("yaw")]
    return None


def heading_agreement(position: np.ndarray, yaw: np.ndarray) -> tuple[float, int]:
    """Mean cos(yaw - direction of travel) over the steps that move, and their count."""
    steps = np.diff(position, axis=0)
    finite = np.isfinite(steps).all(axis=1) & np.isfinite(yaw[:-1])
    moving = finite & (np.hypot(np.nan_to_num(steps[:, 0]), np.nan_to_num(steps[:, 1])) > MOVING_M)
    if not moving.any():
        return 0.0, 0
    direction = np.arctan2(steps[moving, 1], steps[moving, 0])
    return float(np.mean(np.cos(yaw[:-1][moving] - direction))), int(moving.sum())


def integrate_velocity(
    speed: np.ndarray, yaw_rate: np.ndarray, period_s: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unicycle poses from (forward speed, yaw rate) held over each period (one for all steps, or [T - 1], each row's
    own), from the origin facing +x: each step the exact arc's chord (length v dt sinc(w dt / 2), along the heading
    at the period's middle)."""
    turn = yaw_rate[:-1] * period_s
    yaw = np.concatenate([[0.0], np.cumsum(turn)])
    chord = speed[:-1] * period_s * np.sinc(turn / (2 * np.pi))
    heading = yaw[:-1] + turn / 2
    x = np.concatenate([[0.0], np.cumsum(chord * np.cos(heading))])
    y = np.concatenate([[0.0], np.cumsum(chord * np.sin(heading))])
    return np.stack([x, y], axis=1), yaw


def _check_columns(values: np.ndarray, columns: list[int], where, feature: str) -> None:
    if max(columns) >= values.shape[1]:
        raise InputError(where, f"the {feature} feature has {values.shape[1]} columns, not {max(columns) + 1}")


def _column_matrix(table, name: str, where) -> np.ndarray:
    import pyarrow as pa

    column = table.column(name).combine_chunks()
    kind = (
        column.type.value_type
        if pa.types.is_list(column.type) or pa.types.is_fixed_size_list(column.type)
        else column.type
    )
    if not (pa.types.is_floating(kind) or pa.types.is_integer(kind)):
        raise InputError(where, f"column {name} holds {kind}, not numbers: it cannot be a pose")
    values = (
        column.flatten().to_numpy(zero_copy_only=False)
        if hasattr(column, "flatten")
        else column.to_numpy(zero_copy_only=False)
    )
    rows = len(column)
    if rows == 0:
        return np.zeros((0, 1))
    if values.size % rows:
        raise InputError(where, f"column {name} has rows of different lengths")
    return np.asarray(values, np.float64).reshape(rows, -1)


class LeRobotSource(SplitDataset):
    """One dataset's worth of a LeRobot folder's episodes (the project's exports hold one a source dataset)."""

    def __init__(
        self,
        spec: DatasetSpec,
        trajectories: dict[str, Trajectory],
        splits: dict[str, list[str]] | None,
        queries: list[EvalQuery] | None,
        intrinsics: CameraIntrinsics | None,
    ):
        self.spec = spec
        self._trajectories = trajectories
        if splits is None:
            self._splits, self.split_note = deterministic_split(list(trajectories), spec.name)
        else:
            self._splits, self.split_note = splits, ""
        self._queries, self._intrinsics = queries, intrinsics

    def load(self, name: str) -> Trajectory:
        return self._trajectories[name]

    def camera_intrinsics(self) -> CameraIntrinsics | None:
        return self._intrinsics

    def eval_queries(self, lengths, count=100, split="test", horizon=HORIZON):
        if self._queries is None:
            return super().eval_queries(lengths, count, split, horizon)
        members = set(self.trajectory_names(split))
        chosen = [q for q in self._queries if q.trajectory in members and q.goal_index - q.start_index == horizon]
        return chosen, f"{len(chosen)} as exported (swam/query_* of meta/episodes)"


def _metric_depth(data: bytes) -> np.ndarray | None:
    """A depth feature's 16-bit PNG as metres (inf where 0: no return); None where it is not such a PNG."""
    import cv2

    raw = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
        return None
    depth = raw.astype(np.float32) * np.float32(DEPTH_SCALE_M)
    depth[raw == 0] = np.inf
    return depth


class LeRobotFolder:
    """Reads every episode of the folder; `sources` are what `gather_sources` takes."""

    def __init__(
        self,
        root: str | pathlib.Path,
        spec: DatasetSpec,
        options: LeRobotOptions = LeRobotOptions(),
        warn: Callable[[str], None] = lambda text: None,
        progress: Callable[[Iterable], Iterable] = lambda items: items,
        scratch_dir: pathlib.Path | None = None,
    ):
        """`scratch_dir`: where the frames wait on disk until they are written (the run folder; default $TMPDIR)."""
        require_av()
        self.root, self.options = pathlib.Path(root), options
        try:
            self.info: LeRobotInfo = read_info(self.root)
        except MissingResourceError as error:
            raise MissingResourceError(f"{error}. To get it: {spec.source}" if spec.source else str(error)) from None
        self.tally = LeRobotTally()
        self.stride = max(1, round(self.info.fps / spec.rate_hz))
        self.rate_hz = self.info.fps / self.stride
        self.spec = dataclasses.replace(spec, rate_hz=self.rate_hz)
        self.camera = self._camera_key()
        self.depth = self._depth_key()
        self._pose_feature = self._pose_feature_name()
        entries = read_episodes(self.info)
        self._tables: dict[pathlib.Path, object] = {}
        # every frame read goes to disk until decode writes it: memory holds no frame of the dataset's
        self._spool = Spool(scratch_dir)
        rows = {}
        first_error = None
        self._warn = warn
        for entry in entries:
            try:
                check_exported_fields(entry, self.info)
                rows[entry.index] = self._rows(entry)
            except InputError as error:
                first_error = self._skip(error, len(entries), first_error, warn)
        self._pose_columns = self._choose_pose(rows) if rows else None
        # the pieces of one trajectory (swam/name; `swam export-lerobot` splits a trajectory where frames are missing)
        pieces: dict[tuple, list[EpisodeEntry]] = {}
        for entry in entries:
            if entry.index in rows:
                name = str(entry.extra.get("swam/name") or f"episode_{entry.index:06d}")
                pieces.setdefault((entry.extra.get("swam/dataset"), name), []).append(entry)
        trajectories, exported = {}, {}
        for (_, name), group in progress(list(pieces.items())):
            try:
                if name in trajectories:  # two datasets' trajectories of one name: gather_sources would refuse them
                    raise InputError(group[0].data_file, f"trajectory {name} is in two of the dataset's sources")
                trajectory = self._trajectory(name, group, [rows.pop(entry.index) for entry in group])
                if trajectory.num_frames < MIN_FRAMES:
                    raise InputError(
                        group[0].data_file,
                        f"episode {group[0].index} has {trajectory.num_frames} frames at {self.rate_hz:g} Hz, under "
                        f"the {MIN_FRAMES} a segment needs",
                    )
            except InputError as error:
                first_error = self._skip(error, len(entries), first_error, warn)
                continue
            trajectories[name] = trajectory
            exported[name] = group[0].extra
            self.tally.episodes += len(group)
        self._tables.clear()
        if not trajectories:
            raise first_error or InputError(self.root, "no episode could be read")
        self.sources = self._sources(trajectories, exported)

    def _skip(self, error: InputError, total: int, first_error, warn) -> InputError:
        if total == 1 or isinstance(error, DatasetError):
            raise error
        self.tally.skipped_episodes += 1
        warn(f"skipped episode: {error}")
        return first_error or error

    def _feature(self, key: str, flag: str) -> dict:
        if key not in self.info.features:
            raise InputError(
                self.info.where(), f"no feature {key!r} ({flag}); it has {', '.join(sorted(self.info.features))}"
            )
        return self.info.features[key]

    def _camera_key(self) -> str:
        if self.options.camera:
            spec = self._feature(self.options.camera, "--camera")
            if spec.get("dtype") not in ("video", "image"):
                raise InputError(
                    self.info.where(), f"feature {self.options.camera!r} is {spec.get('dtype')}, not video"
                )
            return self.options.camera
        cameras = [k for k in self.info.video_keys + self.info.image_keys if k.startswith("observation.images.")]
        if len(cameras) != 1:
            raise InputError(
                self.info.where(),
                f"{len(cameras)} camera features ({', '.join(cameras) or 'no observation.images.*'}): choose one with "
                "--camera KEY",
            )
        return cameras[0]

    def _depth_key(self) -> str | None:
        if self.options.depth:
            self._feature(self.options.depth, "--depth-feature")
            return self.options.depth
        return DEPTH_FEATURE if self.info.features.get(DEPTH_FEATURE, {}).get("dtype") == "image" else None

    def _table(self, path: pathlib.Path, columns: list[str]):
        if path not in self._tables:
            # every feature info.json lists is a column of every table, but the videos (files of their own)
            listed = [key for key, spec in self.info.features.items() if spec.get("dtype") != "video"]
            names = read_parquet(path, schema_only=True).names
            absent = [c for c in dict.fromkeys(columns + listed) if c not in names]
            if absent:
                raise DatasetError(path, f"no column {absent[0]}, which meta/info.json lists as a feature")
            self._tables = {path: read_parquet(path, columns)}  # one file at a time in memory
        return self._tables[path]

    def _pose_feature_name(self) -> str:
        if self.options.velocity:
            name, columns = _feature_columns(self.options.velocity, "--velocity")
            self._feature(name, "--velocity")
            if columns is None or len(columns) != 2:
                raise InputError("--velocity", "expected FEATURE:IV,IW (the forward speed's and yaw rate's columns)")
            return name
        if self.options.pose:
            name, _ = _feature_columns(self.options.pose, "--pose")
            self._feature(name, "--pose")
            return name
        named = _named_pose(self.info.features)
        if named:
            return named[0]
        if "observation.state" in self.info.features:
            return "observation.state"
        raise InputError(
            self.info.where(), "no observation.state feature: give --pose FEATURE:IX,IY,IYAW or --velocity"
        )

    def _rows(self, entry: EpisodeEntry) -> dict:
        """The episode's sampled rows: frame number on the pipeline's rate, timestamp, pose feature values, and the
        camera and depth bytes when they are image features."""
        columns = ["timestamp", "frame_index", "episode_index", self._pose_feature]
        images = [key for key in (self.camera, self.depth) if key and self.info.features[key].get("dtype") == "image"]
        table = self._table(entry.data_file, list(dict.fromkeys(columns + images)))
        episode = table.column("episode_index").to_numpy()
        chosen = np.flatnonzero(episode == entry.index)
        if not len(chosen):
            raise InputError(entry.data_file, f"no row of episode {entry.index}")
        table = table.take(chosen)
        frame_index = table.column("frame_index").to_numpy().astype(np.int64)
        order = np.argsort(frame_index, kind="stable")
        table, frame_index = table.take(order), frame_index[order]
        if len(np.unique(frame_index)) != len(frame_index):
            raise InputError(entry.data_file, f"episode {entry.index} repeats a frame_index")
        self._check_timestamps(entry, table.column("timestamp").to_numpy().astype(np.float64), frame_index)
        pose = _column_matrix(table, self._pose_feature, entry.data_file)
        if self.options.velocity:
            pose = self._integrated(pose, frame_index, entry.data_file)
        # an export's piece numbers its frames from 0; swam/first_frame places it in its trajectory, so the sampling
        # grid is the trajectory's, not the piece's
        frame_number = frame_index + int(entry.extra.get("swam/first_frame") or 0)
        keep = np.flatnonzero(frame_number % self.stride == 0)
        table = table.take(keep)
        self.tally.rows += len(frame_index)
        rows = {
            "number": frame_number[keep] // self.stride,
            "timestamp": table.column("timestamp").to_numpy().astype(np.float64),
            "pose": pose[keep],
        }
        for key in images:
            rows[key] = FrameSpool(self._spool)
            for value in table.column(key).to_pylist():
                rows[key].append(None if value is None else value.get("bytes"))
        return rows

    def _check_timestamps(self, entry: EpisodeEntry, timestamps: np.ndarray, frame_index: np.ndarray) -> None:
        """The rows' timestamps are finite, and each is its frame_index's time at the declared fps (a quarter of a
        frame apart at most): rows out of order, or a table of another rate than info.json says, pair frames with
        the wrong poses."""
        where = f"{entry.data_file} episode {entry.index}"
        bad = np.flatnonzero(~np.isfinite(timestamps))
        if len(bad):
            raise InputError(where, f"timestamp of frame_index {frame_index[bad[0]]} is {timestamps[bad[0]]}")
        if len(timestamps) > 1:
            # the rate the rows keep, whatever the table says: the declared fps is wrong for the whole dataset
            per_frame = np.median(np.diff(timestamps) / np.maximum(np.diff(frame_index), 1))
            if per_frame > 0 and abs(per_frame * self.info.fps - 1.0) > 0.1:
                raise DatasetError(
                    self.info.where(),
                    f"fps is {self.info.fps:g}, but the timestamps of episode {entry.index} ({entry.data_file.name}) "
                    f"advance {per_frame:.4f} s a frame ({1 / per_frame:.3g} fps)",
                )
        expected = timestamps[0] + (frame_index - frame_index[0]) / self.info.fps
        off = np.flatnonzero(np.abs(timestamps - expected) > 0.25 / self.info.fps)
        if len(off):
            row = off[0]
            raise InputError(
                where,
                f"timestamp {timestamps[row]:.4f} s at frame_index {frame_index[row]}, where {self.info.fps:g} fps "
                f"puts it at {expected[row]:.4f} s: rows out of order, or timestamps of another rate",
            )

    def _choose_pose(self, rows: dict) -> tuple[str, list[int]]:
        if self.options.velocity:
            name, columns = _feature_columns(self.options.velocity, "--velocity")
            self.tally.pose_note = f"integrated from {name} columns {columns} (forward speed, yaw rate)"
            return "velocity", columns
        width = next(iter(rows.values()))["pose"].shape[1]
        if self.options.pose:
            name, columns = _feature_columns(self.options.pose, "--pose")
            columns = columns or [0, 1, 2]
            if len(columns) != 3 or max(columns) >= width:
                raise InputError("--pose", f"expected 3 column numbers under {width} (x, y, yaw of {name})")
            self.tally.pose_note = f"{name} columns {columns} (x, y, yaw, as given)"
            return name, columns
        named = _named_pose(self.info.features)
        if named:
            self.tally.pose_note = f"{named[0]} columns {named[1]} (named x, y, yaw in meta/info.json)"
            return named
        if width < 3:
            raise InputError(self.info.where(), f"observation.state has {width} columns: give --pose or --velocity")
        episodes = list(rows.values())
        sample = episodes[:: max(1, len(episodes) // POSE_SEARCH_EPISODES)]  # every column triple on a spread of them
        ranked = []
        for columns in itertools.permutations(range(width), 3):
            scores = [heading_agreement(r["pose"][:, columns[:2]], r["pose"][:, columns[2]]) for r in sample]
            steps = sum(n for _, n in scores)
            ranked.append((sum(s * n for s, n in scores) / steps if steps else -2.0, steps, list(columns)))
        ranked.sort(key=lambda entry: -entry[0])
        (best_score, moving, best), runner_up = ranked[0], ranked[1][0] if len(ranked) > 1 else -2.0
        if moving == 0:
            raise InputError(
                self.info.where(),
                "no episode moves in any three columns of observation.state: give --pose FEATURE:IX,IY,IYAW or "
                "--velocity FEATURE:IV,IW",
            )
        if best_score >= MIN_HEADING_AGREEMENT and best_score - runner_up < POSE_MARGIN:
            raise InputError(
                self.info.where(),
                f"two column triples of observation.state turn with the motion alike ({best} {best_score:.3f}, the "
                f"next {runner_up:.3f}): give --pose FEATURE:IX,IY,IYAW",
            )
        if best_score < MIN_HEADING_AGREEMENT:
            raise InputError(
                self.info.where(),
                f"cannot tell which columns of observation.state hold x, y and yaw (the best, {best}, turns with the "
                f"motion at only {best_score:.2f} over {moving} moving steps): give --pose FEATURE:IX,IY,IYAW or "
                "--velocity FEATURE:IV,IW",
            )
        self.tally.pose_note = (
            f"observation.state columns {best} (x, y, yaw: found from the motion, heading agreement {best_score:.3f} "
            f"over {moving} moving steps)"
        )
        return "observation.state", best

    def _integrated(self, values: np.ndarray, frame_index: np.ndarray, where) -> np.ndarray:
        """[T, 3] x, y, yaw integrated from the speed and yaw rate of every row at the dataset's own rate, each held
        until the next row (over a gap in frame_index too: the time between rows, not a fixed period, is what moves
        the robot), before the rows are sampled to the pipeline's rate."""
        _, columns = _feature_columns(self.options.velocity, "--velocity")
        _check_columns(values, columns, where, "velocity")
        position, yaw = integrate_velocity(
            values[:, columns[0]], values[:, columns[1]], np.diff(frame_index) / self.info.fps
        )
        return np.column_stack([position, yaw])

    def _poses(self, rows: dict) -> tuple[np.ndarray, np.ndarray]:
        kind, columns = self._pose_columns
        values = rows["pose"]
        if kind == "velocity":
            return values[:, :2], values[:, 2]
        _check_columns(values, columns, self.root, "pose")
        return values[:, columns[:2]], values[:, columns[2]]

    def _camera_frames(self, entry: EpisodeEntry, rows: dict, put: Callable[[int, bytes | None], None]) -> None:
        """put(row, image bytes or None) for every row of the piece, as each is read."""
        if self.camera not in entry.videos:
            for row, data in enumerate(rows[self.camera]):
                put(row, self._image_bytes(data, entry, self.camera))
            return
        path, start_s, end_s = entry.videos[self.camera]
        wanted = start_s + rows["timestamp"]
        order = np.argsort(wanted, kind="stable")
        tolerance = 0.25 / self.info.fps
        # Streamed: only the frame nearest each row's time is kept (as JPEG), never the whole decoded episode.
        pending, previous = 0, None
        for time_s, rgb in decode_video(path, start_s, start_s + float(wanted.max()) if end_s is None else end_s):
            while pending < len(order) and time_s >= wanted[order[pending]]:
                row = order[pending]
                near = previous if previous is not None and wanted[row] - previous[0] <= time_s - wanted[row] else None
                time_near, frame = near if near is not None else (time_s, rgb)
                self._check_skew(path, entry, rows, row, abs(time_near - wanted[row]), tolerance)
                put(int(row), encode_jpeg(frame))
                pending += 1
            previous = (time_s, rgb)
            if pending == len(order):
                break
        if previous is None:
            raise InputError(path, f"no frame of episode {entry.index} in the video")
        for row in order[pending:]:  # rows after the last frame: the last one is the nearest
            self._check_skew(path, entry, rows, row, abs(previous[0] - wanted[row]), tolerance)
            put(int(row), encode_jpeg(previous[1]))
        self.tally.frames += len(wanted)

    def _check_skew(self, path, entry: EpisodeEntry, rows: dict, row: int, skew: float, tolerance: float) -> None:
        if skew > tolerance:
            raise InputError(
                path,
                f"episode {entry.index} row at timestamp {rows['timestamp'][row]:.4f} s has no video frame within "
                f"{tolerance * 1e3:.1f} ms (the nearest is {skew * 1e3:.1f} ms away): the table and the video "
                "disagree",
            )

    def _image_bytes(self, data: bytes | None, entry: EpisodeEntry, key: str) -> bytes | None:
        if data is None:
            return None
        try:
            read_image(data)
        except ImageError:
            return None
        self.tally.frames += 1
        return data

    def _trajectory(self, name: str, entries: list[EpisodeEntry], pieces: list[dict]) -> Trajectory:
        numbers = [rows["number"] for rows in pieces]
        # an export's first piece gives the trajectory's own length (skipped frames at its end included)
        exported_length = math.ceil(int(entries[0].extra.get("swam/num_frames") or 0) / self.stride)
        length = max(int(max(n.max() for n in numbers)) + 1, exported_length)
        position, yaw = np.full((length, 2), np.nan), np.full(length, np.nan)
        frames = FrameSpool(self._spool, length)
        # a depth PNG waits as it came, read into its metric map when decode asks for it
        depth = FrameSpool(self._spool, length, decode=_metric_depth) if self.depth is not None else None
        for entry, rows, at in zip(entries, pieces, numbers):
            position[at], yaw[at] = self._poses(rows)
            self._camera_frames(entry, rows, lambda row, data: frames.__setitem__(int(at[row]), data))
            for number, data in zip(at, rows[self.depth] if depth is not None else ()):
                depth[int(number)] = data
        spacing = float(entries[0].extra.get("swam/spacing") or self.spec.metric_waypoint_spacing)
        return Trajectory(
            name,
            entries[0].data_file,
            position,
            yaw,
            None,
            None,
            unusable_poses(position, yaw, spacing),
            jpeg_frames=frames,
            frame_size=None,
            depth_frames=depth,
            pose_source=self._pose_feature,
        )

    def _query_within(self, name: str, frames: int, start: int, goal: int) -> bool:
        """Whether an exported query's frames lie in its trajectory; one that does not is skipped with a warning."""
        if 0 <= start < goal < frames:
            return True
        self._warn(
            f"{self.root / 'meta'} trajectory {name}: swam/query_starts and swam/query_goals: the query {start} -> "
            f"{goal} lies outside its {frames} frames; query skipped"
        )
        return False

    def _sources(self, trajectories: dict[str, Trajectory], exported: dict[str, dict]) -> list[tuple]:
        # an export's sources as decoded: one per dataset, spacing and camera (a mix's styles share a dataset name)
        groups: dict[tuple | None, list[str]] = {}
        for name, extra in exported.items():
            key = (
                (extra["swam/dataset"], extra["swam/spacing"], extra.get("swam/camera"))
                if "swam/dataset" in extra
                else None
            )
            groups.setdefault(key, []).append(name)
        sources = []
        for key, names in groups.items():
            if key is None:
                sources.append(
                    (
                        self.spec,
                        self.root,
                        LeRobotSource(self.spec, {n: trajectories[n] for n in names}, None, None, None),
                    )
                )
                continue
            dataset, spacing, camera = key
            extras = [exported[n] for n in names]
            spec = dataclasses.replace(dataset_spec(dataset, float(spacing)), rate_hz=self.rate_hz)
            splits = {
                split: sorted(n for n, e in zip(names, extras) if e["swam/split"] == split)
                for split in ("train", "val", "test")
            }
            # the exported queries are HORIZON of the export's own frames apart: at another rate they are drawn anew
            queries = (
                [
                    EvalQuery(f"{n}/{s}" + ("" if g - s == HORIZON else f"+{g - s}"), n, int(s), int(g))
                    for n, e in zip(names, extras)
                    for s, g in zip(e.get("swam/query_starts") or [], e.get("swam/query_goals") or [])
                    if self._query_within(n, trajectories[n].num_frames, s, g)
                ]
                if self.stride == 1
                else None
            )
            intrinsics = CameraIntrinsics(**json.loads(camera)) if camera else None
            sources.append(
                (
                    spec,
                    self.root,
                    LeRobotSource(spec, {n: trajectories[n] for n in names}, splits, queries, intrinsics),
                )
            )
        return sources
