"""An output folder's stamp: the size and SHA-256 of each of its weight files, as the stage that wrote it recorded
them in `swam_stage.json`, checked by every reader before the weights are used.

A flipped byte in a safetensors file loads as a changed weight, not as an error: without the check, a damaged
checkpoint plans. Hashing costs about 1.4 GB/s on 2 cores (issue 37's bench): nothing for the presets here, some
seconds for a CogVideoX-5b checkpoint.
"""

from __future__ import annotations

import hashlib
import json
import pathlib

from swam_pipeline.errors import InputError

FOLDER_STAMP = "swam_stage.json"
# The files a stamp vouches for by size and hash: weights and training state, which a cut or a flipped byte makes
# unreadable or wrong. The JSON beside them is rewritten in place by later steps (the action-source choice) and is
# checked where it is read.
STAMPED_SUFFIXES = (".safetensors", ".pt", ".pth", ".bin")


def file_digests(folder: pathlib.Path) -> dict[str, dict]:
    """{relative path: {size, sha256}} of every weight file under `folder`."""
    digests = {}
    for path in sorted(pathlib.Path(folder).rglob("*")):
        if path.is_file() and path.suffix in STAMPED_SUFFIXES:
            digest = hashlib.sha256()
            with path.open("rb") as handle:
                for block in iter(lambda: handle.read(1 << 20), b""):
                    digest.update(block)
            digests[path.relative_to(folder).as_posix()] = {"size": path.stat().st_size, "sha256": digest.hexdigest()}
    return digests


def read_stamp(folder: pathlib.Path) -> dict | None:
    """The folder's stamp; None when it has none (weights a user brings); InputError when it cannot be read."""
    path = pathlib.Path(folder) / FOLDER_STAMP
    if not path.is_file():
        return None
    try:
        stamp = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise InputError(path, f"unreadable stamp ({error})") from None
    if not isinstance(stamp, dict):
        raise InputError(path, "unreadable stamp (not a JSON object)")
    return stamp


def changed_files(folder: pathlib.Path, stamp: dict) -> list[tuple[str, str]]:
    """(file, what happened to it) for every weight file that differs from `stamp` ("is missing", "was not stamped",
    "has changed")."""
    recorded = stamp.get("files")
    if recorded is None:
        return []  # stamped before files were recorded
    found = file_digests(folder)
    changed = []
    for name in sorted(set(recorded) | set(found)):
        if recorded.get(name) != found.get(name):
            what = "is missing" if name not in found else "was not stamped" if name not in recorded else "has changed"
            changed.append((name, what))
    return changed


def check_stamped(folder: pathlib.Path) -> None:
    """InputError naming the first weight file of `folder` that differs from its stamp (size or hash): a damaged
    output is refused before it is loaded. A folder without a stamp is not checked."""
    folder = pathlib.Path(folder)
    stamp = read_stamp(folder)
    if stamp is None:
        return
    changed = changed_files(folder, stamp)
    if changed:
        name, what = changed[0]
        stage = stamp.get("stage", "its stage")
        raise InputError(
            folder / name,
            f"{what} since `swam {stage}` wrote {folder} (its size or SHA-256 differs from {FOLDER_STAMP}): the "
            f"folder is damaged; write it again (swam {stage} --force) or restore it",
        )
