"""The LeRobot dataset layout, codebase versions v2.1 and v3.0, as LeRobot's `datasets/utils.py` defines it.

meta/info.json          codebase_version, fps, features, data_path and video_path templates
v2.1: data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet
      videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4
      meta/episodes.jsonl   {"episode_index", "tasks", "length"} a line
      meta/tasks.jsonl      {"task_index", "task"} a line
v3.0: data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet       several episodes a file
      videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4  several episodes a file
      meta/episodes/chunk-*/file-*.parquet  an episode a row: its data file, its rows
                                            (dataset_from_index, dataset_to_index), and each video's file and
                                            from_timestamp / to_timestamp in it
      meta/tasks.parquet    task strings as the index, task_index as the column
"""

from __future__ import annotations

import json
import math
import pathlib
from dataclasses import dataclass, field

from swam_pipeline.errors import InputError, MissingResourceError

VERSIONS = ("v2.1", "v3.0")  # what the writer writes
# What the reader reads: v2.0 is v2.1's layout without meta/episodes_stats.jsonl (which the reader does not need).
READABLE_VERSIONS = ("v2.0", *VERSIONS)
INFO_PATH = "meta/info.json"
V21_EPISODES_PATH = "meta/episodes.jsonl"
V21_TASKS_PATH = "meta/tasks.jsonl"
V21_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
V30_EPISODES_DIR = "meta/episodes"
V30_EPISODES_PATH = V30_EPISODES_DIR + "/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V30_TASKS_PATH = "meta/tasks.parquet"
V30_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V30_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
STATS_PATH = "meta/stats.json"
CHUNK_SIZE = 1000  # LeRobot's DEFAULT_CHUNK_SIZE: files (v3.0) or episodes (v2.1) per chunk folder
# The columns every LeRobot table has (LeRobot's DEFAULT_FEATURES).
INDEX_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
LAYOUT_HELP = (
    "expected a LeRobot dataset folder (codebase v2.0, v2.1 or v3.0): meta/info.json, data/chunk-*/ parquet tables "
    "and videos/ mp4 files, as `huggingface-cli download --repo-type dataset <repo> --local-dir DIR` leaves it"
)


@dataclass(frozen=True)
class EpisodeEntry:
    """Where one episode lives: its table file and rows, and for each video feature its file and time range."""

    index: int
    length: int
    data_file: pathlib.Path
    rows: tuple[int, int] | None  # [from, to) of the table's `index` column (v3.0); None: the whole file (v2.1)
    videos: dict = field(default_factory=dict)  # video key -> (path, from_timestamp s, to_timestamp s or None)
    extra: dict = field(default_factory=dict)  # other per-episode columns (the project's exports carry swam/*)


@dataclass(frozen=True)
class LeRobotInfo:
    root: pathlib.Path
    version: str
    fps: float
    features: dict
    raw: dict

    @property
    def video_keys(self) -> list[str]:
        return [key for key, spec in self.features.items() if spec.get("dtype") == "video"]

    @property
    def image_keys(self) -> list[str]:
        return [key for key, spec in self.features.items() if spec.get("dtype") == "image"]

    def where(self) -> pathlib.Path:
        return self.root / INFO_PATH


def read_info(root: pathlib.Path) -> LeRobotInfo:
    root = pathlib.Path(root)
    path = root / INFO_PATH
    if not root.is_dir():
        raise MissingResourceError(f"no LeRobot dataset at {root}: {LAYOUT_HELP}")
    if not path.is_file():
        raise InputError(path, f"missing ({LAYOUT_HELP})")
    try:
        info = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(path, f"not JSON ({error})") from None
    if not isinstance(info, dict):
        raise InputError(path, "expected a JSON object")
    version = info.get("codebase_version")
    if version not in READABLE_VERSIONS:
        raise InputError(
            path,
            f"codebase_version {version!r}: this reader knows {', '.join(READABLE_VERSIONS)} (LeRobot's "
            "convert_dataset_v21_to_v30 or v20_to_v21 scripts convert older ones)",
        )
    fps = info.get("fps")
    if not isinstance(fps, (int, float)) or not 0 < fps <= 1000:
        raise InputError(path, f"fps is {fps!r}; expected a positive number")
    features = info.get("features")
    if not isinstance(features, dict) or not all(isinstance(spec, dict) for spec in features.values()):
        raise InputError(path, "features is not an object of feature specifications")
    return LeRobotInfo(root, version, float(fps), features, info)


def read_parquet(path: pathlib.Path, columns: list[str] | None = None, schema_only: bool = False):
    """The table (or its schema) of a parquet file; InputError naming the file when it is missing or unreadable."""
    import pyarrow.parquet as pq

    if not path.is_file():
        raise InputError(path, "missing table file")
    try:
        return pq.read_schema(path) if schema_only else pq.read_table(path, columns=columns)
    except Exception as error:  # pyarrow's errors for a truncated or foreign file have no common base
        raise InputError(path, f"cannot read the parquet file ({str(error).splitlines()[0]})") from None


class DatasetError(InputError):
    """Something wrong with the whole dataset (its info.json, its episode table): never skipped as one episode."""


def _template(info: LeRobotInfo, key: str, default: str) -> str:
    value = info.raw.get(key) or default
    if not isinstance(value, str):
        raise DatasetError(info.where(), f"{key} is {value!r}; expected a path template")
    return value


def _formatted(info: LeRobotInfo, key: str, template: str, **fields) -> pathlib.Path:
    """info.root / the path template `key` filled with `fields`; a template naming another field is a DatasetError."""
    try:
        return info.root / template.format(**fields)
    except (KeyError, IndexError) as error:
        raise DatasetError(
            info.where(), f"{key} {template!r} names a field {error} it is not given (it has {', '.join(fields)})"
        ) from None
    except ValueError as error:
        raise DatasetError(info.where(), f"{key} {template!r} is not a path template ({error})") from None


def _chunk_size(info: LeRobotInfo) -> int:
    value = info.raw.get("chunks_size") or CHUNK_SIZE
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise DatasetError(info.where(), f"chunks_size is {value!r}; expected a positive integer")
    return value


def _read_v21_episodes(info: LeRobotInfo) -> list[EpisodeEntry]:
    path = info.root / V21_EPISODES_PATH
    if not path.is_file():
        raise InputError(path, f"missing: a v2.1 dataset lists its episodes there ({LAYOUT_HELP})")
    data_path = _template(info, "data_path", V21_DATA_PATH)
    video_path = _template(info, "video_path", V21_VIDEO_PATH)
    chunk_size = _chunk_size(info)
    entries = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            index, length = int(row["episode_index"]), int(row["length"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
            raise InputError(f"{path} line {number}", f"expected {{episode_index, length, ...}} ({error})") from None
        chunk = index // chunk_size
        videos = {
            key: (
                _formatted(info, "video_path", video_path, episode_chunk=chunk, video_key=key, episode_index=index),
                0.0,
                None,
            )
            for key in info.video_keys
        }
        data_file = _formatted(info, "data_path", data_path, episode_chunk=chunk, episode_index=index)
        extra = {name: value for name, value in row.items() if name.startswith("swam/")}
        entries.append(EpisodeEntry(index, length, data_file, None, videos, extra))
    return entries


def _v30_entry(info: LeRobotInfo, row: dict, video_path: str, data_path: str) -> EpisodeEntry:
    videos = {
        key: (
            _formatted(
                info,
                "video_path",
                video_path,
                video_key=key,
                chunk_index=int(row[f"videos/{key}/chunk_index"]),
                file_index=int(row[f"videos/{key}/file_index"]),
            ),
            float(row[f"videos/{key}/from_timestamp"]),
            float(row[f"videos/{key}/to_timestamp"]),
        )
        for key in info.video_keys
    }
    data_file = _formatted(
        info,
        "data_path",
        data_path,
        chunk_index=int(row["data/chunk_index"]),
        file_index=int(row["data/file_index"]),
    )
    extra = {name: value for name, value in row.items() if name.startswith("swam/")}
    rows = (int(row["dataset_from_index"]), int(row["dataset_to_index"]))
    return EpisodeEntry(int(row["episode_index"]), int(row["length"]), data_file, rows, videos, extra)


def _read_v30_episodes(info: LeRobotInfo) -> list[EpisodeEntry]:
    folder = info.root / V30_EPISODES_DIR
    files = sorted(folder.glob("chunk-*/file-*.parquet"))
    if not files:
        raise InputError(folder, f"no chunk-*/file-*.parquet: a v3.0 dataset lists its episodes there ({LAYOUT_HELP})")
    data_path = _template(info, "data_path", V30_DATA_PATH)
    video_path = _template(info, "video_path", V30_VIDEO_PATH)
    needed = [
        "episode_index",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
    ]
    for key in info.video_keys:
        needed += [f"videos/{key}/{part}" for part in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")]
    entries = []
    for file in files:
        table = read_parquet(file)
        missing = [name for name in needed if name not in table.column_names]
        if missing:
            raise InputError(file, f"no column {missing[0]} (a v3.0 episodes table has {', '.join(needed[:6])}, ...)")
        for number, row in enumerate(table.to_pylist()):
            try:
                entries.append(_v30_entry(info, row, video_path, data_path))
            except (TypeError, ValueError, KeyError) as error:  # a null or non-numeric index, length or timestamp
                raise InputError(
                    f"{file} row {number}", f"not an episode's entry ({type(error).__name__}: {error})"
                ) from None
    return sorted(entries, key=lambda entry: entry.index)


def read_episodes(info: LeRobotInfo) -> list[EpisodeEntry]:
    """Every episode of the dataset, by episode index."""
    entries = _read_v30_episodes(info) if info.version == "v3.0" else _read_v21_episodes(info)
    seen = set()
    for entry in entries:
        if entry.index in seen:
            raise InputError(info.root / "meta", f"episode {entry.index} is listed twice")
        seen.add(entry.index)
    if not entries:
        raise InputError(info.root / "meta", "the dataset lists no episode")
    _check_video_spans(info, entries)
    return entries


def _check_video_spans(info: LeRobotInfo, entries: list[EpisodeEntry]) -> None:
    """Episodes that share a video file (v3.0) hold spans of it one after another: two on one span would each read
    the other's frames."""
    spans: dict[pathlib.Path, list[tuple[float, float, int]]] = {}
    for entry in entries:
        for path, start, end in entry.videos.values():
            if end is not None and math.isfinite(start) and math.isfinite(end):
                spans.setdefault(path, []).append((start, end, entry.index))
    for path, found in spans.items():
        found.sort()
        for (start, end, index), (next_start, next_end, next_index) in zip(found, found[1:]):
            if next_start < end - 1e-6:
                raise DatasetError(
                    info.root / V30_EPISODES_DIR,
                    f"episodes {index} and {next_index} overlap in {path.name} (from_timestamp/to_timestamp "
                    f"[{start:g}, {end:g}) and [{next_start:g}, {next_end:g})): the episode table is wrong",
                )


SPLIT_VALUES = ("train", "val", "test")
CAMERA_FIELDS = ("width", "height", "fx", "fy", "cx", "cy")


def check_exported_fields(entry: EpisodeEntry, info: LeRobotInfo) -> None:
    """An episode's video spans and the swam/* fields an export gives it hold values that can be true; InputError
    naming the episode and the field otherwise (the episode is skipped and counted, or the one episode refused)."""
    where = f"{info.root / 'meta'} episode {entry.index}"
    for key, (path, start, end) in entry.videos.items():
        field = f"videos/{key}/from_timestamp"
        if not (math.isfinite(start) and start >= 0):
            raise InputError(where, f"{field} is {start}")
        if end is None:
            continue
        if not (math.isfinite(end) and end > start):
            raise InputError(where, f"videos/{key}/to_timestamp is {end} (from_timestamp {start})")
        if abs((end - start) - entry.length / info.fps) > 1.0 / info.fps + 1e-3:
            raise InputError(
                where,
                f"{field} and to_timestamp span {end - start:g} s of {path.name}, its {entry.length} rows "
                f"{entry.length / info.fps:g} s at {info.fps:g} fps",
            )
    extra = entry.extra
    split = extra.get("swam/split")
    if split is not None and split not in SPLIT_VALUES:
        raise InputError(where, f"swam/split is {split!r}; expected one of {', '.join(SPLIT_VALUES)}")
    spacing = extra.get("swam/spacing")
    if spacing is not None and not (isinstance(spacing, (int, float)) and math.isfinite(spacing) and spacing > 0):
        raise InputError(where, f"swam/spacing is {spacing!r}; expected metres per waypoint step, above 0")
    for name in ("swam/first_frame", "swam/num_frames"):
        value = extra.get(name)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
            raise InputError(where, f"{name} is {value!r}; expected a frame count, 0 or more")
    camera = extra.get("swam/camera")
    if camera:
        try:
            values = json.loads(camera)
            numbers = [float(values[name]) for name in CAMERA_FIELDS]
        except (ValueError, TypeError, KeyError):
            raise InputError(where, f"swam/camera is {camera!r}; expected {{{', '.join(CAMERA_FIELDS)}}}") from None
        if not all(math.isfinite(v) for v in numbers) or min(numbers[:4]) <= 0:
            raise InputError(where, f"swam/camera is {camera}: a size or focal length not finite and above 0")
    starts, goals = extra.get("swam/query_starts") or [], extra.get("swam/query_goals") or []
    if len(starts) != len(goals) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in list(starts) + list(goals)
    ):
        raise InputError(where, f"swam/query_starts {starts} and swam/query_goals {goals}: expected frame pairs")
