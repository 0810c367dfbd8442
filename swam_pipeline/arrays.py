"""Arrays on disk, written row by row and read by rows: what a dataset larger than memory is held in.

A column is a standard `.npy` file (np.load opens it, with mmap_mode too). It is written by appending rows, its header
(which holds the row count) filled in when it is closed, and its CRC-32 and size recorded by the writer. Reading
gathers rows with pread into a fresh array: nothing is mapped, so a reader's resident memory is what it asked for, not
the pages of the file it touched.
"""

from __future__ import annotations

import array
import ast
import os
import pathlib
import zlib
from collections.abc import Sequence

import numpy as np

from swam_pipeline.errors import InputError

# Room for the header of any array written here: magic (6), version (2), header length (2) and the header's dict.
HEADER_BYTES = 256
_MAGIC = b"\x93NUMPY\x01\x00"


def _header(shape: tuple, dtype: np.dtype) -> bytes:
    text = repr({"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": tuple(shape)})
    body = text.encode("latin1")
    room = HEADER_BYTES - len(_MAGIC) - 2
    if len(body) + 1 > room:
        raise ValueError(f"an array of shape {shape} has a header longer than {HEADER_BYTES} bytes")
    return _MAGIC + room.to_bytes(2, "little") + body + b" " * (room - len(body) - 1) + b"\n"


class RowWriter:
    """Appends rows of one shape and dtype (taken from the first rows when not given) to a `.npy` file.

    `target` is a path, or an open binary file (an unlinked scratch file) that the writer leaves open."""

    def __init__(self, target: str | os.PathLike | object, row_shape: tuple | None = None, dtype=None):
        if isinstance(target, (str, os.PathLike)):
            self.path, self._file, self._owned = pathlib.Path(target), open(target, "wb"), True
        else:
            self.path, self._file, self._owned = None, target, False
        self.row_shape = None if row_shape is None else tuple(row_shape)
        self.dtype = None if dtype is None else np.dtype(dtype)
        self.rows = 0
        self._crc = 0
        self._file.write(b"\0" * HEADER_BYTES)

    def append(self, rows: np.ndarray) -> None:
        """Rows [k, *row_shape]."""
        rows = np.asarray(rows)
        if self.row_shape is None:
            self.row_shape = tuple(rows.shape[1:])
        if self.dtype is None:
            self.dtype = rows.dtype
        if tuple(rows.shape[1:]) != self.row_shape:
            raise ValueError(f"rows of shape {tuple(rows.shape[1:])}, the column's are {self.row_shape}")
        data = np.ascontiguousarray(rows, dtype=self.dtype).tobytes()
        self._file.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self.rows += len(rows)

    def append_row(self, row) -> None:
        self.append(np.asarray(row)[None])

    def close(self) -> dict:
        """Writes the header; returns what a reader checks the file against (shape, dtype, size, CRC-32)."""
        if self.row_shape is None:
            raise ValueError("a column with no rows and no row shape")
        shape = (self.rows, *self.row_shape)
        self._file.flush()
        end = self._file.tell()
        self._file.seek(0)
        self._file.write(_header(shape, self.dtype))
        self._file.flush()
        if self._owned:
            os.fsync(self._file.fileno())
            self._file.close()
        else:
            self._file.seek(end)
        return {
            "shape": list(shape),
            "dtype": np.lib.format.dtype_to_descr(self.dtype),
            "bytes": end,
            "crc32": self._crc,
        }


def write_column(path: pathlib.Path, array: np.ndarray) -> dict:
    """A whole array written as one column."""
    writer = RowWriter(path, array.shape[1:], array.dtype)
    writer.append(array)
    return writer.close()


class RowReader:
    """The rows of a `.npy` file (or of an open scratch file a RowWriter wrote), read with pread on demand.

    `reader[i]`, `reader[a:b]`, `reader[index_array]` (any shape: the result is [*index.shape, *row_shape]) and
    np.asarray(reader) (all of it) return arrays of their own."""

    def __init__(self, source: str | os.PathLike | int, expected: dict | None = None):
        if isinstance(source, int):
            self.path, self._fd = None, os.dup(source)
        else:
            self.path = pathlib.Path(source)
            try:
                self._fd = os.open(self.path, os.O_RDONLY)
            except OSError as error:
                raise InputError(self.path, f"cannot read ({error.strerror})") from None
        self.shape, self.dtype, self._offset = _read_header(self._fd, self.path)
        self.row_shape = self.shape[1:]
        self._row_bytes = int(np.prod(self.row_shape, dtype=np.int64)) * self.dtype.itemsize
        size = os.fstat(self._fd).st_size
        if size < self._offset + self.shape[0] * self._row_bytes:
            raise InputError(self.path or "scratch column", f"truncated: {size} bytes for {self.shape}")
        if expected is not None:
            shape, dtype = tuple(expected["shape"]), np.lib.format.descr_to_dtype(expected["dtype"])
            if shape != self.shape or dtype != self.dtype or size != expected["bytes"]:
                raise InputError(
                    self.path, f"holds {self.shape} {self.dtype} in {size} bytes, its manifest says {shape} {dtype}"
                )

    def __len__(self) -> int:
        return self.shape[0]

    def __getstate__(self):
        if self.path is None:
            raise TypeError("a scratch column cannot be sent to another process")
        return {"path": self.path}

    def __setstate__(self, state):
        self.__init__(state["path"])

    def __del__(self):
        fd = getattr(self, "_fd", None)
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass

    def _read(self, out: np.ndarray, start: int, count: int) -> None:
        view = memoryview(out).cast("B")
        offset, done = self._offset + start * self._row_bytes, 0
        while done < len(view):
            got = os.preadv(self._fd, [view[done:]], offset + done)
            if got <= 0:
                raise InputError(self.path or "scratch column", f"truncated at row {start + done // self._row_bytes}")
            done += got

    def _run(self, start: int, count: int) -> np.ndarray:
        out = np.empty((count, *self.row_shape), self.dtype)
        if count:
            self._read(out, start, count)
        return out

    def __getitem__(self, index) -> np.ndarray:
        rows = len(self)
        if isinstance(index, (int, np.integer)):
            i = int(index) + rows if index < 0 else int(index)
            if not 0 <= i < rows:
                raise IndexError(f"row {index} of {rows}")
            return self._run(i, 1)[0]
        if isinstance(index, slice):
            start, stop, step = index.indices(rows)
            if step == 1:
                return self._run(start, max(0, stop - start))
            index = np.arange(start, stop, step)
        index = np.asarray(index)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        flat = index.reshape(-1).astype(np.int64)
        flat = np.where(flat < 0, flat + rows, flat)
        if flat.size and (flat.min() < 0 or flat.max() >= rows):
            raise IndexError(f"rows out of range of {rows}")
        unique, inverse = np.unique(flat, return_inverse=True)
        gathered = np.empty((len(unique), *self.row_shape), self.dtype)
        # one read per run of consecutive rows: a segment's frames lie side by side
        cuts = np.flatnonzero(np.diff(unique) != 1) + 1
        for begin, end in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(unique)]])):
            if end > begin:
                self._read(gathered[begin:end], int(unique[begin]), int(end - begin))
        return gathered[inverse.reshape(-1)].reshape(*index.shape, *self.row_shape)

    def __array__(self, dtype=None, copy=None):
        whole = self._run(0, len(self))
        return whole if dtype is None else whole.astype(dtype)

    def crc32(self) -> int:
        """The CRC-32 of the rows (what RowWriter.close recorded), read through in blocks."""
        crc, offset, end = 0, self._offset, self._offset + len(self) * self._row_bytes
        while offset < end:
            block = os.pread(self._fd, min(1 << 22, end - offset), offset)
            if not block:
                raise InputError(self.path or "scratch column", "truncated")
            crc, offset = zlib.crc32(block, crc), offset + len(block)
        return crc


def _read_header(fd: int, path) -> tuple[tuple, np.dtype, int]:
    head = os.pread(fd, HEADER_BYTES * 16, 0)
    where = path or "scratch column"
    if head[:6] != _MAGIC[:6] or len(head) < 10:
        raise InputError(where, "not a .npy array (no magic)")
    major = head[6]
    if major == 1:
        length, start = int.from_bytes(head[8:10], "little"), 10
    elif major in (2, 3):
        length, start = int.from_bytes(head[8:12], "little"), 12
    else:
        raise InputError(where, f".npy version {major} is not supported")
    try:
        header = ast.literal_eval(head[start : start + length].decode("latin1"))
        dtype = np.lib.format.descr_to_dtype(header["descr"])
        shape = tuple(int(v) for v in header["shape"])
    except (ValueError, SyntaxError, KeyError, TypeError):
        raise InputError(where, "corrupt .npy header") from None
    if header.get("fortran_order") or dtype.hasobject or not shape:
        raise InputError(where, "not an array of rows this project writes (object, Fortran order or a scalar)")
    return shape, dtype, start + length


def gather_ranges(values, starts: np.ndarray, stops: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the items values[starts[i]:stops[i]] one after another, the offsets that cut them again), read a slice per run
    of items that follow one another in `values` (a split's segments mostly do): no index array of a position per
    value, which for a blob of bytes took 8 times the blob."""
    starts, stops = np.asarray(starts, np.int64).reshape(-1), np.asarray(stops, np.int64).reshape(-1)
    cut = np.concatenate([[0], np.cumsum(stops - starts)]).astype(np.int64)
    if not len(starts):
        return values[0:0], cut
    breaks = np.flatnonzero(starts[1:] != stops[:-1]) + 1
    firsts, lasts = np.concatenate([[0], breaks]), np.concatenate([breaks, [len(starts)]]) - 1
    pieces = [values[int(starts[a]) : int(stops[b])] for a, b in zip(firsts, lasts)]
    if len(pieces) > 1:
        return np.concatenate(pieces), cut
    # a slice of an array in memory is a view of all of it: a copy, so that the rows taken do not keep it alive
    return (pieces[0] if isinstance(values, RowReader) else np.array(pieces[0])), cut


class Ragged(Sequence):
    """Rows of different lengths: item r is values[starts[r]:stops[r]] (`values` an array or a RowReader), as a torch
    tensor, a numpy array or a list (`item`). take() is a view (nothing is read); materialize() reads its values."""

    def __init__(self, values, starts: np.ndarray, stops: np.ndarray, item: str = "tensor"):
        if item not in ("tensor", "numpy", "list"):
            raise ValueError(f"item {item!r}")
        self.values, self.item = values, item
        self.starts, self.stops = np.asarray(starts, np.int64), np.asarray(stops, np.int64)

    @classmethod
    def from_offsets(cls, values, offsets: np.ndarray, item: str = "tensor") -> "Ragged":
        offsets = np.asarray(offsets, np.int64)
        return cls(values, offsets[:-1], offsets[1:], item)

    @classmethod
    def from_lengths(cls, values, lengths: np.ndarray, item: str = "tensor") -> "Ragged":
        return cls.from_offsets(values, np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]), item)

    @classmethod
    def from_list(cls, items: list, item: str = "tensor", dtype=None, row_shape: tuple = ()) -> "Ragged":
        arrays = [np.asarray(i.numpy() if hasattr(i, "numpy") else i, dtype) for i in items]
        values = np.concatenate(arrays) if arrays else np.zeros((0, *row_shape), dtype or np.float32)
        return cls.from_lengths(values, [len(a) for a in arrays], item)

    def __len__(self) -> int:
        return len(self.starts)

    @property
    def lengths(self) -> np.ndarray:
        return self.stops - self.starts

    def __getitem__(self, row: int):
        row = int(row)
        if not -len(self) <= row < len(self):
            raise IndexError(f"row {row} of {len(self)}")
        row %= len(self)
        values = self.values[int(self.starts[row]) : int(self.stops[row])]
        if self.item == "list":
            return values.tolist()
        if self.item == "numpy":
            return values
        import torch

        return torch.from_numpy(np.array(values))

    def __iter__(self):
        return (self[r] for r in range(len(self)))

    def take(self, rows) -> "Ragged":
        rows = np.asarray(rows, np.int64)
        return Ragged(self.values, self.starts[rows], self.stops[rows], self.item)

    def materialize(self) -> "Ragged":
        """The same rows with their values read into an array of their own, one after another."""
        values, offsets = gather_ranges(self.values, self.starts, self.stops)
        return Ragged.from_offsets(values, offsets, self.item)

    def concatenated(self) -> np.ndarray:
        """Every row's values, one after another."""
        return np.asarray(gather_ranges(self.values, self.starts, self.stops)[0])

    def stacked(self, rows) -> np.ndarray:
        """[len(rows), L, ...] the rows at `rows`, all of one length L."""
        rows = np.asarray(rows, np.int64)
        lengths = self.lengths[rows]
        if len(rows) and (lengths != lengths[0]).any():
            raise ValueError("rows of different lengths")
        width = int(lengths[0]) if len(rows) else 0
        return self.values[self.starts[rows][:, None] + np.arange(width)]


class Strings(Sequence):
    """Strings stored as UTF-8 bytes in `blob` (an array or a RowReader), item r at blob[starts[r]:stops[r]]: no Python
    object per string until one is read."""

    def __init__(self, blob, starts: np.ndarray, stops: np.ndarray):
        self.blob = blob if isinstance(blob, RowReader) else np.asarray(blob, np.uint8)
        self.starts, self.stops = np.asarray(starts, np.int64), np.asarray(stops, np.int64)

    @classmethod
    def from_lengths(cls, blob, lengths: np.ndarray, *args):
        offsets = np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)])
        return cls(blob, offsets[:-1], offsets[1:], *args)

    @staticmethod
    def _encoded(items: list[bytes]) -> tuple[np.ndarray, list[int]]:
        return np.frombuffer(b"".join(items), np.uint8), [len(e) for e in items]

    @classmethod
    def from_list(cls, items: list[str]) -> "Strings":
        return cls.from_lengths(*cls._encoded([s.encode("utf-8", "surrogateescape") for s in items]))

    def __len__(self) -> int:
        return len(self.starts)

    def _bytes(self, row: int) -> bytes:
        row = int(row)
        if not -len(self) <= row < len(self):
            raise IndexError(f"item {row} of {len(self)}")
        row %= len(self)
        return self.blob[int(self.starts[row]) : int(self.stops[row])].tobytes()

    def __getitem__(self, row: int) -> str:
        return self._bytes(row).decode("utf-8", "surrogateescape")

    def __iter__(self):
        return (self[r] for r in range(len(self)))

    def __add__(self, other):
        return list(self) + list(other)

    def __eq__(self, other):
        return isinstance(other, (Sequence, Strings)) and list(self) == list(other)

    __hash__ = None

    def _taken(self, rows):
        rows = np.asarray(rows, np.int64)
        blob, offsets = gather_ranges(self.blob, self.starts[rows], self.stops[rows])
        return blob, offsets[:-1], offsets[1:]

    def take(self, rows) -> "Strings":
        """The items at `rows`, their bytes read into a blob of their own."""
        return Strings(*self._taken(rows))


class Protos(Strings):
    """Serialized protobuf messages of one type, decoded when read."""

    def __init__(self, blob, starts: np.ndarray, stops: np.ndarray, message_type):
        super().__init__(blob, starts, stops)
        self.message_type = message_type

    @classmethod
    def from_messages(cls, messages: list, message_type) -> "Protos":
        return cls.from_lengths(*cls._encoded([m.SerializeToString() for m in messages]), message_type)

    def __getitem__(self, row: int):
        return self.message_type.FromString(self._bytes(row))

    def take(self, rows) -> "Protos":
        return Protos(*self._taken(rows), self.message_type)


class StringsBuilder:
    """Gathers strings (or serialized messages) as bytes in one buffer, to become Strings (or Protos) at the end."""

    def __init__(self):
        self.blob, self.lengths = bytearray(), array.array("q")

    def add(self, item: str | bytes) -> None:
        data = item.encode("utf-8", "surrogateescape") if isinstance(item, str) else item
        self.blob += data
        self.lengths.append(len(data))

    def __len__(self) -> int:
        return len(self.lengths)

    def strings(self) -> Strings:
        return Strings.from_lengths(np.frombuffer(bytes(self.blob), np.uint8), np.asarray(self.lengths, np.int64))

    def protos(self, message_type) -> Protos:
        return Protos.from_lengths(
            np.frombuffer(bytes(self.blob), np.uint8), np.asarray(self.lengths, np.int64), message_type
        )


class RaggedBuilder:
    """Gathers rows of numbers of different lengths compactly, to become a Ragged at the end."""

    def __init__(self, typecode: str = "q"):
        self.values, self.lengths = array.array(typecode), array.array("q")

    def add(self, row) -> None:
        self.values.extend(row)
        self.lengths.append(len(row))

    def ragged(self, item: str = "list") -> Ragged:
        values = np.frombuffer(self.values, self.values.typecode) if self.values else np.zeros(0, self.values.typecode)
        return Ragged.from_lengths(values.copy(), np.asarray(self.lengths, np.int64), item)


def scratch_file(near: pathlib.Path | None):
    """An unlinked file for data too large for memory: beside `near` (the data it is derived from, or the output it
    is for; /tmp may be held in memory), in the system's temporary folder ($TMPDIR) when `near` is None or not
    writable. Gone when closed, or when the process ends however it ends."""
    import tempfile

    if near is not None:
        try:
            return tempfile.TemporaryFile(dir=near)
        except OSError:
            pass
    return tempfile.TemporaryFile()
