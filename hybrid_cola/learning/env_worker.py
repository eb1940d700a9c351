"""The training env's workers, for `learning.vec_env.CollabVecEnv`: an `EnvBlock` (the `CollabEnv`s
of one worker, their steps written into float32 rows laid out by `wire_layout`), served over a pipe
with the rows in shared memory (`worker_main`, the local backend) or as a Ray actor that returns
its rows (`EnvBlockActor`, the ray backend)."""

from __future__ import annotations

import os
import signal
import traceback

import numpy as np

from hybrid_cola.learning.env import STEP_SCALARS, WIRE_GROUPS, CollabEnv, CollabEnvConfig
from hybrid_cola.learning.observations import PRIVILEGED_FRAME_DIM, PROPRIO_FRAME_DIM
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.procenv import single_threaded_torch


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
    Requests (cmd, arg): those of `EnvBlock`, and ("close", None) -> ("ok",), exits.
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


class EnvBlock:
    """The `CollabEnv`s `env_indices` (consecutive) of one worker, stepped one after the other.

    rows: (len(env_indices), `wire_width`) float32, the block's rows (row j: env env_indices[j]);
    actions: (len(env_indices), ACTION_DIM) float64, read at "step". The envs are built at the
    first request, so that a failure to build one is that request's error reply.
    Requests (cmd, arg) -> reply: ("reset", epoch) -> writes the observations, ("ok",);
    ("step", None) -> reads the actions, writes observations and scalars, ("ok",);
    ("get_counters", None) -> ("ok", counters (k, 3)); ("set_counters", counters (k, 3)) -> ("ok",);
    ("set_curriculum_level", level) -> ("ok",) (every env's `curriculum_level`, from its next episode).
    Any exception is the reply ("error", env_index, "Type: message", traceback).
    """

    def __init__(self, cfg: CollabEnvConfig, env_indices: tuple[int, ...], rows: np.ndarray, actions: np.ndarray):
        self.cfg, self.env_indices = cfg, tuple(env_indices)
        self.dims = wire_dims(cfg)
        self.layout = wire_layout(self.dims)
        if rows.shape != (len(self.env_indices), wire_width(self.dims)) or actions.shape != (len(self.env_indices), ACTION_DIM):
            raise ValueError(f"EnvBlock of {len(self.env_indices)} envs: rows {rows.shape} / actions {actions.shape} "
                             f"must be ({len(self.env_indices)}, {wire_width(self.dims)}) / ({len(self.env_indices)}, {ACTION_DIM})")
        self.rows, self.actions = rows, actions
        self.envs: list[CollabEnv] = []

    def handle(self, cmd: str, arg) -> tuple:
        """Serve one request (see the class docstring); never raises an Exception."""
        i = self.env_indices[0]
        try:
            if not self.envs:
                for i in self.env_indices:
                    env = CollabEnv(self.cfg, i)
                    if env.dims != self.dims:
                        raise ValueError(f"env {i} has observation sizes {env.dims}, the shared rows {self.dims}")
                    self.envs.append(env)
            rows, layout = self.rows, self.layout
            if cmd == "reset":
                for j, env in enumerate(self.envs):
                    i = self.env_indices[j]  # the env an error reply names
                    obs = env.reset(int(arg))
                    for g in WIRE_GROUPS:
                        rows[j, layout[g]] = obs[g]
                return ("ok",)
            if cmd == "step":
                for j, env in enumerate(self.envs):
                    i = self.env_indices[j]
                    result = env.step(self.actions[j].copy())
                    for g in WIRE_GROUPS:
                        rows[j, layout[g]] = result.obs[g]
                    rows[j, layout["scalars"]] = result.scalars()
                return ("ok",)
            if cmd == "get_counters":
                return ("ok", np.stack([env.counters() for env in self.envs]))
            if cmd == "set_curriculum_level":
                for env in self.envs:
                    env.curriculum_level = float(arg)
                return ("ok",)
            if cmd == "set_counters":
                for j, (env, c) in enumerate(zip(self.envs, arg)):
                    i = self.env_indices[j]
                    env.set_counters(c)
                return ("ok",)
            raise ValueError(f"unknown worker command {cmd!r}")
        except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises
            return ("error", i, f"{type(exc).__name__}: {exc}", traceback.format_exc())


def _serve(conn, cfg: CollabEnvConfig, env_indices: tuple[int, ...], rows_buffer, actions_buffer,
           parent_pid: int) -> None:
    """`worker_main`'s loop; returns on "close" or when the parent is gone, raises _PIPE_GONE when the pipe ends."""
    dims = wire_dims(cfg)
    rows = np.frombuffer(rows_buffer, dtype=np.float32).reshape(-1, wire_width(dims))
    actions = np.frombuffer(actions_buffer, dtype=np.float64).reshape(-1, ACTION_DIM)
    block = slice(env_indices[0], env_indices[-1] + 1)  # split_envs: consecutive indices
    server = EnvBlock(cfg, env_indices, rows[block], actions[block])
    while True:
        while not conn.poll(PARENT_CHECK_S):
            if os.getppid() != parent_pid:
                return
        cmd, arg = conn.recv()
        if cmd == "close":
            conn.send(("ok",))
            return
        conn.send(server.handle(cmd, arg))


class EnvBlockActor:
    """The ray backend's worker (a Ray actor of this class, `ray_backend.remote_class`): an `EnvBlock`
    with rows of its own, returned with each reset and step (no shared memory across machines).
    cpu: pin the actor's process to this core (None: no pinning), as `worker_main`."""

    def __init__(self, cfg: CollabEnvConfig, env_indices: tuple[int, ...], cpu: int | None = None):
        single_threaded_torch()
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        dims = wire_dims(cfg)
        rows = np.zeros((len(env_indices), wire_width(dims)), dtype=np.float32)
        self.block = EnvBlock(cfg, env_indices, rows, np.zeros((len(env_indices), ACTION_DIM)))

    def request(self, cmd: str, arg, actions: np.ndarray | None = None) -> tuple[tuple, np.ndarray | None]:
        """(`EnvBlock.handle`'s reply, the block's rows after a successful reset or step, else None).
        actions: (k, ACTION_DIM) of a "step"."""
        if actions is not None:
            self.block.actions[:] = actions
        reply = self.block.handle(cmd, arg)
        return reply, (self.block.rows if cmd in ("reset", "step") and reply[0] == "ok" else None)

    def pid(self) -> int:
        """The actor's process id."""
        return os.getpid()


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
