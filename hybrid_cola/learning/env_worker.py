"""The training env's worker process: `CollabEnv`s served over a pipe, their steps written into
rows of a shared float32 buffer (`wire_layout`), for `learning.vec_env.CollabVecEnv`."""

from __future__ import annotations

import os
import signal
import traceback

import numpy as np

from hybrid_cola.learning.env import STEP_SCALARS, WIRE_GROUPS, CollabEnv, CollabEnvConfig
from hybrid_cola.learning.observations import PRIVILEGED_FRAME_DIM, PROPRIO_FRAME_DIM
from hybrid_cola.learning.residual import ACTION_DIM


def wire_dims(cfg: CollabEnvConfig) -> dict[str, int]:
    """Observation group -> size for `cfg`, in WIRE_GROUPS order (= `CollabEnv(cfg).dims`, without building one)."""
    return {"student": PROPRIO_FRAME_DIM * cfg.student_history,
            "teacher": (PROPRIO_FRAME_DIM + PRIVILEGED_FRAME_DIM) * cfg.teacher_history, "expert": ACTION_DIM}


def wire_layout(dims: dict[str, int]) -> dict[str, slice]:
    """Where each part of a step lies in an env's row of the shared float32 buffer.

    dims: observation group -> size (`CollabEnv.dims`, WIRE_GROUPS order). Returns group -> slice,
    plus "scalars" -> the STEP_SCALARS slice at the end. Row width: `wire_width(dims)`.
    """
    out, start = {}, 0
    for g in WIRE_GROUPS:
        out[g] = slice(start, start + dims[g])
        start += dims[g]
    out["scalars"] = slice(start, start + STEP_SCALARS)
    return out


def wire_width(dims: dict[str, int]) -> int:
    """Floats in one env's row of the shared buffer: every observation group + the step scalars."""
    return sum(dims[g] for g in WIRE_GROUPS) + STEP_SCALARS


PARENT_CHECK_S = 1.0  # a worker waiting for a command checks this often whether its parent is gone
# the pipe is gone (the parent died or closed it) or the process is being interrupted: end quietly
_PIPE_GONE = (EOFError, BrokenPipeError, ConnectionResetError, KeyboardInterrupt)


def worker_main(conn, cfg: CollabEnvConfig, env_indices: tuple[int, ...], rows_buffer, actions_buffer,
                cpu: int | None = None) -> None:
    """Serve the `CollabEnv`s `env_indices` (one or more, stepped one after the other) over `conn` until "close".

    rows_buffer: a shared float32 array of (num_envs, `wire_width(dims)`) floats, one row per env of
    the vector env (observations and step scalars, laid out by `wire_layout`); this worker writes
    the rows `env_indices`. actions_buffer: a shared float64 array of (num_envs, ACTION_DIM) floats;
    it reads the same rows. The pipe carries only the commands, so that a step costs no pickling of
    observations. cpu: pin the process to this core (None: no pinning).
    Requests (cmd, arg): ("reset", epoch) -> writes the observations, ("ok",); ("step", None) ->
    reads the actions, writes observations and scalars, ("ok",); ("get_counters", None) -> ("ok",
    counters (k, 3)); ("set_counters", counters (k, 3)) -> ("ok",); ("close", None) -> exits. Any
    exception is sent back as ("error", env_index, "Type: message", traceback).
    The worker returns quietly (no traceback) when the pipe ends (EOF, broken pipe, connection
    reset: the parent died or closed it), on KeyboardInterrupt, and when its parent process is gone
    (checked every PARENT_CHECK_S while it waits: os.getppid() changes when the parent dies).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it closes the workers
    parent_pid = os.getppid()
    try:
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})  # one core per worker: no migrations (cold caches) between steps
        _serve(conn, cfg, env_indices, rows_buffer, actions_buffer, parent_pid)
    except _PIPE_GONE:
        return


def _serve(conn, cfg: CollabEnvConfig, env_indices: tuple[int, ...], rows_buffer, actions_buffer,
           parent_pid: int) -> None:
    """`worker_main`'s loop; returns on "close" or when the parent is gone, raises _PIPE_GONE when the pipe ends."""
    dims = wire_dims(cfg)
    rows = np.frombuffer(rows_buffer, dtype=np.float32).reshape(-1, wire_width(dims))
    actions = np.frombuffer(actions_buffer, dtype=np.float64).reshape(-1, ACTION_DIM)
    layout = wire_layout(dims)
    envs: dict[int, CollabEnv] = {}
    while True:
        while not conn.poll(PARENT_CHECK_S):
            if os.getppid() != parent_pid:
                return
        cmd, arg = conn.recv()
        i = env_indices[0]
        try:
            if cmd == "close":
                conn.send(("ok",))
                return
            if not envs:
                for i in env_indices:
                    envs[i] = CollabEnv(cfg, i)
                    if envs[i].dims != dims:
                        raise ValueError(f"env {i} has observation sizes {envs[i].dims}, the shared rows {dims}")
            if cmd == "reset":
                for i in env_indices:
                    obs = envs[i].reset(int(arg))
                    for g in WIRE_GROUPS:
                        rows[i, layout[g]] = obs[g]
                conn.send(("ok",))
            elif cmd == "step":
                for i in env_indices:
                    result = envs[i].step(actions[i].copy())
                    for g in WIRE_GROUPS:
                        rows[i, layout[g]] = result.obs[g]
                    rows[i, layout["scalars"]] = result.scalars()
                conn.send(("ok",))
            elif cmd == "get_counters":
                conn.send(("ok", np.stack([envs[i].counters() for i in env_indices])))
            elif cmd == "set_counters":
                for i, c in zip(env_indices, arg):
                    envs[i].set_counters(c)
                conn.send(("ok",))
            else:
                raise ValueError(f"unknown worker command {cmd!r}")
        except _PIPE_GONE:
            raise
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises
            conn.send(("error", i, f"{type(exc).__name__}: {exc}", traceback.format_exc()))


def split_envs(num_envs: int, num_workers: int) -> list[tuple[int, ...]]:
    """Env indices of each worker: `num_envs` envs in `num_workers` contiguous blocks whose sizes
    differ by at most one (`split_envs(5, 2)` = [(0, 1, 2), (3, 4)])."""
    if num_envs < 1 or not 1 <= num_workers <= num_envs:
        raise ValueError(f"need num_envs >= 1 and 1 <= num_workers <= num_envs, got {num_envs} envs, {num_workers} workers")
    base, extra = divmod(num_envs, num_workers)
    out, start = [], 0
    for w in range(num_workers):
        size = base + (w < extra)
        out.append(tuple(range(start, start + size)))
        start += size
    return out
