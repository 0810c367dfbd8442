"""numpy / torch arrays <-> swam.Tensor messages."""

from __future__ import annotations

import numpy as np

from swam_pipeline.proto.swam.tensor_pb2 import Tensor

_TO_PROTO = {
    np.dtype("float32"): Tensor.FLOAT32,
    np.dtype("float16"): Tensor.FLOAT16,
    np.dtype("float64"): Tensor.FLOAT64,
    np.dtype("int64"): Tensor.INT64,
    np.dtype("int32"): Tensor.INT32,
    np.dtype("uint8"): Tensor.UINT8,
    np.dtype("bool"): Tensor.BOOL,
}
_TO_NUMPY = {code: dtype.newbyteorder("<") for dtype, code in _TO_PROTO.items()}


def to_tensor(array, name: str = "", dtype: str | None = None) -> Tensor:
    """A C-ordered little-endian copy of `array` (a numpy array or a torch tensor), optionally cast."""
    if hasattr(array, "detach"):
        array = array.detach().cpu().numpy()
    array = np.asarray(array, dtype=dtype)
    if array.dtype not in _TO_PROTO:
        raise TypeError(f"no swam.Tensor dtype for {array.dtype}")
    data = np.ascontiguousarray(array, dtype=array.dtype.newbyteorder("<")).tobytes()
    return Tensor(name=name, shape=list(array.shape), dtype=_TO_PROTO[array.dtype], data=data)


def from_tensor(tensor: Tensor) -> np.ndarray:
    """The array a swam.Tensor holds (read-only view of the message bytes)."""
    if tensor.dtype not in _TO_NUMPY:
        raise ValueError(f"tensor {tensor.name!r}: unsupported dtype {Tensor.DType.Name(tensor.dtype)}")
    dtype = _TO_NUMPY[tensor.dtype]
    expected = int(np.prod(tensor.shape)) * dtype.itemsize
    if len(tensor.data) != expected:
        raise ValueError(
            f"tensor {tensor.name!r}: {len(tensor.data)} bytes for shape {list(tensor.shape)} of {dtype} ({expected} "
            f"expected)"
        )
    return np.frombuffer(tensor.data, dtype=dtype).reshape(tuple(tensor.shape))
