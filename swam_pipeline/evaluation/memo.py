"""A JSON memo of costly evaluation parts (frame metrics, diagnostics), each kept with the digest of its inputs.

A memo is a derived file that anyone can edit: a value is reused only when its inputs' digest is the
same, it matches the checksum written with it and every number in it is finite; otherwise it is
computed again before anything is written.
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
from typing import Any, Callable

from swam_pipeline.atomic import atomic_write_text


def checksum(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


def all_finite(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(all_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(all_finite(v) for v in value)
    return True


def _read(path: pathlib.Path) -> dict:
    try:
        memo = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return memo if isinstance(memo, dict) else {}


def memoized(
    path: pathlib.Path,
    part: str,
    digest: str,
    compute: Callable[[], Any],
    force: bool = False,
    log: Callable[[str], None] = print,
):
    """compute()'s JSON value, or the value kept under `part` in the memo file `path` for the same input digest."""
    memo = _read(path)
    entry = memo.get(part)
    if not force and isinstance(entry, dict) and entry.get("fingerprint") == digest and "value" in entry:
        if entry.get("checksum") == checksum(entry["value"]) and all_finite(entry["value"]):
            log(f"{part} of {path.parent} from {path.name}")
            return entry["value"]
        log(f"{path}: {part} does not match its checksum (edited or damaged): computed again")
    value = compute()
    memo[part] = {"fingerprint": digest, "value": value, "checksum": checksum(value)}
    atomic_write_text(path, json.dumps(memo))
    return value
