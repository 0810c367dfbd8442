"""Unpickling restricted to plain data, for the pickles that navigation datasets ship.

traj_data.pkl and NWM's evaluation index files are ordinary pickles, and an ordinary pickle can
run any code when loaded. This loader constructs only builtin containers, numbers, strings and
numpy arrays; anything else is refused with the file's name.
"""

from __future__ import annotations

import os
import pickle
from typing import Any

from swam_pipeline.errors import InputError

# (module, name) pairs a pickle of plain data and numpy arrays needs, and nothing that executes.
_ALLOWED = {
    ("builtins", "dict"),
    ("builtins", "list"),
    ("builtins", "tuple"),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "int"),
    ("builtins", "float"),
    ("builtins", "complex"),
    ("builtins", "bool"),
    ("builtins", "str"),
    ("builtins", "bytes"),
    ("builtins", "bytearray"),
    ("builtins", "slice"),
    ("collections", "OrderedDict"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("_codecs", "encode"),
}


class RefusedPickleError(pickle.UnpicklingError):
    pass


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise RefusedPickleError(f"refused to construct {module}.{name}")


def load_pickle(path: str | os.PathLike) -> Any:
    """Load a pickle of plain data; raise InputError naming the file if it is unreadable or unsafe."""
    try:
        with open(path, "rb") as f:
            return _RestrictedUnpickler(f).load()
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except RefusedPickleError as error:
        raise InputError(path, f"unsafe pickle ({error})") from None
    except OSError as error:
        raise InputError(path, f"cannot read ({error.strerror or error})") from None
    except (Exception, RecursionError) as error:  # noqa: BLE001 - whatever a damaged or hostile pickle makes the allowed builders raise
        raise InputError(path, f"unreadable pickle ({type(error).__name__}: {str(error)[:200]})") from None
