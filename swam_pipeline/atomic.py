"""Outputs that appear whole or not at all.

A folder is written as `.<name>.tmp-<pid>`, renamed `.<name>.new-<pid>` once complete, and then
swapped in for `<name>` (the old one renamed `.<name>.old-<pid>` and removed). A kill at any point
leaves a complete folder that `recover_folder` (run before every write and by readers that resume)
puts back where it belongs: `<name>` itself, or the complete `.new-` folder when `<name>` is gone or
older. Folders left by dead processes are removed.

Only a folder this project wrote, of the kind being written, is ever replaced: every folder written here carries
OUTPUT_MARK, which names its kind (a checkpoint, a VAE, a LeRobot export, ...) and every file written into it. A file,
a folder without a mark, a folder of another kind, or one holding a file its writer did not write is refused, never
deleted.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import json
import os
import pathlib
import shutil
import time

from swam_pipeline.errors import InputError

STAGING, COMPLETE, RETIRED = ".tmp-", ".new-", ".old-"
# Written into every folder atomic_folder makes (JSON: its kind and the files written into it): the folder is an output
# of this project, which a later write of the same kind may replace.
OUTPUT_MARK = ".swam_output"
# What tells the kind of a folder an older swam marked with an empty OUTPUT_MARK: a file only that kind holds.
LEGACY_KINDS = {
    "world.json": {"world dataset"},
    "distill_report.json": {"distilled checkpoint"},
    "train_report.json": {"checkpoint", "world model", "baseline model"},
    "mean_path.json": {"baseline model"},
    "prior.json": {"baseline model"},
    "success_curves.png": {"report figures"},
    "meta": {"lerobot dataset"},
    "data_splits": {"gnm dataset", "world dataset"},
}
# The kinds a stage's stamp (swam_stage.json "stage") gives its folder.
STAGE_KINDS = {
    "fit-vae": {"vae"},
    "fit-depth": {"depth model"},
    "train": {"checkpoint", "world model"},
    "distill": {"distilled checkpoint"},
}
# OS errors that mean the output cannot be written where it was asked for (full, read-only, not allowed).
OUTPUT_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EFBIG}


def _siblings(path: pathlib.Path, mark: str) -> list[tuple[int, pathlib.Path]]:
    """(pid, folder) of every `.<name><mark><pid>` beside `path`."""
    found = []
    for candidate in path.parent.glob(f".{glob.escape(path.name)}{mark}*"):
        pid = candidate.name.rsplit(mark, 1)[1]
        if pid.isdigit():
            found.append((int(pid), candidate))
    return found


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove(path: pathlib.Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def recover_folder(path: str | os.PathLike) -> None:
    """Finish a swap a killed process left half done, and remove what dead processes left behind."""
    path = pathlib.Path(path)
    if not path.parent.is_dir():
        return
    complete = [(folder.stat().st_mtime_ns, folder) for pid, folder in _siblings(path, COMPLETE) if not _alive(pid)]
    if complete:
        newest = max(complete)[1]
        if path.exists():
            _swap(newest, path)
        else:
            os.replace(newest, path)
    for mark in (STAGING, COMPLETE, RETIRED):
        for pid, folder in _siblings(path, mark):
            if not _alive(pid):
                _remove(folder)


def _swap(complete: pathlib.Path, path: pathlib.Path) -> None:
    retired = path.with_name(f".{path.name}{RETIRED}{os.getpid()}")
    _remove(retired)
    os.replace(path, retired)
    os.replace(complete, path)
    _remove(retired)


def read_mark(folder: pathlib.Path) -> dict | None:
    """A folder's OUTPUT_MARK: {"kind", "files"}, {} for an older swam's empty mark, None where there is none."""
    try:
        text = (pathlib.Path(folder) / OUTPUT_MARK).read_text()
    except OSError:
        return None
    if not text.strip():
        return {}
    try:
        mark = json.loads(text)
    except ValueError:
        return {}
    return mark if isinstance(mark, dict) else {}


def _legacy_kinds(folder: pathlib.Path) -> set[str] | None:
    """What an older swam's output (an empty mark) can be, from its stamp or a file only that kind holds."""
    try:
        stage = json.loads((folder / "swam_stage.json").read_text()).get("stage")
    except (OSError, ValueError, AttributeError):
        stage = None
    if stage in STAGE_KINDS:
        return STAGE_KINDS[stage]
    return next((kinds for name, kinds in LEGACY_KINDS.items() if (folder / name).exists()), None)


def _files(folder: pathlib.Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() or p.is_symlink())


def check_replaceable(path: str | os.PathLike, kind: str = "output") -> None:
    """InputError unless `path` is absent, an empty folder or a folder this project wrote as a `kind`, holding no
    file it did not write: a user's file or folder, or another stage's output, in the way is never replaced."""
    path = pathlib.Path(path)
    if not (path.exists() or path.is_symlink()):
        return
    if not path.is_dir() or path.is_symlink():
        raise InputError(path, "is a file, not an output folder of swam: refusing to replace it (choose another path)")
    if next(path.iterdir(), None) is None:
        return
    mark = read_mark(path)
    if mark is None:
        raise InputError(
            path,
            "exists and was not written by swam (no .swam_output mark): refusing to replace it (move it or choose "
            "another folder)",
        )
    found = {mark.get("kind")} if mark else _legacy_kinds(path)
    if found is not None and kind not in found:
        raise InputError(
            path,
            f"holds a {' or '.join(sorted(map(str, found)))} swam wrote, not a {kind}: refusing to replace it "
            "(choose another path)",
        )
    if not mark:
        return  # an older swam's output of this kind: which files it wrote it did not say
    written = set(mark.get("files") or ())
    foreign = [
        name
        for name in _files(path)
        if name != OUTPUT_MARK and name not in written and STAGING not in pathlib.PurePath(name).name
    ]
    if foreign:
        raise InputError(
            path / foreign[0],
            f"was not written by swam into this {kind}: refusing to replace {path} with it inside (move it out)",
        )


def mark_written(folder: pathlib.Path, *names: str) -> None:
    """Files written into a finished output `folder` in place (a choice recorded beside its weights): named in its
    mark, so that replacing the folder does not take them for a user's."""
    mark = read_mark(folder)
    if not mark:
        return
    files = sorted(set(mark.get("files") or ()) | set(names))
    atomic_write_text(pathlib.Path(folder) / OUTPUT_MARK, json.dumps({**mark, "files": files}))


@contextlib.contextmanager
def atomic_folder(path: pathlib.Path, kind: str = "output"):
    """Yields a temporary folder that replaces `path` only if the block completes; `path`, when it exists, must be
    a folder this project wrote as a `kind` (check_replaceable). The new folder's mark names `kind` and the files
    the block wrote."""
    path = pathlib.Path(path)
    with output_lock(path):
        yield from _atomic_folder(path, kind)


def _atomic_folder(path: pathlib.Path, kind: str):
    try:
        recover_folder(path)
        check_replaceable(path, kind)
        staging = path.with_name(f".{path.name}{STAGING}{os.getpid()}")
        _remove(staging)
        staging.mkdir(parents=True)
        (staging / OUTPUT_MARK).write_text(json.dumps({"kind": kind, "files": []}))
    except OSError as error:
        raise InputError(path.parent, f"cannot write here ({error.strerror})") from None
    try:
        yield staging
    except OSError as error:
        _remove(staging)
        if error.errno in OUTPUT_ERRNOS:
            raise InputError(path, f"cannot write ({error.strerror}); what was there is left as it was") from None
        raise
    except Exception as error:
        _remove(staging)
        # writers that wrap the OS error in their own (safetensors' SafetensorError): the same one line
        reason = next((os.strerror(code) for code in OUTPUT_ERRNOS if os.strerror(code) in str(error)), None)
        if reason is not None:
            raise InputError(path, f"cannot write ({reason}); what was there is left as it was") from None
        raise
    except BaseException:
        _remove(staging)
        raise
    complete = path.with_name(f".{path.name}{COMPLETE}{os.getpid()}")
    try:
        written = [name for name in _files(staging) if name != OUTPUT_MARK]
        (staging / OUTPUT_MARK).write_text(json.dumps({"kind": kind, "files": written}))
        os.replace(staging, complete)
        if path.exists():
            _swap(complete, path)
        else:
            os.replace(complete, path)
    except OSError as error:
        _remove(staging)
        raise InputError(path, f"cannot write ({error.strerror})") from None


def atomic_write_text(path: pathlib.Path, text: str) -> None:
    """Write `text` to `path` through a temporary file and a rename."""
    atomic_write_bytes(path, text.encode())


def atomic_write_bytes(path: pathlib.Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary file and a rename."""
    path = pathlib.Path(path)
    staging = path.with_name(f".{path.name}{STAGING}{os.getpid()}")
    try:
        staging.write_bytes(data)
        os.replace(staging, path)
    except OSError as error:
        raise InputError(path, f"cannot write ({error.strerror})") from None
    finally:
        staging.unlink(missing_ok=True)


# A lock this young without its holder's pid yet is being taken, not stale.
LOCK_GRACE_S = 5.0


@contextlib.contextmanager
def output_lock(path: str | os.PathLike):
    """Holds `.<name>.lock` beside `path` (the holder's pid) while one process writes `path`: a second writer is
    refused in one line, a dead holder's lock taken over; the holder may take it again inside (a no-op). Every
    ChannelWriter and atomic_folder holds it, so two stages never write one output at once."""
    path = pathlib.Path(path)
    lock = path.with_name(f".{path.name}.lock")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(path.parent, f"cannot write here ({error.strerror})") from None
    while True:
        try:
            descriptor = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                holder, age = lock.read_text().strip(), time.time() - lock.stat().st_mtime
            except OSError:
                continue  # released meanwhile
            if holder == str(os.getpid()):  # held by this process already (a stage's folder inside its own lock)
                yield
                return
            busy = _alive(int(holder)) if holder.isdigit() else age < LOCK_GRACE_S
            if busy:
                raise InputError(
                    path, f"is being written by process {holder or '?'} ({lock.name}): wait for it or stop it"
                ) from None
            lock.unlink(missing_ok=True)
            continue
        except OSError as error:
            raise InputError(path.parent, f"cannot write here ({error.strerror})") from None
        with os.fdopen(descriptor, "w") as handle:
            handle.write(str(os.getpid()))
        break
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)
