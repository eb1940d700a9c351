"""Process state for worker processes (bench pool, learning vector env, trainer): environment
variables and torch's thread count."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

# BLAS / OpenMP thread counts: one worker per core, each single-threaded
THREAD_ENV_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")

__all__ = ["THREAD_ENV_VARS", "temporary_env", "single_threaded_env", "single_threaded_torch"]


@contextlib.contextmanager
def temporary_env(values: dict[str, str]) -> Iterator[None]:
    """Set the environment variables `values` inside the block; restore (or remove) them after."""
    saved = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def single_threaded_env() -> contextlib.AbstractContextManager[None]:
    """`temporary_env` with every THREAD_ENV_VARS at 1 (workers spawned inside inherit it)."""
    return temporary_env({name: "1" for name in THREAD_ENV_VARS})


def single_threaded_torch() -> int | None:
    """torch at one thread when it is loaded (torch imported later, under `single_threaded_env`,
    starts at one thread anyway); its thread count before, None when torch is not loaded."""
    torch = sys.modules.get("torch")
    if torch is None:
        return None
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    return threads

