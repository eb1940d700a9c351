"""`CollabVecEnv`: rsl_rl's `VecEnv` over `CollabEnv`s stepped in worker processes (one per core).

`num_envs` envs live in `num_workers` worker processes (default: one per core, at most one per
env; spawn context, single-threaded BLAS), each owning a contiguous block of envs (`env_worker.split_envs`)
that it steps one after the other. A step writes the actions into shared memory, sends each worker
a "step" command and waits for its "ok"; the workers write observations and step scalars into the
envs' rows of a shared (N, `env_worker.wire_width`) float32 buffer (`env_worker.wire_layout`), so no observation
is pickled. Several envs per worker amortise the per-step round trip and even out the step-time
spread the lockstep waits on (an env's episodes do not depend on which worker steps it). With at
most one worker per core, worker i is pinned to core i (a worker that sleeps between steps and
wakes on the other core starts with cold caches).
Observation groups (float32): `student` (N, 25 x 107), `teacher` and `critic` (N, 10 x 129; the
same tensor), `expert` (N, 33: the privileged expert's action, the label of the teacher's
behaviour-cloning start). rewards (N,) float32, dones (N,) long (fall or timeout),
extras["time_outs"] (N,) bool (timeouts, for PPO's bootstrap), extras["log"]: "/reward/<term>"
(N,) the weighted terms of this step, and for the episodes that ended at this step
"/episode/<metric>" (env.EPISODE_METRICS). A Python exception in a worker (a failed QP or a fall
is NOT one: it ends the episode) or a worker that died closes the env and raises `WorkerError` (a
RuntimeError, one line) naming the env index and the exception or the exit code. The workers end
quietly (no traceback) when the pipe to the parent ends or the parent process is gone
(`env_worker.worker_main`).
"""

from __future__ import annotations

import multiprocessing
import os
from dataclasses import asdict

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from hybrid_cola.learning.env import EPISODE_METRICS, REWARD_TERMS, WIRE_GROUPS, CollabEnvConfig, default_num_envs
from hybrid_cola.learning.env_worker import split_envs, wire_dims, wire_layout, wire_width, worker_main
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.procenv import single_threaded_env

__all__ = ["CollabVecEnv", "WorkerError"]


class WorkerError(RuntimeError):
    """A worker raised (or died). `env_index`, `worker_traceback` (the worker's traceback text, or "")."""

    def __init__(self, message: str, env_index: int, worker_traceback: str = ""):
        super().__init__(message)
        self.env_index, self.worker_traceback = env_index, worker_traceback


class CollabVecEnv(VecEnv):
    """N `CollabEnv`s in worker processes, as an rsl_rl `VecEnv` (CPU tensors).

    cfg: the env config; num_envs: envs (default: one per core); num_workers: processes (default:
    min(num_envs, cores)). `reset_all(epoch)` restarts every env at episode 0 of `epoch`
    (deterministic); `counters()` / `set_counters()` read and restore each env's episode counters
    (N, 3) [epoch, episode, episodes_total].
    """

    def __init__(self, cfg: CollabEnvConfig | None = None, num_envs: int | None = None, device: str = "cpu",
                 num_workers: int | None = None):
        cfg = CollabEnvConfig() if cfg is None else cfg
        num_envs = default_num_envs() if num_envs is None else int(num_envs)
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        num_workers = min(num_envs, default_num_envs()) if num_workers is None else int(num_workers)
        if not 1 <= num_workers <= num_envs:
            raise ValueError(f"num_workers must be in [1, num_envs = {num_envs}], got {num_workers}")
        self.env_cfg = cfg
        self.cfg = asdict(cfg)
        self.num_envs = num_envs
        self.num_workers = num_workers
        self.num_actions = ACTION_DIM
        self.max_episode_length = cfg.max_episode_length
        self.device = device
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=device)
        self._conns, self._procs = [], []
        self._closed = False
        ctx = multiprocessing.get_context("spawn")
        self._dims = wire_dims(cfg)
        self._layout = wire_layout(self._dims)
        width = wire_width(self._dims)
        self._rows_raw = ctx.RawArray("f", num_envs * width)
        self._actions_raw = ctx.RawArray("d", num_envs * ACTION_DIM)
        self._rows = np.frombuffer(self._rows_raw, dtype=np.float32).reshape(num_envs, width)
        self._actions = np.frombuffer(self._actions_raw, dtype=np.float64).reshape(num_envs, ACTION_DIM)
        self.worker_envs = split_envs(num_envs, num_workers)
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        pin = len(cpus) > 0 and num_workers <= len(cpus)
        with single_threaded_env():
            for w, env_indices in enumerate(self.worker_envs):
                parent, child = ctx.Pipe()
                cpu = cpus[w] if pin else None
                proc = ctx.Process(target=worker_main,
                                   args=(child, cfg, env_indices, self._rows_raw, self._actions_raw, cpu),
                                   daemon=True, name=f"collab-env-worker-{w}")
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
        self._obs = self._reset_all_workers(0)

    # -- worker messaging --------------------------------------------------------------------------
    def _request(self, messages: list[tuple]) -> list[tuple]:
        """Send message w to worker w, then gather every reply; WorkerError (env closed) on a failure."""
        if self._closed:
            raise RuntimeError("CollabVecEnv is closed")
        sent = []
        for conn, msg in zip(self._conns, messages):
            try:
                conn.send(msg)
                sent.append(True)
            except OSError:  # BrokenPipeError, ConnectionResetError: the worker died
                sent.append(False)
        replies, failure = [], None
        for w, conn in enumerate(self._conns):
            try:
                if not sent[w]:
                    raise EOFError
                reply = conn.recv()
            except (EOFError, OSError):
                self._procs[w].join(timeout=1.0)  # its exit code
                code = self._procs[w].exitcode
                envs = ", ".join(map(str, self.worker_envs[w]))
                reply = ("error", self.worker_envs[w][0], f"worker process of envs {envs} died (exit code {code})", "")
            if reply[0] == "error" and failure is None:
                failure = WorkerError(f"learning env {reply[1]} failed: {reply[2]}", reply[1], reply[3])
            replies.append(reply)
        if failure is not None:
            self.close()
            raise failure
        return replies

    def _gather(self) -> tuple[TensorDict, np.ndarray]:
        """Copy the shared rows (the workers overwrite them at the next step): observations, scalars (N, S)."""
        rows = torch.from_numpy(self._rows.copy())
        groups = {g: rows[:, self._layout[g]].to(self.device) for g in WIRE_GROUPS}
        groups["critic"] = groups["teacher"]
        scalars = rows[:, self._layout["scalars"]].numpy()  # float32, as the rewards and logs are
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device), scalars

    def _reset_all_workers(self, epoch: int) -> TensorDict:
        self._request([("reset", int(epoch))] * self.num_workers)
        return self._gather()[0]

    # -- VecEnv ------------------------------------------------------------------------------------
    def get_observations(self) -> TensorDict:
        """The current observations (TensorDict with groups student, teacher, critic)."""
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """One policy step of every env; actions (N, 33). See the module docstring for the outputs."""
        a = actions.detach().to("cpu", torch.float64).numpy()
        if a.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.num_actions}), got {a.shape}")
        self._actions[:] = a
        self._request([("step", None)] * self.num_workers)
        self._obs, scalars = self._gather()
        rewards = torch.tensor(scalars[:, 0], dtype=torch.float32, device=self.device)
        terminated, time_outs = scalars[:, 1] > 0.5, scalars[:, 2] > 0.5
        done = terminated | time_outs
        dones = torch.tensor(done, dtype=torch.long, device=self.device)
        self.episode_length_buf += 1
        self.episode_length_buf[torch.from_numpy(done).to(self.device)] = 0
        n_terms = len(REWARD_TERMS)
        terms = torch.from_numpy(scalars[:, 4:4 + n_terms].copy())  # not a view of the observations
        log = {f"/reward/{k}": terms[:, j] for j, k in enumerate(REWARD_TERMS)}
        ended = scalars[:, 3] > 0.5
        if ended.any():
            for j, k in enumerate(EPISODE_METRICS):
                log[f"/episode/{k}"] = torch.tensor(scalars[ended, 4 + n_terms + j], dtype=torch.float32)
        extras = {"time_outs": torch.tensor(time_outs, device=self.device), "log": log}
        return self._obs, rewards, dones, extras

    # -- resets and counters -----------------------------------------------------------------------
    def reset_all(self, epoch: int) -> TensorDict:
        """Restart every env at episode 0 of reset epoch `epoch` (deterministic); the new observations."""
        self._obs = self._reset_all_workers(epoch)
        self.episode_length_buf.zero_()
        return self._obs

    def counters(self) -> np.ndarray:
        """(N, 3) int64 [epoch, episode, episodes_total] of each env."""
        return np.concatenate([r[1] for r in self._request([("get_counters", None)] * self.num_workers)])

    def set_counters(self, counters: np.ndarray) -> None:
        """Restore `counters()` (effective from the next episode start, e.g. after `reset_all`)."""
        counters = np.asarray(counters, dtype=np.int64)
        if counters.shape != (self.num_envs, 3):
            raise ValueError(f"counters must have shape ({self.num_envs}, 3), got {counters.shape}")
        self._request([("set_counters", counters[list(envs)]) for envs in self.worker_envs])

    def close(self) -> None:
        """Stop the workers (idempotent): ask them to exit, then terminate any that did not."""
        if self._closed:
            return
        self._closed = True
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (OSError, BrokenPipeError):
                pass
        for proc, conn in zip(self._procs, self._conns):
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=2.0)
            conn.close()

    def __enter__(self) -> CollabVecEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
