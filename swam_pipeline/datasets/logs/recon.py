"""Raw RECON release files (HDF5), read as visualnav-transformer's process_recon.py reads them.

Each file is one trajectory: `jackal/position` [T, 3] (x, y used), `jackal/yaw` [T] and
`images/rgb_left` [T] (encoded JPEG bytes; raw [T, H, W, 3] arrays are accepted too). The rows are
consecutive samples of the processed 4 Hz dataset: no resampling and no cutting, as the reference.
"""

from __future__ import annotations

import pathlib

import numpy as np

from swam_pipeline.datasets.logs.sampling import SampledLog, prepare_frame
from swam_pipeline.datasets.spool import Spool
from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.messages import decode_image

RECON_KEYS = ("jackal/position", "jackal/yaw", "images/rgb_left")


def _row_rgb(row) -> np.ndarray | None:
    if isinstance(row, np.ndarray) and row.dtype == np.uint8 and row.ndim == 3:
        return row if row.shape[2] == 3 else None
    data = row.tobytes() if isinstance(row, (np.ndarray, np.void)) else bytes(row)
    return decode_image(data)


def read_recon_hdf5(path: pathlib.Path, image_size: tuple[int, int], spool: Spool | None = None) -> SampledLog:
    try:
        import h5py
    except ImportError:
        raise MissingResourceError("reading RECON HDF5 files needs h5py: pip install 'swam-pipeline[logs]'") from None
    try:
        with h5py.File(path, "r") as file:
            missing = [key for key in RECON_KEYS if key not in file]
            if missing:
                raise InputError(
                    path, f"missing {', '.join(missing)} (a raw RECON file holds {', '.join(RECON_KEYS)})"
                )
            position = np.asarray(file["jackal/position"][()], np.float64)
            yaw = np.asarray(file["jackal/yaw"][()], np.float64).reshape(-1)
            images = file["images/rgb_left"]
            if position.ndim != 2 or position.shape[1] < 2:
                raise InputError(path, f"jackal/position has shape {position.shape}; expected [T, 2] or [T, 3]")
            if not len(position) == len(yaw) == len(images):
                raise InputError(
                    path,
                    f"jackal/position has {len(position)} rows, jackal/yaw {len(yaw)}, images/rgb_left {len(images)}",
                )
            if not len(images):
                raise InputError(path, "empty file: no images")
            log = SampledLog(spool)
            for i in range(len(images)):
                rgb = _row_rgb(images[i])
                log.append(
                    i, None if rgb is None else prepare_frame(rgb, image_size), position[i, 0], position[i, 1], yaw[i]
                )
            return log
    except OSError as error:  # h5py's error for a truncated or non-HDF5 file
        raise InputError(path, f"cannot read the HDF5 file ({error})") from None
