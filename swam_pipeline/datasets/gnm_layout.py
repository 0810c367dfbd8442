"""Writing the NWM/GNM on-disk layout (the synthetic world and `swam export-gnm` both write it)."""

from __future__ import annotations

import json
import pathlib
import pickle
from typing import Sequence

import numpy as np

from swam_pipeline.datasets.gnm import CameraIntrinsics
from swam_pipeline.decode import write_depth_png
from swam_pipeline.messages import decode_image, encode_jpeg

_EXTENSIONS = {"jpeg": "jpg", "png": "png"}


def write_trajectory(
    folder: pathlib.Path,
    images: Sequence[tuple[bytes, str] | None],
    position: np.ndarray,
    yaw: np.ndarray,
    depth: Sequence[np.ndarray | None] | None = None,
) -> None:
    """`folder`/{i}.jpg, traj_data.pkl and depth/{i}.png; a frame that is None is left out (its pose should be NaN)."""
    folder.mkdir(parents=True)
    for i, image in enumerate(images):
        if image is None:
            continue
        data, fmt = image
        if fmt not in _EXTENSIONS:  # the layout's readers know JPEG and PNG only
            data, fmt = encode_jpeg(decode_image(data)), "jpeg"
        (folder / f"{i}.{_EXTENSIONS[fmt]}").write_bytes(data)
    if depth is not None:
        (folder / "depth").mkdir()
        for i, depth_map in enumerate(depth):
            if depth_map is not None:
                write_depth_png(folder / "depth" / f"{i}.png", depth_map)
    with open(folder / "traj_data.pkl", "wb") as f:
        pickle.dump({"position": np.asarray(position, np.float64), "yaw": np.asarray(yaw, np.float64)}, f, protocol=4)


def write_splits(
    root: pathlib.Path,
    dataset: str,
    splits: dict[str, Sequence[str]],
    queries: Sequence[tuple[str, int, int]] | None = None,
) -> pathlib.Path:
    """<root>/data_splits/<dataset>/{train,test}/traj_names.txt and, given queries (trajectory, start, goal distance),
    test/navigation_eval.pkl in NWM's (trajectory, start, min_goal, max_goal) format."""
    base = root / "data_splits" / dataset
    for split in ("train", "test"):
        (base / split).mkdir(parents=True)
        (base / split / "traj_names.txt").write_text("".join(f"{name}\n" for name in splits.get(split, ())))
    if queries is not None:
        with open(base / "test" / "navigation_eval.pkl", "wb") as f:
            pickle.dump(
                [(name, int(start), int(distance), int(distance)) for name, start, distance in queries], f, protocol=4
            )
    return base


def write_camera_json(root: pathlib.Path, intrinsics: CameraIntrinsics) -> None:
    fields = ("width", "height", "fx", "fy", "cx", "cy")
    (root / "camera.json").write_text(json.dumps({name: getattr(intrinsics, name) for name in fields}, indent=2))
