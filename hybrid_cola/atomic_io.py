"""Atomic file writes: a reader (or a crash, or kill -9) sees the old file or the new one, never half.

Every writer here writes a temporary file `.{name}.tmp{pid}` in the destination's folder, flushes
and fsyncs it, `os.replace`s it over the destination and fsyncs the folder. On any exception the
temporary file is removed. An OSError (full disk, no permission, ...) is raised again with `filename` set to
the destination, so that callers can name the file in a one-line error.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any


def temp_path(path: str | Path) -> Path:
    """The temporary file that an atomic write of `path` uses (same folder, hidden, per process)."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def _with_filename(exc: OSError, path: Path) -> OSError:
    """`exc` as an OSError whose filename is `path` (the destination); OSError(errno, ...) picks
    the subclass of the errno (FileNotFoundError, PermissionError, ...)."""
    if exc.filename == str(path):
        return exc
    return OSError(exc.errno, exc.strerror or str(exc), str(path))


def _fsync_folder(folder: Path) -> None:
    """fsync a folder so that a rename in it survives a power loss (best effort: some file
    systems cannot open or sync a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", encoding: str | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file for writing; on a clean exit it replaces `path` (flushed, fsync'ed).

    Args:
        path: destination file; its folder must exist.
        mode: "wb" or "w" (text; `encoding` default utf-8).

    Raises:
        OSError: with `filename` = `path` when writing, syncing or replacing fails; the
            temporary file is removed and `path` is left as it was.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    tmp = temp_path(path)
    if mode == "w":
        encoding = encoding or "utf-8"
    try:
        with open(tmp, mode, encoding=encoding) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_folder(path.parent)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise _with_filename(exc, path) from exc
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` atomically (see the module docstring); returns the path."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_text_atomic(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write `text` to `path` atomically (see the module docstring); returns the path."""
    with atomic_open(path, "w", encoding=encoding) as f:
        f.write(text)
    return Path(path)


def write_json_atomic(path: str | Path, document: Any, indent: int | None = 1) -> Path:
    """Write `document` as strict JSON (no NaN) to `path` atomically; returns the path."""
    with atomic_open(path, "w") as f:
        json.dump(document, f, indent=indent, allow_nan=False)
    return Path(path)
