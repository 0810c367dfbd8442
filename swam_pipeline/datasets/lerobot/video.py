"""Video files of a LeRobot dataset, through PyAV (FFmpeg): AV1 and H.264 decoded, written as LeRobot writes them."""

from __future__ import annotations

import os
import pathlib
from typing import Iterator

import numpy as np

from swam_pipeline.errors import InputError, MissingResourceError

# LeRobot's encode_video_frames defaults: a keyframe every 2 frames, so a frame is reached without decoding far.
CODECS = {"av1": "libsvtav1", "h264": "libx264"}
DEFAULT_CODEC = "av1"
GOP = 2
CRF = {"av1": 30, "h264": 23}


def require_av():
    """PyAV, once pyarrow is known to be there too (the `lerobot` extra holds both)."""
    try:
        import av
        import pyarrow  # noqa: F401
    except ImportError:
        raise MissingResourceError(
            "LeRobot datasets need PyAV and pyarrow: pip install 'swam-pipeline[lerobot]'"
        ) from None
    return av


class VideoWriter:
    """An mp4 written frame by frame: frame number n is shown at n / fps seconds (numbers increase; gaps allowed)."""

    def __init__(self, path: pathlib.Path, fps: float, codec: str = DEFAULT_CODEC):
        from fractions import Fraction

        self.av = require_av()
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration to stderr otherwise
        if codec not in CODECS:
            raise ValueError(f"unknown codec {codec!r}; choose one of {', '.join(CODECS)}")
        self.path, self.codec, self.rate = path, codec, Fraction(fps).limit_denominator(1001)
        self.container = self.av.open(str(path), "w")
        self.stream = None
        self._scheduling = _scheduling()

    def add(self, number: int, rgb: np.ndarray) -> None:
        if self.stream is None:
            height, width = rgb.shape[:2]
            if width % 2 or height % 2:
                raise InputError(self.path, f"{width}x{height} frames: the video codecs need an even width and height")
            stream = self.container.add_stream(CODECS[self.codec], rate=self.rate)
            stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
            stream.time_base = 1 / self.rate
            preset = {"preset": "12"} if self.codec == "av1" else {}
            stream.options = {"g": str(GOP), "crf": str(CRF[self.codec]), **preset}
            self.stream = stream
        frame = self.av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb, dtype=np.uint8), format="rgb24")
        frame.pts = int(number)
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        _restore(self._scheduling)

    def close(self) -> None:
        if self.stream is not None:
            for packet in self.stream.encode():
                self.container.mux(packet)
        self.container.close()
        _restore(self._scheduling)


def _scheduling():
    """This thread's scheduling policy and priority (None where the platform has none)."""
    return (os.sched_getscheduler(0), os.sched_getparam(0)) if hasattr(os, "sched_getscheduler") else None


def _restore(scheduling) -> None:
    """Put this thread back under `scheduling`: SVT-AV1 (libsvtav1) moves the thread that starts it to SCHED_FIFO 99
    when it may (as root), and every later stage and child process of the same `swam` would then starve the machine."""
    if scheduling is not None and _scheduling()[0] != scheduling[0]:
        os.sched_setscheduler(0, *scheduling)


def decode_video(
    path: pathlib.Path, start_s: float = 0.0, end_s: float | None = None
) -> Iterator[tuple[float, np.ndarray]]:
    """(time in seconds, RGB uint8 [H, W, 3]) of the file's frames from `start_s` to `end_s` (inclusive, with half a
    millisecond to spare); InputError when the file is missing or cannot be decoded."""
    av = require_av()
    if not path.is_file():
        raise InputError(path, "missing video file")
    slack = 5e-4
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise InputError(path, "no video stream")
            stream = container.streams.video[0]
            if start_s > slack:
                container.seek(int((start_s - slack) / stream.time_base), stream=stream, backward=True)
            for frame in container.decode(stream):
                if frame.pts is None:
                    continue
                time_s = float(frame.pts * stream.time_base)
                if time_s < start_s - slack:
                    continue
                if end_s is not None and time_s > end_s + slack:
                    break
                yield time_s, frame.to_ndarray(format="rgb24")
    except av.error.FFmpegError as error:
        raise InputError(path, f"cannot decode the video ({error})") from None


def video_info(path: pathlib.Path) -> dict:
    """The `info` a LeRobot video feature carries (LeRobot's get_video_info)."""
    av = require_av()
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": False,
        }
