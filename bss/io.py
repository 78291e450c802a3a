"""Small file helpers every stage shares: atomic writes with a clear disk-full error, JSON, file hashes.

A stage's outputs must never be half-written (DVC would cache them, a rerun would read them), so every file is
written to a unique temporary name in its own folder, flushed to disk, and renamed over the old one; on any
failure the temporary file is removed and the old file stays as it was.
"""
from __future__ import annotations

import errno
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

# A write fails with one of these when the file system (or the user's quota) has no room left ...
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
# ... and with one of these when the file cannot grow (ulimit -f), the disk fails or is read-only.
WRITE_FAILED_ERRNOS = DISK_FULL_ERRNOS + (errno.EFBIG, errno.EIO, errno.EROFS)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp creates its file with mode 0600; published files get the mode a plain open() would give them.
_FILE_MODE = 0o666 & ~_current_umask()


class WriteError(OSError):
    """Writing a file failed in the operating system (EFBIG, EIO, EROFS); the message names the file and says
    that the previous version is kept."""

    def __init__(self, path: str | os.PathLike, code: int):
        super().__init__(self._message(str(path), code))
        self.errno, self.path = code, str(path)

    @staticmethod
    def _message(path: str, code: int) -> str:
        return f"{path}: cannot be written ({os.strerror(code)}); the previous version (if any) is kept"

    def __reduce__(self):  # pickled across multiprocessing workers: rebuild from the constructor's arguments
        return type(self), (self.path, self.errno)


class DiskFullError(WriteError):
    """A write ran out of disk space (ENOSPC) or quota (EDQUOT); the message names the file, the old one is kept."""

    @staticmethod
    def _message(path: str, code: int) -> str:
        return (f"{path}: the disk is full ({os.strerror(code)}) while writing it; the previous version (if any) "
                "is kept; free some space and rerun")


def failed_write_cause(exc: BaseException) -> OSError | None:
    """The OSError with a WRITE_FAILED_ERRNOS errno behind `exc`, if any: libraries (torch, h5py) often re-raise
    it as another type, keeping the OSError as the cause or context."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in WRITE_FAILED_ERRNOS:
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def _fsync_dir(folder: Path) -> None:
    """Make a rename durable (POSIX); a no-op where folders cannot be opened (Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a folder; the rename itself has happened
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Create `path` by calling write(tmp) on a unique temporary file beside it, fsync, then rename; returns path.

    On failure the temporary file is removed and the old `path` is untouched; running out of disk space raises
    DiskFullError naming `path` (other failed writes WriteError), whatever type the writer raised it as.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, _FILE_MODE)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        cause = failed_write_cause(exc)
        if cause is None or isinstance(exc, WriteError):
            raise
        error = DiskFullError if cause.errno in DISK_FULL_ERRNOS else WriteError
        raise error(path, cause.errno) from exc
    _fsync_dir(path.parent)
    return path


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically (see atomic_write)."""
    return atomic_write(path, lambda tmp: tmp.write_bytes(data))


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically (see atomic_write)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def json_text(obj: Any) -> str:
    """The one JSON style of every file bss writes: indent 2, sorted keys, trailing newline (stable diffs);
    values JSON does not know (paths) are written as str."""
    return json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n"


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write `obj` as JSON (json_text) to `path` atomically."""
    return write_text_atomic(path, json_text(obj))


def read_json(path: str | os.PathLike, what: str = "JSON file") -> Any:
    """Parse the JSON file at `path`; a missing or corrupt file raises one error naming it and what it should be."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a {what} (not UTF-8 text: {exc.reason} at byte {exc.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not a valid {what} ({exc.msg} at line {exc.lineno} column {exc.colno})") from None


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes (names the exact checkpoint or init file a run started from)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def file_record(path: str | os.PathLike | None) -> dict[str, str] | None:
    """{"path", "sha256"} of an input file for config.json (None stays None: no such input)."""
    return None if path is None else {"path": str(path), "sha256": file_sha256(path)}
