"""Files of a training run that must name themselves in an OSError: train_log.txt and rsl_rl's logs."""

from __future__ import annotations

import contextlib
import errno
from pathlib import Path

_WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG, errno.EIO})


class _LogFile:
    """The text file train_log.txt (append): a failed write, flush or close is an OSError with
    `filename` = the file (Python's own file object gives none for a full disk)."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self._file = open(path, "a", encoding="utf-8")
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(path)) from None

    def _named(self, exc: OSError) -> OSError:
        return OSError(exc.errno, exc.strerror, str(self.path))

    def write(self, text: str) -> int:
        try:
            return self._file.write(text)
        except OSError as exc:
            raise self._named(exc) from None

    def flush(self) -> None:
        try:
            self._file.flush()
        except OSError as exc:
            raise self._named(exc) from None

    def __getattr__(self, name: str):  # isatty, fileno, encoding, ... of the file
        return getattr(self._file, name)

    def close(self, quiet: bool = False) -> None:
        """Close; quiet: drop a failed flush (another error is on its way)."""
        try:
            self._file.close()
        except OSError as exc:
            if not quiet:
                raise self._named(exc) from None


@contextlib.contextmanager
def open_train_log(path: Path):
    """`_LogFile(path)`, closed at the end; a close error is raised only when nothing else failed."""
    log = _LogFile(path)
    try:
        yield log
    except BaseException:
        log.close(quiet=True)
        raise
    log.close()


@contextlib.contextmanager
def naming_run_files(run_dir: Path):
    """An OSError of a failed write without a file name (rsl_rl's logger: git/, events.out.tfevents.*)
    is re-raised with `filename` naming the run folder."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None or exc.errno not in _WRITE_ERRNOS:
            raise
        raise OSError(exc.errno, exc.strerror, f"rsl_rl's log files in {run_dir}") from None
