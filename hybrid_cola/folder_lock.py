"""One writer per output folder: a bench results folder or a training run folder.

`exclusive_folder(folder, purpose)` takes an exclusive, non-blocking `flock` on `folder/.lock`
for the duration of the block and writes the holder's pid into it. A second process (or a second
holder in the same process) that asks for the same folder gets `FolderBusyError` at once, naming
the folder and the holder's pid, before it has read or removed anything there. The kernel drops
the lock when its holder exits, however it exits (kill -9 included), so a crashed run never
leaves a stale lock behind: the `.lock` file itself stays and is harmless.

On a platform without `fcntl` (Windows) the block runs unlocked.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None

__all__ = ["LOCK_FILE", "FolderBusyError", "exclusive_folder"]

LOCK_FILE = ".lock"


class FolderBusyError(ValueError):
    """Another process writes the folder now; the message names the folder and its pid."""


def _holder_pid(fd: int) -> str:
    """The pid the current holder wrote into the lock file ("unknown" if unreadable)."""
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return "unknown"
    return text if text.isdigit() else "unknown"


@contextlib.contextmanager
def exclusive_folder(folder: str | Path, purpose: str) -> Iterator[Path]:
    """Hold `folder` (which must exist) exclusively for the block; yields the lock file's path.

    purpose: what the folder is, for the message ("bench results folder", "training run folder").
    Raises FolderBusyError if another holder has it, OSError (filename = the lock file) if the
    lock file cannot be created.
    """
    lock_path = Path(folder) / LOCK_FILE
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), str(lock_path)) from None
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise FolderBusyError(
                    f"{folder}: this {purpose} is in use by another process (pid {_holder_pid(fd)}); "
                    "wait for it to finish or stop it") from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield lock_path
    finally:
        os.close(fd)  # closing the descriptor releases the flock
