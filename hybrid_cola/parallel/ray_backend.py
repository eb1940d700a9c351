"""The Ray backend of `hybrid-cola bench` and `hybrid-cola train` (ray is an optional dependency:
`pip install 'hybrid-cola[ray]'`; it is imported only when this backend is used).

`ray_session(address, num_cpus)` connects to a Ray cluster (`address`, e.g. "auto" or
"HEAD_IP:6379") or starts a local instance with `num_cpus` CPUs (address None), and gives a
`RayInfo` (the cluster's address and CPU count); a session opened inside another one (or inside
a `ray.init` of the caller's) uses that one and leaves it running. `imap_unordered(fn, items,
max_in_flight)` runs fn(item) as Ray tasks of one CPU each and yields the results in completion
order, like `multiprocessing.Pool.imap_unordered`; `remote_class(cls)` makes a class a Ray actor
class of one CPU. Tasks and actors run with THREAD_ENV_VARS at 1 (`runtime_env` env_vars: one
worker per CPU, each single-threaded, as in the local pools) and torch at one thread.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from hybrid_cola.procenv import THREAD_ENV_VARS, single_threaded_torch

__all__ = ["BACKENDS", "BackendError", "RayInfo", "check_backend", "import_ray", "ray_session", "imap_unordered",
           "remote_class", "only_this_machine", "worker_runtime_env", "RAY_INSTALL_HINT"]

BACKENDS = ("local", "ray")
RAY_INSTALL_HINT = "pip install 'hybrid-cola[ray]'"


class BackendError(ValueError):
    """A backend that cannot run: unknown name, ray not installed, a cluster that cannot be reached."""


def import_ray():
    """The `ray` module; BackendError saying how to install it if it is not importable."""
    try:
        import ray
    except ImportError as exc:
        raise BackendError(f"--backend ray: ray is not installed ({exc}); install it with {RAY_INSTALL_HINT}") from None
    return ray


def check_backend(backend: str, address: str | None = None) -> None:
    """BackendError unless `backend` is one of BACKENDS, `address` comes with "ray" only and ray imports."""
    if backend not in BACKENDS:
        raise BackendError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise BackendError("--address: a Ray cluster address goes with --backend ray")
    if address is not None and not address.strip():
        raise BackendError("--address: must be a non-empty Ray cluster address (HOST:PORT or 'auto')")
    if backend == "ray":
        import_ray()


def worker_runtime_env() -> dict[str, Any]:
    """The Ray `runtime_env` of every task and actor: THREAD_ENV_VARS at 1."""
    return {"env_vars": {name: "1" for name in THREAD_ENV_VARS}}


@dataclass(frozen=True)
class RayInfo:
    """A Ray session. address: the cluster's GCS address (HOST:PORT); cluster_cpus: its CPUs (all
    nodes); started_here: True if this session started a local instance (address None)."""

    address: str
    cluster_cpus: int
    started_here: bool

    def as_dict(self) -> dict[str, Any]:
        """What the results folders record ("ray" in config.json)."""
        return {"address": self.address, "cluster_cpus": self.cluster_cpus, "local_instance": self.started_here}


def _info(ray, started_here: bool) -> RayInfo:
    return RayInfo(address=str(ray.get_runtime_context().gcs_address),
                   cluster_cpus=int(ray.cluster_resources().get("CPU", 0)), started_here=started_here)


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[RayInfo]:
    """Connect to the Ray cluster at `address`, or start a local instance of `num_cpus` CPUs (default:
    the core count) if address is None; disconnect (and stop the local instance) at the end.
    If Ray is already initialised in this process, that session is used and left as it is.
    BackendError if ray is missing or the cluster cannot be reached."""
    ray = import_ray()
    if ray.is_initialized():
        yield _info(ray, started_here=False)
        return
    kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
    if address is None:  # "local": a new instance here, whatever RAY_ADDRESS says
        kwargs.update(address="local", num_cpus=int(num_cpus) if num_cpus is not None else (os.cpu_count() or 1))
    else:
        kwargs["address"] = address
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"the Ray cluster at --address {address}" if address is not None else "a local Ray instance"
        raise BackendError(f"cannot start or reach {where}: {' '.join(str(exc).split())}") from None
    try:
        yield _info(ray, started_here=address is None)
    finally:
        ray.shutdown()


def only_this_machine() -> bool:
    """True if the Ray cluster of this process is one node, this machine (its tasks and actors run here)."""
    ray = import_ray()
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    return len(nodes) == 1 and nodes[0].get("NodeManagerAddress") == ray.util.get_node_ip_address()


def _in_worker(fn: Callable[[Any], Any], item: Any) -> Any:
    """A task's body: torch at one thread (if loaded), then fn(item)."""
    single_threaded_torch()
    return fn(item)


def _cause(ray, exc: BaseException) -> BaseException:
    """The exception a task raised (RayTaskError.cause), or `exc` itself when it holds none."""
    cause = getattr(exc, "cause", None) if isinstance(exc, ray.exceptions.RayTaskError) else None
    return cause if isinstance(cause, BaseException) else exc


def imap_unordered(fn: Callable[[Any], Any], items: Iterable[Any], max_in_flight: int,
                   num_cpus: float = 1) -> Iterator[Any]:
    """fn(item) for every item, each a Ray task of `num_cpus` CPUs, at most `max_in_flight` submitted
    at once; yields the results as they finish. fn and the items must pickle (fn: a module-level
    function). A task that raises re-raises its exception here (the original type and message);
    the tasks still pending are then cancelled, as they are when the consumer stops early."""
    ray = import_ray()
    if max_in_flight < 1:
        raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight}")
    remote = ray.remote(_in_worker).options(num_cpus=num_cpus, runtime_env=worker_runtime_env())
    todo = iter(items)
    pending: list = []
    try:
        for item in todo:
            pending.append(remote.remote(fn, item))
            if len(pending) >= max_in_flight:
                break
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayTaskError as exc:
                raise _cause(ray, exc) from None
            for item in todo:  # one finished: submit the next
                pending.append(remote.remote(fn, item))
                break
            yield result
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):  # already finished, or the session is gone
                ray.cancel(ref, force=True)


def remote_class(cls: type, num_cpus: float = 1):
    """`cls` as a Ray actor class of `num_cpus` CPUs with `worker_runtime_env` (call .remote(...) to start one)."""
    ray = import_ray()
    return ray.remote(cls).options(num_cpus=num_cpus, runtime_env=worker_runtime_env())
