"""What the reference processing (visualnav-transformer's process_bags.py) does to a raw log.

Samples the image and odometry streams at 4 Hz, centre-crops frames to 4:3 and resizes them, and
cuts the sampled sequence into trajectories of forward motion.
"""

from __future__ import annotations

import array

import numpy as np

from swam_pipeline.datasets.spool import FrameSpool, Spool
from swam_pipeline.imaging import centre_crop, fit_to_size
from swam_pipeline.messages import encode_jpeg

FORWARD_EPSILON = 1e-5  # metres: a step must advance at least this far along the heading (the reference's eps)
GAP_FACTOR = 1.5  # consecutive samples further apart than this many periods start a new trajectory


class SampledLog:
    """One raw log's frames at the sampling rate, before it is cut into trajectories: the frames wait in `spool` (on
    disk), their stamps and poses in compact arrays."""

    def __init__(self, spool: Spool | None = None):
        self.times_ns = array.array("q")
        self.jpeg_frames = FrameSpool(spool or Spool())  # None where the image could not be decoded
        self.x, self.y = array.array("d"), array.array("d")  # metres
        self.yaw = array.array("d")  # radians
        self.unsynchronised = 0  # sampling slots dropped because image and pose were too far apart in time

    def append(self, time_ns: int, jpeg: bytes | None, x: float, y: float, yaw: float) -> None:
        self.times_ns.append(time_ns)
        self.jpeg_frames.append(jpeg)
        self.x.append(x)
        self.y.append(y)
        self.yaw.append(yaw)

    @property
    def position(self) -> np.ndarray:
        """[T, 2] metres."""
        return np.column_stack([np.asarray(self.x, np.float64), np.asarray(self.y, np.float64)]).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self.times_ns)


class RateSampler:
    """The reference's synchronisation: keep the latest image and pose; every `period` of log time, emit the pair.

    A pair whose image and pose are more than `max_skew_ns` apart (a stalled stream) is not
    emitted; the slot is counted as unsynchronised and the gap it leaves later cuts the trajectory.
    """

    def __init__(self, period_ns: int, max_skew_ns: int, start_ns: int):
        self.period_ns, self.max_skew_ns = period_ns, max_skew_ns
        self._slot_ns = start_ns
        self._image = self._pose = None
        self.unsynchronised = 0

    def offer(self, time_ns: int, is_image: bool, payload) -> tuple[int, object, object] | None:
        if is_image:
            self._image = (time_ns, payload)
        else:
            self._pose = (time_ns, payload)
        if time_ns - self._slot_ns < self.period_ns or self._image is None or self._pose is None:
            return None
        self._slot_ns = time_ns
        if abs(self._image[0] - self._pose[0]) > self.max_skew_ns:
            self.unsynchronised += 1
            return None
        return time_ns, self._image[1], self._pose[1]


def prepare_frame(rgb: np.ndarray, size: tuple[int, int]) -> bytes:
    """An RGB frame centre-cropped to exactly 4:3, resized to size = (width, height) and encoded as JPEG."""
    width, height = size
    return encode_jpeg(fit_to_size(centre_crop(rgb[None]), (height, width))[0])


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def forward_runs(log: SampledLog, period_ns: int | None, cut_backward: bool) -> list[tuple[int, int]]:
    """[start, stop) ranges of the sampled frames that form trajectories.

    A trajectory ends where the robot does not move forward (the reference's filter_backwards:
    the step's displacement along the previous heading is below FORWARD_EPSILON; standing still
    counts as not forward) and, when the log has times, where a sampling gap exceeds GAP_FACTOR periods.
    """
    if not len(log):
        return []
    position = np.asarray(log.position, np.float64)
    yaw = np.asarray(log.yaw, np.float64)
    steps = np.diff(position, axis=0)
    keeps = np.ones(len(steps), bool)
    if cut_backward:
        keeps &= steps[:, 0] * np.cos(yaw[:-1]) + steps[:, 1] * np.sin(yaw[:-1]) >= FORWARD_EPSILON
    if period_ns is not None:
        keeps &= np.diff(np.asarray(log.times_ns, np.int64)) <= GAP_FACTOR * period_ns
    runs, start = [], 0
    for i, keep in enumerate(keeps):
        if not keep:
            runs.append((start, i + 1))
            start = i + 1
    runs.append((start, len(position)))
    return [(a, b) for a, b in runs if b - a >= 2]
