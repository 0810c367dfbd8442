"""Reader of the NWM/GNM on-disk layout shared by RECON, SCAND, TartanDrive, SACSoN, GO Stanford,
the synthetic world and any robot's logs processed the same way.

    <root>/<trajectory>/0.jpg ... (T-1).jpg, traj_data.pkl {"position": [T,2], "yaw": [T]}
    <root>/<trajectory>/depth/<i>.png     optional: metric depth, uint16 millimetres, 0 = no return
    <splits>/<dataset>/{train,test}/traj_names.txt
    <splits>/<dataset>/val/traj_names.txt         optional: the validation split (else carved from train)
    <splits>/<dataset>/{val,test}/navigation_eval.pkl   optional: NWM's planning queries,
                                                   a list of (trajectory, start, min_goal, max_goal)
    <root>/camera.json                            optional: pinhole intrinsics {width, height, fx, fy, cx, cy}

<splits> is `<root>/data_splits` when present, else `<root>/../data_splits` (NWM's repository layout).
"""

from __future__ import annotations

import json
import math
import pathlib
import random
import re
from dataclasses import dataclass, field

import numpy as np

from swam_pipeline.datasets.actions import HORIZON
from swam_pipeline.datasets.safe_pickle import load_pickle
from swam_pipeline.datasets.specs import DatasetSpec
from swam_pipeline.errors import InputError, MissingResourceError, is_utf8

SPLITS = ("train", "val", "test")
# Splits whose planning queries are drawn; every choice is made on val, and test is read by scoring alone.
QUERY_SPLITS = ("val", "test")
TRAIN_FRACTION = 0.8  # GNM's data_split.py default
VAL_FRACTION = 0.1  # of the training trajectories, when the dataset has no val split of its own
SPLIT_SEED = 0
DEFAULT_QUERY_COUNT = 100
# Query draws of the two splits use different seeds, so val and test queries are never drawn alike.
QUERY_SEEDS = {"test": 0, "val": 1}

LAYOUT_HELP = (
    "expected the NWM/GNM layout: <DATA_DIR>/<trajectory>/{0,1,...}.jpg and traj_data.pkl "
    "(a dict with 'position' [T,2] in metres and 'yaw' [T] in radians), and optionally "
    "<DATA_DIR>/data_splits/<name>/{train,test}/traj_names.txt"
)
_IMAGE_NAME = re.compile(r"^(\d+)\.(jpg|jpeg|png)$", re.IGNORECASE)


# How far (in waypoint steps of the dataset's spacing, per frame) a pose may lie from the trajectory's median one: a
# robot covers about a step a frame, so a pose much further off is a corrupt value (1e300 m), not motion.
POSE_REACH_STEPS_PER_FRAME = 10.0


def unusable_poses(position: np.ndarray, yaw: np.ndarray, spacing: float) -> list[int]:
    """The frames whose pose cannot be the robot's: not finite, or further from the trajectory's median position than
    POSE_REACH_STEPS_PER_FRAME steps a frame of the whole trajectory (at least 100 m)."""
    finite = np.isfinite(position).all(axis=1) & np.isfinite(yaw)
    if finite.any() and spacing > 0:
        reach = max(100.0, POSE_REACH_STEPS_PER_FRAME * spacing * len(position))
        centre = np.median(position[finite], axis=0)
        with np.errstate(invalid="ignore", over="ignore"):
            finite &= np.linalg.norm(np.where(finite[:, None], position - centre, 0.0), axis=1) <= reach
    return np.flatnonzero(~finite).tolist()


@dataclass
class Trajectory:
    name: str
    folder: pathlib.Path  # the trajectory's folder, or the raw log it was cut from
    position: np.ndarray  # [T, 2] float64, metres, world frame
    yaw: np.ndarray  # [T] float64, radians
    image_paths: list[pathlib.Path | None] | None  # None where the image file is missing; None for in-memory frames
    depth_paths: list[pathlib.Path | None] | None  # None when the dataset ships no depth
    bad_poses: list[int] = field(default_factory=list)  # frames whose pose is unusable (unusable_poses)
    # Frames held in memory (decoded from a raw log or a video and re-encoded as JPEG, or a table's PNG or JPEG
    # bytes), None where a frame could not be read; all of frame_size (width, height) when it is given.
    jpeg_frames: list[bytes | None] | None = None
    frame_size: tuple[int, int] | None = None
    depth_frames: list[np.ndarray | None] | None = None  # in-memory metric depth maps beside jpeg_frames
    pose_source: str = "pose"  # where the poses were read (a LeRobot feature, a log's odometry), for warnings

    @property
    def num_frames(self) -> int:
        return len(self.position)


@dataclass(frozen=True)
class EvalQuery:
    """A planning query: reach the frame `goal_index` of `trajectory` from frame `start_index`."""

    id: str
    trajectory: str
    start_index: int
    goal_index: int


@dataclass(frozen=True)
class CameraIntrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


def draw_query_starts(lengths: dict[str, int], count: int, seed: int, horizon: int = HORIZON) -> list[tuple[str, int]]:
    """`count` (trajectory, start) pairs drawn without replacement from every start with a goal `horizon` frames
    later."""
    starts = [(name, k) for name in sorted(lengths) for k in range(lengths[name] - horizon)]
    return sorted(random.Random(seed).sample(starts, min(count, len(starts))))


def carve_validation(train: list[str]) -> tuple[list[str], list[str]]:
    """(train, val): a deterministic tenth of the training trajectories (at least one) held out for choosing; none
    of fewer than 3."""
    names = sorted(train)
    count = max(1, round(VAL_FRACTION * len(names))) if len(names) >= 3 else 0
    random.Random(SPLIT_SEED + 1).shuffle(names)
    return sorted(names[count:]), sorted(names[:count])


def deterministic_split(names: list[str], dataset: str) -> tuple[dict[str, list[str]], str]:
    """GNM's default split of trajectories without split files: 80/20, shuffled with a fixed seed, then a tenth of
    train held out as val; and a note saying so."""
    names = sorted(names)
    random.Random(SPLIT_SEED).shuffle(names)
    cut = max(1, int(TRAIN_FRACTION * len(names))) if len(names) > 1 else len(names)
    train, val = carve_validation(names[:cut])
    note = (
        f"no data_splits/{dataset} found: made a deterministic {TRAIN_FRACTION:.0%}/{1 - TRAIN_FRACTION:.0%} "
        f"train/test split of {len(names)} trajectories (seed {SPLIT_SEED}) and held {len(val)} training trajectories "
        f"out as val"
    )
    return {"train": train, "val": val, "test": sorted(names[cut:])}, note


class SplitDataset:
    """Trajectories in train, val and test splits, and the planning queries of val and test."""

    spec: DatasetSpec
    splits_dir: pathlib.Path | None = None
    split_note: str = ""
    # Trajectory folders skipped because their names are not valid UTF-8 (the decode stage warns of each).
    unreadable_names: list[str] = []
    _splits: dict[str, list[str]]

    def trajectory_names(self, split: str) -> list[str]:
        return list(self._splits[split])

    def split_of(self) -> dict[str, str]:
        return {name: split for split in SPLITS for name in self._splits[split]}

    def load(self, name: str) -> Trajectory:
        raise NotImplementedError

    def camera_intrinsics(self) -> CameraIntrinsics | None:
        return None

    def eval_queries(
        self, lengths: dict[str, int], count: int = DEFAULT_QUERY_COUNT, split: str = "test", horizon: int = HORIZON
    ) -> tuple[list[EvalQuery], str]:
        """The planning queries of `split` (val or test) and where they came from.

        NWM's predefined `<split>/navigation_eval.pkl` when present; otherwise `count` deterministic
        queries drawn from every valid start of the split's trajectories. `lengths` gives each
        trajectory's frame count. A `horizon` other than the protocol's 8 steps (the long-horizon queries) is
        always drawn, its query ids `<trajectory>/<start>+<horizon>`.
        """
        path = self.splits_dir / split / "navigation_eval.pkl" if self.splits_dir else None
        members = set(self.trajectory_names(split))
        if horizon == HORIZON and path is not None and path.is_file():
            return self._read_nwm_queries(
                path, {name: n for name, n in lengths.items() if name in members}
            ), f"predefined {path}"
        split_lengths = {name: lengths[name] for name in sorted(members) if name in lengths}
        chosen = draw_query_starts(split_lengths, count, QUERY_SEEDS[split], horizon)
        suffix = "" if horizon == HORIZON else f"+{horizon}"
        return [
            EvalQuery(f"{name}/{k}{suffix}", name, k, k + horizon) for name, k in chosen
        ], f"{len(chosen)} drawn with seed {QUERY_SEEDS[split]}"

    @staticmethod
    def _read_nwm_queries(path: pathlib.Path, lengths: dict[str, int]) -> list[EvalQuery]:
        entries = load_pickle(path)
        if not isinstance(entries, (list, tuple)):
            raise InputError(
                path, f"expected a list of (trajectory, start, min_goal, max_goal), got {type(entries).__name__}"
            )
        queries = []
        for i, entry in enumerate(entries):
            if not (isinstance(entry, (list, tuple)) and len(entry) == 4):
                raise InputError(path, f"entry {i} is not a (trajectory, start, min_goal, max_goal) tuple")
            name, start, min_goal, max_goal = entry
            start, min_goal, max_goal = int(start), int(min_goal), int(max_goal)
            if min_goal != max_goal:
                raise InputError(
                    path, f"entry {i}: goal distance {min_goal}..{max_goal}; planning queries need one fixed distance"
                )
            if max_goal != HORIZON:
                raise InputError(
                    path,
                    f"entry {i}: goal distance {max_goal}; the protocol's queries have the goal {HORIZON} steps ahead "
                    f"(longer horizons are drawn by `swam decode --horizons`)",
                )
            if name not in lengths:
                raise InputError(path, f"entry {i}: trajectory {name!r} is not in the split of this file")
            if start + max_goal >= lengths[name]:
                raise InputError(
                    path,
                    f"entry {i}: goal frame {start + max_goal} is past the end of {name} ({lengths[name]} frames)",
                )
            queries.append(EvalQuery(f"{name}/{start}", str(name), start, start + max_goal))
        return queries


class GnmDataset(SplitDataset):
    def __init__(self, spec: DatasetSpec, root: str | pathlib.Path, splits_root: str | pathlib.Path | None = None):
        self.spec = spec
        self.root = pathlib.Path(root)
        if not self.root.is_dir():
            raise MissingResourceError(
                f"dataset '{spec.name}' not found at {self.root}: put it there or point DATA_DIR (--data-dir) at it. "
                f"{LAYOUT_HELP}. To get it: {spec.source}."
            )
        self.splits_dir = self._find_splits(splits_root)
        self.split_note = ""
        self._splits = self._read_splits()

    def _find_splits(self, splits_root) -> pathlib.Path | None:
        candidates = (
            [pathlib.Path(splits_root)]
            if splits_root
            else [self.root / "data_splits", self.root.parent / "data_splits"]
        )
        for candidate in candidates:
            if (candidate / self.spec.name).is_dir():
                return candidate / self.spec.name
        if splits_root:
            raise MissingResourceError(f"no split folder {pathlib.Path(splits_root) / self.spec.name} ({LAYOUT_HELP})")
        return None

    def _all_trajectories(self) -> list[str]:
        names = sorted(p.parent.name for p in self.root.glob("*/traj_data.pkl"))
        self.unreadable_names = [name for name in names if not is_utf8(name)]
        return [name for name in names if is_utf8(name)]

    def _read_splits(self) -> dict[str, list[str]]:
        if self.splits_dir is not None:
            splits = {}
            for split in SPLITS:
                path = self.splits_dir / split / "traj_names.txt"
                if split == "val" and not path.is_file():
                    splits["train"], splits["val"] = carve_validation(splits["train"])
                    self.split_note = (
                        f"no {path}: held {len(splits['val'])} of the {len(splits['train']) + len(splits['val'])} "
                        f"training trajectories out as val (deterministic, seed {SPLIT_SEED + 1})"
                    )
                    continue
                if not path.is_file():
                    raise InputError(path, f"missing split file ({LAYOUT_HELP})")
                try:
                    text = path.read_bytes().decode("utf-8")
                except UnicodeDecodeError as error:
                    raise InputError(path, f"not UTF-8 text (byte {error.start})") from None
                splits[split] = [line.strip() for line in text.splitlines() if line.strip()]
            for first, second in (("train", "val"), ("train", "test"), ("val", "test")):
                shared = sorted(set(splits[first]) & set(splits[second]))
                if shared:
                    raise InputError(
                        self.splits_dir, f"trajectory {shared[0]!r} is in both the {first} and the {second} split"
                    )
            return splits
        names = self._all_trajectories()
        if not names:
            raise InputError(self.root, f"no trajectory folders with a traj_data.pkl ({LAYOUT_HELP})")
        splits, self.split_note = deterministic_split(names, self.spec.name)
        return splits

    def load(self, name: str) -> Trajectory:
        folder = self.root / name
        if not folder.is_dir():
            raise InputError(folder, "trajectory folder listed in the split file does not exist")
        pkl = folder / "traj_data.pkl"
        if not pkl.is_file():
            raise InputError(pkl, "missing traj_data.pkl")
        data = load_pickle(pkl)
        if not isinstance(data, dict) or "position" not in data or "yaw" not in data:
            keys = sorted(map(str, data)) if isinstance(data, dict) else type(data).__name__
            raise InputError(pkl, f"expected a dict with 'position' and 'yaw', got {keys}")
        try:
            position = np.asarray(data["position"], dtype=np.float64)
            yaw = np.asarray(data["yaw"], dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise InputError(pkl, f"position/yaw are not numeric arrays ({error})") from None
        if yaw.ndim == 2 and yaw.shape[1] == 1:  # some RECON files store yaw as [T, 1]
            yaw = yaw[:, 0]
        if position.ndim != 2 or position.shape[1] < 2 or yaw.ndim != 1:
            raise InputError(pkl, f"expected position [T,2] and yaw [T], got {position.shape} and {yaw.shape}")
        position = position[:, :2]
        if len(position) != len(yaw):
            raise InputError(pkl, f"{len(position)} positions but {len(yaw)} yaw values")
        bad_poses = unusable_poses(position, yaw, self.spec.metric_waypoint_spacing)

        images = self._indexed_files(folder)
        if not images:
            raise InputError(folder, "no images ({i}.jpg)")
        last = max(images)
        if last + 1 != len(position):
            raise InputError(
                folder, f"images run to {last}.jpg ({last + 1} frames) but traj_data.pkl has {len(position)} poses"
            )
        image_paths = [images.get(i) for i in range(len(position))]
        depth_paths = None
        if (folder / "depth").is_dir():
            depths = self._indexed_files(folder / "depth")
            depth_paths = [depths.get(i) for i in range(len(position))]
        return Trajectory(name, folder, position, yaw, image_paths, depth_paths, bad_poses)

    @staticmethod
    def _indexed_files(folder: pathlib.Path) -> dict[int, pathlib.Path]:
        files = {}
        for path in folder.iterdir():
            match = _IMAGE_NAME.match(path.name)
            if match:
                files[int(match.group(1))] = path
        return files

    def camera_intrinsics(self) -> CameraIntrinsics | None:
        path = self.root / "camera.json"
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
            intrinsics = CameraIntrinsics(
                int(data["width"]),
                int(data["height"]),
                float(data["fx"]),
                float(data["fy"]),
                float(data["cx"]),
                float(data["cy"]),
            )
        except (ValueError, KeyError, TypeError) as error:
            raise InputError(path, f"expected JSON with width, height, fx, fy, cx, cy ({error})") from None
        for name in ("width", "height", "fx", "fy"):
            value = getattr(intrinsics, name)
            if not (math.isfinite(value) and 0 < value <= 1e6):
                raise InputError(f"{path} {name}", f"expected a finite positive number, not {value!r}")
        for name in ("cx", "cy"):
            if not math.isfinite(getattr(intrinsics, name)):
                raise InputError(f"{path} {name}", f"expected a finite number, not {getattr(intrinsics, name)!r}")
        return intrinsics
