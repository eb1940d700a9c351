"""`CollabVecEnv`: rsl_rl's `VecEnv` over `CollabEnv`s stepped in worker processes (one per core),
local (backend "local", the default) or Ray actors (backend "ray", on a local Ray instance or a cluster).

`num_envs` envs live in `num_workers` worker processes (default: one per core, at most one per
env; spawn context, single-threaded BLAS), each owning a contiguous block of envs (`env_worker.split_envs`)
that it steps one after the other. A step writes the actions into shared memory, sends each worker
a "step" command and waits for its "ok"; the workers write observations and step scalars into the
envs' rows of a shared (N, `env_worker.wire_width`) float32 buffer (`env_worker.wire_layout`), so no observation
is pickled. Several envs per worker amortise the per-step round trip and even out the step-time
spread the lockstep waits on (an env's episodes do not depend on which worker steps it). With at
most one worker per core, worker i is pinned to core i (a worker that sleeps between steps and
wakes on the other core starts with cold caches).
Backend "ray": each worker is a Ray actor of one CPU (`env_worker.EnvBlockActor`, THREAD_ENV_VARS
at 1) holding the same block of envs; a step sends each actor its actions and gets its rows back
(the object store instead of shared memory, so that the actors may run on other machines; on a
cluster of this machine alone they are pinned one per core as the local workers are). The envs,
their blocks and so every observation and reward are the same as with local workers.
Observation groups (float32): `student` (N, 25 x 107), `teacher` and `critic` (N, 10 x 129; the
same tensor), `expert` (N, 33: the privileged expert's action, the label of the teacher's
behaviour-cloning start), `command_replanned` (N, 1: 1 where the walk reference planned footsteps
during the step that led to this observation, 0 after a reset; `replan_masked_actor`). rewards
(N,) float32, dones (N,) long (fall or timeout), extras["time_outs"] (N,) bool (timeouts, for
PPO's bootstrap), extras["command_replanned"] (N,) bool (the walk reference planned footsteps from
the command during this step), extras["log"]: "/reward/<term>" (N,) the weighted terms of this
step, and for the episodes that ended at this step "/episode/<metric>" (env.EPISODE_METRICS). A Python exception in a worker (a failed QP or a fall
is NOT one: it ends the episode) or a worker that died closes the env and raises `WorkerError` (a
RuntimeError, one line) naming the env index and the exception or the exit code. The local workers
end quietly (no traceback) when the pipe to the parent ends or the parent process is gone
(`env_worker.worker_main`); Ray ends the actors with their driver.
"""

from __future__ import annotations

import multiprocessing
import os
from dataclasses import asdict

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from hybrid_cola.learning.env import (
    EPISODE_METRICS,
    REWARD_TERMS,
    STEP_SCALAR_HEAD,
    WIRE_GROUPS,
    CollabEnvConfig,
    default_num_envs,
)
from hybrid_cola.learning.env_worker import EnvBlockActor, split_envs, wire_dims, wire_layout, wire_width, worker_main
from hybrid_cola.learning.replan_masked_actor import REPLAN_GROUP
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.parallel import ray_backend
from hybrid_cola.procenv import single_threaded_env

__all__ = ["CollabVecEnv", "WorkerError"]

_COL = {name: j for j, name in enumerate(STEP_SCALAR_HEAD)}  # column of each head scalar in a row's scalars
_TERMS = len(STEP_SCALAR_HEAD)  # first reward-term column; the episode metrics follow the terms


class WorkerError(RuntimeError):
    """A worker raised (or died). `env_index`, `worker_traceback` (the worker's traceback text, or "")."""

    def __init__(self, message: str, env_index: int, worker_traceback: str = ""):
        super().__init__(message)
        self.env_index, self.worker_traceback = env_index, worker_traceback


class _PipeWorkers:
    """`num_workers` local worker processes (`env_worker.worker_main`) of consecutive blocks of the
    `num_envs` envs (`worker_envs`, `split_envs`), the rows and actions in shared memory.

    rows / actions: the (N, width) float32 / (N, ACTION_DIM) float64 arrays the workers write / read.
    `request(messages)`: message w to worker w, then every reply (a dead worker's: an "error" reply).
    """

    def __init__(self, cfg: CollabEnvConfig, num_envs: int, num_workers: int, width: int):
        ctx = multiprocessing.get_context("spawn")
        self.worker_envs = worker_envs = split_envs(num_envs, num_workers)
        self._rows_raw = ctx.RawArray("f", num_envs * width)
        self._actions_raw = ctx.RawArray("d", num_envs * ACTION_DIM)
        self.rows = np.frombuffer(self._rows_raw, dtype=np.float32).reshape(num_envs, width)
        self.actions = np.frombuffer(self._actions_raw, dtype=np.float64).reshape(num_envs, ACTION_DIM)
        self._conns, self.procs = [], []
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        pin = len(cpus) > 0 and len(worker_envs) <= len(cpus)
        with single_threaded_env():
            for w, env_indices in enumerate(worker_envs):
                parent, child = ctx.Pipe()
                cpu = cpus[w] if pin else None
                proc = ctx.Process(target=worker_main,
                                   args=(child, cfg, env_indices, self._rows_raw, self._actions_raw, cpu),
                                   daemon=True, name=f"collab-env-worker-{w}")
                proc.start()
                child.close()
                self._conns.append(parent)
                self.procs.append(proc)

    def request(self, messages: list[tuple]) -> list[tuple]:
        sent = []
        for conn, msg in zip(self._conns, messages):
            try:
                conn.send(msg)
                sent.append(True)
            except OSError:  # BrokenPipeError, ConnectionResetError: the worker died
                sent.append(False)
        replies = []
        for w, conn in enumerate(self._conns):
            try:
                if not sent[w]:
                    raise EOFError
                reply = conn.recv()
            except (EOFError, OSError):
                self.procs[w].join(timeout=1.0)  # its exit code
                code = self.procs[w].exitcode
                envs = ", ".join(map(str, self.worker_envs[w]))
                reply = ("error", self.worker_envs[w][0], f"worker process of envs {envs} died (exit code {code})", "")
            replies.append(reply)
        return replies

    def close(self) -> None:
        """Ask the workers to exit, then terminate any that did not."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (OSError, BrokenPipeError):
                pass
        for proc, conn in zip(self.procs, self._conns):
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout=2.0)
            conn.close()


class _RayWorkers:
    """Ray actors (`env_worker.EnvBlockActor`, one CPU each): `_PipeWorkers`' interface, the rows
    copied from each actor's reply into `rows`, the actions of a "step" sent with the request.

    address: the Ray cluster (None: a local instance of one CPU per worker, or the Ray session
    this process already has); num_workers None: min(num_envs, local cores) on a new local
    instance, min(num_envs, the cluster's CPUs) otherwise. Closing stops the actors and the
    session it opened.
    """

    def __init__(self, cfg: CollabEnvConfig, num_envs: int, num_workers: int | None, width: int, address: str | None):
        self.ray = ray_backend.import_ray()
        self.rows = np.zeros((num_envs, width), dtype=np.float32)
        self.actions = np.zeros((num_envs, ACTION_DIM), dtype=np.float64)
        local_cpus = min(num_envs, default_num_envs()) if num_workers is None else int(num_workers)
        self._session = ray_backend.ray_session(address, num_cpus=local_cpus)
        self.info = self._session.__enter__()
        self._actors = []
        try:
            if num_workers is None:
                num_workers = local_cpus if self.info.started_here else min(num_envs, max(1, self.info.cluster_cpus))
            self.worker_envs = worker_envs = split_envs(num_envs, int(num_workers))
            if len(worker_envs) > self.info.cluster_cpus:
                raise ray_backend.BackendError(
                    f"--backend ray: {len(worker_envs)} env workers of one CPU each need {len(worker_envs)} CPUs, "
                    f"the Ray cluster at {self.info.address} has {self.info.cluster_cpus}")
            actor_cls = ray_backend.remote_class(EnvBlockActor)
            cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
            # a cluster of this machine alone: one actor per core, pinned as the local workers are
            pin = ray_backend.only_this_machine() and 0 < len(worker_envs) <= len(cpus)
            self._actors = [actor_cls.remote(cfg, envs, cpus[w] if pin else None) for w, envs in enumerate(worker_envs)]
        except BaseException:
            self.close()
            raise

    def request(self, messages: list[tuple]) -> list[tuple]:
        refs = []
        for (cmd, arg), actor, envs in zip(messages, self._actors, self.worker_envs):
            actions = self.actions[envs[0]:envs[-1] + 1] if cmd == "step" else None
            refs.append(actor.request.remote(cmd, arg, actions))
        replies = []
        try:
            results = self.ray.get(refs)  # one wait for all
        except self.ray.exceptions.RayError:
            results = [None] * len(refs)  # which actor failed: asked one by one below
        for ref, envs, result in zip(refs, self.worker_envs, results):
            try:
                reply, rows = result if result is not None else self.ray.get(ref)
            except self.ray.exceptions.RayError as exc:  # the actor died, or its node
                text = " ".join(str(exc).split())[:300]
                listed = ", ".join(map(str, envs))
                reply, rows = ("error", envs[0], f"Ray actor of envs {listed} failed: {type(exc).__name__}: {text}", ""), None
            if rows is not None:
                self.rows[envs[0]:envs[-1] + 1] = rows
            replies.append(reply)
        return replies

    def close(self) -> None:
        """Kill the actors; end the Ray session if this object opened it."""
        for actor in self._actors:
            try:
                self.ray.kill(actor)
            except Exception:  # noqa: BLE001 - already dead, or the session is gone
                pass
        self._actors = []
        self._session.__exit__(None, None, None)


class CollabVecEnv(VecEnv):
    """N `CollabEnv`s in worker processes, as an rsl_rl `VecEnv` (CPU tensors).

    cfg: the env config; num_envs: envs (default: one per core); num_workers: processes (default:
    min(num_envs, cores); backend "ray" on a running cluster: min(num_envs, its CPUs)). backend: "local"
    (worker processes on this machine) or "ray" (Ray actors); address: the Ray cluster (backend
    "ray"; None: a local Ray instance, or the session this process already has). `backend_info()`
    says which ran. `reset_all(epoch)` restarts every env at episode 0 of `epoch`
    (deterministic); `counters()` / `set_counters()` read and restore each env's episode counters
    (N, 3) [epoch, episode, episodes_total].
    """

    def __init__(self, cfg: CollabEnvConfig | None = None, num_envs: int | None = None, device: str = "cpu",
                 num_workers: int | None = None, backend: str = "local", address: str | None = None):
        cfg = CollabEnvConfig() if cfg is None else cfg
        num_envs = default_num_envs() if num_envs is None else int(num_envs)
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        ray_backend.check_backend(backend, address)
        if num_workers is not None and not 1 <= int(num_workers) <= num_envs:
            raise ValueError(f"num_workers must be in [1, num_envs = {num_envs}], got {num_workers}")
        self.env_cfg = cfg
        self.cfg = asdict(cfg)
        self.num_envs = num_envs
        self.num_actions = ACTION_DIM
        self.max_episode_length = cfg.max_episode_length
        self.device = device
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.backend = backend
        self._closed = True  # until the workers exist (close() has nothing to stop)
        self._dims = wire_dims(cfg)
        self._layout = wire_layout(self._dims)
        width = wire_width(self._dims)
        if backend == "ray":
            self._workers = _RayWorkers(cfg, num_envs, num_workers, width, address)
        else:
            self._workers = _PipeWorkers(cfg, num_envs, min(num_envs, default_num_envs()) if num_workers is None
                                         else int(num_workers), width)
        self._closed = False
        self.worker_envs = self._workers.worker_envs
        self.num_workers = len(self.worker_envs)
        self._rows, self._actions = self._workers.rows, self._workers.actions
        self._obs = self._reset_all_workers(0)

    @property
    def _procs(self) -> list:
        """The local worker processes ([] with Ray actors)."""
        return getattr(self._workers, "procs", [])

    def backend_info(self) -> dict:
        """What a run folder records: {"backend", "workers"} (+ "ray": `RayInfo.as_dict()` for ray)."""
        info = {"backend": self.backend, "workers": self.num_workers}
        if self.backend == "ray":
            info["ray"] = self._workers.info.as_dict()
        return info

    # -- worker messaging --------------------------------------------------------------------------
    def _request(self, messages: list[tuple]) -> list[tuple]:
        """Send message w to worker w, then gather every reply; WorkerError (env closed) on a failure."""
        if self._closed:
            raise RuntimeError("CollabVecEnv is closed")
        replies, failure = self._workers.request(messages), None
        for reply in replies:
            if reply[0] == "error" and failure is None:
                failure = WorkerError(f"learning env {reply[1]} failed: {reply[2]}", reply[1], reply[3])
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
        replanned = scalars[:, _COL["command_replanned"], None] > 0.5
        groups[REPLAN_GROUP] = torch.from_numpy(replanned.astype(np.float32)).to(self.device)
        return TensorDict(groups, batch_size=[self.num_envs], device=self.device), scalars

    def _reset_all_workers(self, epoch: int) -> TensorDict:
        self._request([("reset", int(epoch))] * self.num_workers)
        obs = self._gather()[0]
        obs[REPLAN_GROUP].zero_()
        return obs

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
        rewards = torch.tensor(scalars[:, _COL["reward"]], dtype=torch.float32, device=self.device)
        terminated, time_outs = scalars[:, _COL["terminated"]] > 0.5, scalars[:, _COL["time_out"]] > 0.5
        done = terminated | time_outs
        dones = torch.tensor(done, dtype=torch.long, device=self.device)
        self.episode_length_buf += 1
        self.episode_length_buf[torch.from_numpy(done).to(self.device)] = 0
        n_terms = len(REWARD_TERMS)
        terms = torch.from_numpy(scalars[:, _TERMS:_TERMS + n_terms].copy())  # not a view of the observations
        log = {f"/reward/{k}": terms[:, j] for j, k in enumerate(REWARD_TERMS)}
        ended = scalars[:, _COL["has_episode"]] > 0.5
        if ended.any():
            for j, k in enumerate(EPISODE_METRICS):
                log[f"/episode/{k}"] = torch.tensor(scalars[ended, _TERMS + n_terms + j], dtype=torch.float32)
        extras = {"time_outs": torch.tensor(time_outs, device=self.device),
                  "command_replanned": self._obs[REPLAN_GROUP][:, 0] > 0.5, "log": log}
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

    def set_curriculum_level(self, level: float) -> None:
        """Every env's curriculum level (`CollabEnv.curriculum_level`), effective from its next episode start."""
        self._request([("set_curriculum_level", float(level))] * self.num_workers)

    def close(self) -> None:
        """Stop the workers (idempotent): ask them to exit, then terminate any that did not (Ray: kill
        the actors, and end the Ray session the env started)."""
        if getattr(self, "_closed", True):
            return
        self._closed = True
        self._workers.close()

    def __enter__(self) -> CollabVecEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
