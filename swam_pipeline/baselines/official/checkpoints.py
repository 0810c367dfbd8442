"""Reading the released checkpoints without running their code.

The three file forms the reference repositories save:

- `nomad.pth`: a plain state dict;
- `gnm_large.pth`, `vint.pth`: `{"model": <a pickled nn.Module>, ...}` (the module possibly inside DataParallel);
- NWM's `cdit_*.pth.tar`: `{"model": ..., "ema": <state dict>, "opt": ..., "args": <argparse.Namespace>, ...}`.

Every file is read by torch.load through a restricted unpickler: tensors are rebuilt by torch's own tensor builders;
every other class or function the pickle names (the reference's modules, torch's layers, argparse's Namespace) becomes
an inert record of the state it was given, never imported and never called. A pickled module's parameters and
persistent buffers are then read out of those records as a state dict, which loads into our class strictly.
"""

from __future__ import annotations

import _compat_pickle
import collections
import os
import pathlib
import pickle
import types
import zipfile
from typing import Any

import torch

from swam_pipeline.errors import InputError

# The globals rebuilt for real: containers and torch's tensor builders (the storages come through torch.load's own
# persistent loading, not through this list).
_REBUILT = {
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("torch._utils", "_rebuild_tensor_v2"): torch._utils._rebuild_tensor_v2,
    ("torch._utils", "_rebuild_parameter"): torch._utils._rebuild_parameter,
    ("torch._utils", "_rebuild_parameter_with_state"): torch._utils._rebuild_parameter_with_state,
    ("torch", "Size"): torch.Size,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("builtins", "tuple"): tuple,
    ("builtins", "list"): list,
    ("builtins", "dict"): dict,
    ("builtins", "slice"): slice,
}


class Recorded:
    """What a pickle built of a class we do not run: the arguments it was called with and the state it was given."""

    qualified_name = "?"
    # Defaults for an instance a pickle made with cls.__new__ alone (NEWOBJ), which never runs __init__.
    args: tuple = ()
    kwargs: dict = {}
    state: Any = None

    def __init__(self, *args: Any, **kwargs: Any):
        self.args, self.kwargs, self.state = args, kwargs, None

    def __setstate__(self, state: Any) -> None:
        self.state = state

    # A subclass of dict or list is filled item by item after it is made (pickle's SETITEMS, APPENDS).
    def __setitem__(self, key: Any, value: Any) -> None:
        self.__dict__.setdefault("items", {})[key] = value

    def append(self, value: Any) -> None:
        self.__dict__.setdefault("elements", []).append(value)

    def extend(self, values: Any) -> None:
        self.__dict__.setdefault("elements", []).extend(values)

    def __call__(self, *args: Any, **kwargs: Any) -> Recorded:
        return _recorded_class(self.qualified_name + "()")(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<{self.qualified_name} as recorded>"


_RECORDED_CLASSES: dict[str, type] = {}


def _recorded_class(qualified_name: str) -> type:
    if qualified_name not in _RECORDED_CLASSES:
        _RECORDED_CLASSES[qualified_name] = type(
            qualified_name.rsplit(".", 1)[-1], (Recorded,), {"qualified_name": qualified_name}
        )
    return _RECORDED_CLASSES[qualified_name]


class _RecordingUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        # Protocol 2 (torch.save's) writes Python 2's names (`__builtin__.set`); pickle's find_class maps them back.
        module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        if (module, name) in _REBUILT:
            return _REBUILT[(module, name)]
        return _recorded_class(f"{module}.{name}")


# torch.load takes a pickle module: this one is pickle with the unpickler above.
recording_pickle = types.ModuleType("recording_pickle")
recording_pickle.Unpickler = _RecordingUnpickler
recording_pickle.load = lambda file, **kwargs: _RecordingUnpickler(file, **kwargs).load()
recording_pickle.__dict__.update(
    {name: getattr(pickle, name) for name in ("Pickler", "dump", "dumps", "loads", "UnpicklingError")}
)


def read_checkpoint(path: str | os.PathLike) -> Any:
    """The object a checkpoint file holds, its tensors on the CPU and every other class as a `Recorded`."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        return torch.load(path, map_location="cpu", pickle_module=recording_pickle, weights_only=False)
    except (
        pickle.UnpicklingError,
        zipfile.BadZipFile,
        EOFError,
        RuntimeError,
        ValueError,
        KeyError,
        TypeError,
    ) as error:
        raise InputError(
            path, f"not a readable torch checkpoint ({type(error).__name__}: {str(error)[:200]})"
        ) from None


def _module_state(record: Any) -> dict:
    if not isinstance(record, Recorded) or not isinstance(record.state, dict) or "_modules" not in record.state:
        raise ValueError(f"{record!r} is not a pickled torch module")
    return record.state


def module_state_dict(record: Any) -> dict[str, torch.Tensor]:
    """The state dict of a pickled nn.Module read as a `Recorded`: parameters and persistent buffers, named as
    `module.state_dict()` names them; a DataParallel wrapper's `module.` dropped, as the reference loader drops it."""
    state = _module_state(record)
    if (
        record.qualified_name.rsplit(".", 1)[-1] in ("DataParallel", "DistributedDataParallel")
        and "module" in state["_modules"]
    ):
        return module_state_dict(state["_modules"]["module"])
    tensors: dict[str, torch.Tensor] = {}

    def walk(module_state: dict, prefix: str) -> None:
        for name, parameter in (module_state.get("_parameters") or {}).items():
            if parameter is not None:
                tensors[prefix + name] = parameter.detach()
        skipped = module_state.get("_non_persistent_buffers_set") or set()
        for name, buffer in (module_state.get("_buffers") or {}).items():
            if buffer is not None and name not in skipped:
                tensors[prefix + name] = buffer
        for name, child in (module_state.get("_modules") or {}).items():
            if child is not None:
                walk(_module_state(child), f"{prefix}{name}.")

    walk(state, "")
    return tensors


def released_state_dict(path: str | os.PathLike, form: str) -> dict[str, torch.Tensor]:
    """The weights of a released file of `form`: "state_dict" (NoMaD), "pickled_module" (GNM, ViNT:
    checkpoint["model"]) or "ema" (NWM: checkpoint["ema"])."""
    checkpoint = read_checkpoint(path)
    try:
        if form == "state_dict":
            weights = checkpoint
        elif form == "pickled_module":
            weights = module_state_dict(checkpoint["model"])
        elif form == "ema":
            weights = checkpoint["ema"]
        else:
            raise ValueError(f"unknown checkpoint form {form!r}")
    except (KeyError, TypeError, ValueError) as error:
        raise InputError(path, f"not a {form.replace('_', ' ')} checkpoint ({error})") from None
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise InputError(
            path, f"not a {form.replace('_', ' ')} checkpoint (its weights are not a name -> tensor mapping)"
        )
    return dict(weights)


def load_strictly(
    model: torch.nn.Module, weights: dict[str, torch.Tensor], path: str | os.PathLike
) -> torch.nn.Module:
    """`model` with `weights` loaded, every key present and none left over, every shape equal; else an InputError
    naming the file and the first differences."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(weights))
    unexpected = sorted(set(weights) - set(expected))
    reshaped = sorted(k for k in set(expected) & set(weights) if tuple(expected[k].shape) != tuple(weights[k].shape))
    if missing or unexpected or reshaped:
        parts = [
            f"{label} {len(keys)} ({', '.join(keys[:3])}{', ...' if len(keys) > 3 else ''})"
            for label, keys in (("missing", missing), ("unexpected", unexpected), ("of another shape", reshaped))
            if keys
        ]
        raise InputError(path, f"does not fit {type(model).__name__}({_config_text(model)}): keys " + "; ".join(parts))
    non_finite = [k for k, v in weights.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if non_finite:
        raise InputError(path, f"non-finite values in {len(non_finite)} tensors ({', '.join(non_finite[:3])})")
    model.load_state_dict(weights, strict=True)
    return model.eval()


def _config_text(model: torch.nn.Module) -> str:
    config = getattr(model, "config", None)
    if not config:
        return ""
    return ", ".join(f"{k}={v}" for k, v in config.items() if not k.startswith("_"))
