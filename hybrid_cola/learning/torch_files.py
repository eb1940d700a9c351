"""torch files of the learning code: saved atomically and durably, loaded without running code.

`atomic_torch_save(obj, path)`: `torch.save(obj)` serialised in memory, then written with
`hybrid_cola.atomic_io.write_bytes_atomic` (tmp file in the same folder, flush + fsync, os.replace,
folder fsync; the tmp file removed on any error): a reader sees the old file or the complete new
one, also after a crash. An OSError (a full disk, a read-only folder) has `filename` = `path`.
(torch's own file writer reports a full disk as a RuntimeError; the Python file write of the
serialised bytes raises the OSError it is.)

`safe_torch_load(path)`: `torch.load(weights_only=True)`: only tensors and plain Python data
(dict, list, tuple, str, int, float, bool, None) are rebuilt, never an arbitrary object, so that a
loaded file cannot run code. Failures are `UnsafeFileError` (the file asks for a Python object:
refused) or `UnreadableFileError` (empty, truncated, not a torch file, not readable), each with a
short one-line reason.
"""

from __future__ import annotations

import io
import re
import warnings
from pathlib import Path

from hybrid_cola.atomic_io import write_bytes_atomic

__all__ = ["UnreadableFileError", "UnsafeFileError", "atomic_torch_save", "safe_torch_load"]


class UnreadableFileError(Exception):
    """A file torch cannot read: empty, truncated, not a torch file, no permission. str: the reason."""


class UnsafeFileError(Exception):
    """A file that asks to rebuild a Python object (code) other than tensors and plain data. str: the reason."""


def atomic_torch_save(obj, path: str | Path) -> Path:
    """`torch.save(obj)` to `path` atomically and durably (see the module docstring); returns the path."""
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return write_bytes_atomic(path, buffer.getvalue())


# torch's weights-only unpickler names a refused object as "Unsupported global: GLOBAL builtins.exec was not an
# allowed global ..." or "Trying to load unsupported GLOBAL posix.system whose module posix is blocked"
_GLOBAL_RE = re.compile(r"unsupported (?:global: )?GLOBAL (\S+)", re.IGNORECASE)


def safe_torch_load(path: str | Path):
    """`torch.load(path, map_location="cpu", weights_only=True)`; UnsafeFileError if the file asks
    for a Python object (refused: nothing of it runs), UnreadableFileError if it cannot be read."""
    import pickle

    import torch

    try:
        with warnings.catch_warnings():  # torch warns about the pickle protocol of a foreign file
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:  # what the weights-only unpickler refuses
        text = str(exc)
        found = _GLOBAL_RE.search(text)
        if found:
            raise UnsafeFileError(f"refused: it asks to load the Python object {found.group(1)} "
                                  f"(only tensors and plain data are loaded)") from None
        detail = text.split("WeightsUnpickler error:", 1)[-1]
        detail = next((line.strip() for line in detail.splitlines() if line.strip()), "unknown opcode")
        raise UnreadableFileError(f"not a torch file of tensors and plain data ({detail[:120]})") from None
    except EOFError:
        raise UnreadableFileError("empty or truncated") from None
    except RuntimeError as exc:  # the zip reader: a truncated archive
        first = str(exc).split(". ", 1)[0].strip()
        raise UnreadableFileError(f"truncated or not a torch file ({first[:120]})") from None
    except OSError as exc:
        raise UnreadableFileError(f"cannot be read: {exc.strerror or exc}") from None
    except Exception as exc:  # noqa: BLE001 - any other parse failure is an unreadable file
        raise UnreadableFileError(f"not a torch file ({type(exc).__name__}: {str(exc)[:120]})") from None
