"""Result files that are never lost or half-written: output-folder checks, atomic writes, strict JSON
and the lock a run holds on its output folder.

- `check_out_dir(path)`: before any work, the folder must be creatable and writable and not an
  existing file (`OutputError`, a message for the user otherwise). It is created.
- `atomic_write_text` / `atomic_write_bytes` / `atomic_savez` / `atomic_savefig`: the file is written
  to a temporary name in the same folder, flushed and fsync'ed, then renamed into place
  (`os.replace`, atomic on POSIX): a reader sees the old file or the new one, never a mix.
- `set_aside(path)`: a previous results file that is not resumed is renamed with its time, never
  deleted (unless empty).
- `strict_json(obj)` / `dumps_strict(obj)`: JSON as RFC 8259 has it: NaN and +-inf become `null`.
- `OutLock(folder)`: a lock file (`.cfpc-lock`, holding the holder's PID) that a second live run into
  the same folder is refused by; a lock left by a dead process is taken over.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from cfpc_mj.errors import CfpcError

LOCK_NAME = ".cfpc-lock"


class OutputError(CfpcError, ValueError):
    """An output folder cannot be used (or is held by another run); the message is meant for the user."""


# --------------------------------------------------------------------------------------------------
# Output folders
# --------------------------------------------------------------------------------------------------
def check_out_dir(path: str | Path, option: str = "--out") -> Path:
    """Create `path` (and its parents) if needed and check a file can be written in it; returns it.
    Raises OutputError naming `option` when it is an existing file, cannot be created or is not writable."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: is an existing file, not a folder; give a folder for the results")
    for parent in out.parents:  # a file somewhere up the path: mkdir's message would be obscure
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{option} {out}: {parent} is a file, not a folder")
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{option} {out}: cannot create the folder ({exc.strerror or exc})") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".cfpc-probe-", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{option} {out}: cannot write in the folder ({exc.strerror or exc})") from None
    return out


def file_slug(text: str) -> str:
    """A file-name-safe form of a name or controller spec: its runs of letters and digits joined by '-'
    ('examples/admittance.py:Admittance' -> 'examples-admittance-py-Admittance')."""
    return "-".join(p for p in "".join(ch if ch.isalnum() else " " for ch in text).split())


# --------------------------------------------------------------------------------------------------
# Atomic writes
# --------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def _replacing(path: Path) -> Iterator[io.BufferedWriter]:
    """A binary file object on a temporary name beside `path`; renamed onto `path` when the block
    ends without an exception, removed otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` through a temporary file and a rename; returns the path."""
    with _replacing(Path(path)) as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write `text` (UTF-8) to `path` through a temporary file and a rename; returns the path."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    """Strict JSON (NaN/inf as null, see `dumps_strict`) written atomically; returns the path."""
    return atomic_write_text(path, dumps_strict(obj, indent=indent) + "\n")


def atomic_savez(path: str | Path, **arrays: np.ndarray) -> Path:
    """`np.savez_compressed` into a temporary file, then renamed onto `path`; returns the path."""
    with _replacing(Path(path)) as f:
        np.savez_compressed(f, **arrays)
    return Path(path)


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> Path:
    """matplotlib `fig.savefig` into a temporary file, then renamed onto `path` (format from the
    path's suffix unless given); returns the path."""
    path = Path(path)
    kwargs.setdefault("format", path.suffix.lstrip(".") or "png")
    with _replacing(path) as f:
        fig.savefig(f, **kwargs)
    return path


def set_aside(results_path: Path) -> Path | None:
    """A previous results file (not resumed; e.g. results.jsonl, or report's results.pkl) renamed to
    results.<time>.jsonl (.pkl), never deleted unless empty; its new name (None when there was nothing
    to keep)."""
    if not results_path.exists():
        return None
    if results_path.stat().st_size == 0:
        results_path.unlink()
        return None
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(results_path.stat().st_mtime))
    stem, suffix = results_path.stem, results_path.suffix
    dest = results_path.with_name(f"{stem}.{stamp}{suffix}")
    i = 1
    while dest.exists():
        dest = results_path.with_name(f"{stem}.{stamp}-{i}{suffix}")
        i += 1
    results_path.rename(dest)
    return dest


# --------------------------------------------------------------------------------------------------
# Strict JSON
# --------------------------------------------------------------------------------------------------
def strict_json(obj: Any) -> Any:
    """A copy of `obj` that json.dumps(..., allow_nan=False) accepts: NaN and +-inf floats become None;
    numpy scalars and arrays become Python numbers and lists; Paths become strings; tuples lists."""
    if isinstance(obj, float | np.floating):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, dict):
        return {str(k) if not isinstance(k, str) else k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dumps_strict(obj: Any, **kwargs: Any) -> str:
    """json.dumps of `strict_json(obj)` with allow_nan=False (a NaN that slipped through is an error)."""
    return json.dumps(strict_json(obj), allow_nan=False, **kwargs)


# --------------------------------------------------------------------------------------------------
# The run lock
# --------------------------------------------------------------------------------------------------
class OutLock:
    """`with OutLock(folder):` holds `folder/.cfpc-lock` for the block; the file holds the holder's PID.

    The lock is an exclusive `flock` on that file, which the kernel drops when the holder exits in any
    way (SIGKILL included): a lock file left by a dead process is simply taken over, and two runs that
    start at once cannot both win. A second live holder is refused with OutputError naming its PID.
    The file is removed on release."""

    def __init__(self, folder: str | Path, option: str = "--out") -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.option = option
        self._fd: int | None = None

    def acquire(self) -> OutLock:
        """Take the lock (OutputError if a live process holds it); returns self."""
        import fcntl

        for _ in range(10):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
            except OSError as exc:
                raise OutputError(f"{self.option} {self.folder}: cannot create the lock file "
                                  f"({exc.strerror or exc})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = _read_pid(fd)
                os.close(fd)
                who = f"PID {holder}" if holder is not None else "another process"
                raise OutputError(f"{self.option} {self.folder}: another run ({who}) is writing there; "
                                  "wait for it to finish or choose another folder") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the previous holder removed the file between our open and our lock: retry
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            self._fd = fd
            return self
        raise OutputError(f"{self.option} {self.folder}: could not take the lock file {self.path}")

    def release(self) -> None:
        """Remove the lock file and drop the lock, if held."""
        if self._fd is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> OutLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        return int(os.pread(fd, 32, 0).split()[0])
    except (OSError, ValueError, IndexError):
        return None


def hold_out_dir(path: str | Path, option: str = "--out") -> OutLock:
    """A command's output folder, checked (`check_out_dir`) and held: the acquired OutLock (release it when
    done). OutputError when the folder cannot be used or a live process holds it (naming its PID)."""
    return OutLock(check_out_dir(path, option), option).acquire()
