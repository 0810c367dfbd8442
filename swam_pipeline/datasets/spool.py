"""A reader's frames kept on disk, not in memory, until decode writes them.

Raw logs and LeRobot videos are decoded (and their frames re-encoded) before their trajectories are cut and split, so a
reader holds every frame of the dataset at once: in a Spool, an unlinked scratch file, they take disk, not memory. A
FrameSpool is one trajectory's frames there, a list of bytes (or None where a frame is unusable) indexed as the list
was, each read back (and decoded, a depth PNG into its metric map) when decode asks for it.
"""

from __future__ import annotations

import array
import os
import pathlib
from collections.abc import Sequence


from swam_pipeline.arrays import scratch_file

_ABSENT = -1


class Spool:
    """An append-only scratch file of byte strings (gone when closed or when the process ends)."""

    def __init__(self, near: str | os.PathLike | None = None):
        self._file = scratch_file(None if near is None else pathlib.Path(near))
        self._end = 0

    def store(self, data: bytes) -> int:
        offset = self._end
        os.pwrite(self._file.fileno(), data, offset)
        self._end += len(data)
        return offset

    def load(self, offset: int, length: int) -> bytes:
        data = os.pread(self._file.fileno(), length, offset)
        if len(data) != length:
            raise OSError(f"spool file cut short at {offset} (read {len(data)} of {length} bytes)")
        return data

    @property
    def bytes_stored(self) -> int:
        return self._end

    def close(self) -> None:
        self._file.close()


class FrameSpool(Sequence):
    """A list of optional byte strings held in a Spool: only each one's offset and length are in memory. `decode`
    turns an item's bytes into what reading it gives (a depth PNG into its metric map, None where it is unreadable)."""

    def __init__(self, spool: Spool, length: int = 0, decode=None):
        self.spool, self.decode = spool, decode
        self._offsets = array.array("q", [0] * length)
        self._lengths = array.array("q", [_ABSENT] * length)

    def _encode(self, item) -> bytes:
        return bytes(item)

    def _decode(self, data: bytes):
        return data if self.decode is None else self.decode(data)

    def append(self, item) -> None:
        self._offsets.append(0)
        self._lengths.append(_ABSENT)
        self[len(self) - 1] = item

    def __setitem__(self, index: int, item) -> None:
        index = range(len(self))[index]
        if item is None:
            self._lengths[index] = _ABSENT
            return
        data = self._encode(item)
        self._offsets[index], self._lengths[index] = self.spool.store(data), len(data)

    def __len__(self) -> int:
        return len(self._lengths)

    def __eq__(self, other) -> bool:
        return isinstance(other, Sequence) and len(self) == len(other) and all(a == b for a, b in zip(self, other))

    __hash__ = None

    def __getitem__(self, index):
        if isinstance(index, slice):
            view = type(self)(self.spool, decode=self.decode)
            view._offsets, view._lengths = self._offsets[index], self._lengths[index]
            return view
        index = range(len(self))[index]
        length = self._lengths[index]
        return None if length == _ABSENT else self._decode(self.spool.load(self._offsets[index], length))
