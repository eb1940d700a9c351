"""Training runs: the residual teacher (BC start + rsl_rl PPO) and the proprioceptive student (DAgger).

`train(cfg, run_dir)` builds the `CollabVecEnv`, rsl_rl's `OnPolicyRunner` (teacher) or
`DistillationRunner` (student) from the typed configs (`learning.train_config`: `ppo_runner_cfg`,
`distillation_runner_cfg` give the rsl_rl dicts), and drives the iterations itself (rollout, update, log: the body of
`OnPolicyRunner.learn`) in segments, so that it can checkpoint and resume exactly:

- segments: every env is restarted deterministically (reset epoch = iteration, `CollabVecEnv.reset_all`)
  at the segment boundaries, the iterations that are multiples of `restart_every_iterations` and
  (teacher) the switch from BC to PPO (`bc_iterations`). They depend on the iteration only, never
  on the wall clock or on checkpointing, so what is trained is the same for every
  `checkpoint_every_s`, and a resumed run restarts the envs at its checkpoint's boundary exactly
  as the uninterrupted run did: `resume=True` gives the same parameters and losses, bit for bit,
  as if the run had not been stopped;
- checkpoints, only at boundaries: the first boundary after `checkpoint_every_s` of wall time since
  the last checkpoint, the switch from BC to PPO and the last iteration (a boundary or not), to
  `run_dir/checkpoints/model_<iteration>.pt` (the last `keep_checkpoints` kept): runner state
  (models with their observation normalisers, optimiser), iteration, torch / numpy / python RNG
  states, the envs' episode counters, the DAgger dataset; plus `run_dir/policy.pt`, the policy
  file of the trained actor (`policy.save_policy_file`, what `hybrid_cola/checkpoints/` ships), a
  copy of it kept as `run_dir/policies/policy_<iteration>.pt` (learning curves are scored on
  them), and at the switch `run_dir/policy_bc.pt` (the cloned teacher).
- the range curriculum (`env.curriculum`, `learning.curriculum`): its level is updated at each
  boundary from the falls of the episodes that ended in the segment, before the envs restart, and
  is part of the checkpoint. A killed run loses at most
  `checkpoint_every_s` of wall time plus one segment.

A checkpoint holds tensors and plain Python data only (the numpy and python RNG states and the
env counters converted to tensors and ints), written atomically and durably (`hybrid_cola.atomic_io`:
tmp file, fsync, os.replace) and loaded with `torch.load(weights_only=True)`, so that loading a file runs no
code (one that asks for a Python object is refused: `UnsafeCheckpointError`). Resuming uses the
newest intact checkpoint (a truncated or corrupt newer one is skipped with a one-line warning on
stderr); resuming a run from its last checkpoint when that is not a boundary (a finished run
extended with a larger `iterations`) restarts the envs there, so it differs from a run trained to
the larger total in one go (a warning says so).

The env workers run on this machine (backend "local") or as Ray actors (backend "ray", on a local
Ray instance or the cluster at `address`): the same envs, so the same training, bit for bit; a run
may be resumed on the other backend. config.json and each checkpoint record the backend
("backend": `CollabVecEnv.backend_info()`).

`run_dir` also gets `.lock` (held while a run writes the folder: `hybrid_cola.folder_lock`), `config.json` (the resolved config and the rsl_rl dicts), TensorBoard event
files (rsl_rl's logger), `train_log.txt` (rsl_rl's per-iteration printout) and, on the terminal,
a progress bar with ETA. `iterations` is the TOTAL: resuming with the same command finishes the run
(a total below the checkpoint's iteration is refused; equal to it: nothing to do).

Teacher: the first `bc_iterations` clone the env's privileged expert (`expert.py`, `BCConfig`),
the rest are PPO. Student: the student acts (DAgger), the teacher labels each visited state with
its action; the pairs are aggregated (`dataset.AggregateDataset`) and the behaviour-cloning loss
||a_student - a_teacher||^2 is fitted on mini-batches of all of them. The WBC's part of
A_collab = A_wbc + A_teacher is the same frozen controller under both, so cloning the teacher's
residual action is cloning A_collab.
"""

from __future__ import annotations

import contextlib
import json
import random
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_cola.atomic_io import write_text_atomic
from hybrid_cola.folder_lock import exclusive_folder
from hybrid_cola.learning.checkpoints import (
    TRAIN_FORMAT,
    checkpoint_files,
    policy_meta_of,
    resume_checkpoint,
    rng_state,
    set_rng_state,
)
from hybrid_cola.learning.dataset import AggregateDataset
from hybrid_cola.learning.policy import CheckpointError, load_plain_file, save_policy_file
from hybrid_cola.learning.replan_masked_actor import REPLAN_GROUP
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.learning.run_checks import check_resumable, check_teacher, init_from_checkpoint
from hybrid_cola.learning.run_files import naming_run_files, open_train_log
from hybrid_cola.learning.torch_files import atomic_torch_save
from hybrid_cola.learning.train_config import (
    StudentTrainConfig,
    TeacherTrainConfig,
    TrainConfig,
    config_to_dict,
    distillation_runner_cfg,
    kind_of,
    ppo_runner_cfg,
)
from hybrid_cola.learning.updates import UpdateRules, scale_output_layer
from hybrid_cola.learning.vec_env import CollabVecEnv
from hybrid_cola.procenv import temporary_env
from hybrid_cola.robots.g1 import NUM_JOINTS

__all__ = ["train", "TrainSummary", "check_teacher"]


@dataclass
class TrainSummary:
    """What a `train` call did. losses: iteration -> rsl_rl loss dict of that iteration."""

    run_dir: Path
    start_iteration: int
    end_iteration: int
    checkpoints: list[Path]
    losses: dict[int, dict[str, float]]
    policy_path: Path


class _Run(UpdateRules):
    """One training run (see `train`): the runner, its env and the checkpoint bookkeeping."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, env, log_file):
        import torch
        from rsl_rl.runners import DistillationRunner, OnPolicyRunner

        self.cfg, self.run_dir, self.env, self.kind = cfg, run_dir, env, kind_of(cfg)
        self.ckpt_dir = run_dir / "checkpoints"
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        np.random.seed(cfg.seed)
        random.seed(cfg.seed)
        if self.kind == "teacher":
            self.train_cfg = ppo_runner_cfg(cfg)
            runner_cls = OnPolicyRunner
        else:
            self.teacher_meta = check_teacher(cfg)
            self.train_cfg = distillation_runner_cfg(cfg, self.teacher_meta)
            runner_cls = DistillationRunner
        with contextlib.redirect_stdout(log_file), warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            self.runner = runner_cls(env, self.train_cfg, log_dir=str(run_dir), device="cpu")
            for warning in caught:  # e.g. rsl_rl's note on gradient_length: in the log, not on stderr
                print(f"warning: {warning.category.__name__}: {warning.message}")
        self.alg = self.runner.alg
        if self.kind == "teacher" and cfg.freeze_actor_normaliser:
            # rsl_rl's EmpiricalNormalization stops updating once count >= until; not in the state dict,
            # so loading the init_from or resume checkpoint leaves it set
            self.alg.actor.obs_normalizer.until = 0
        self.curriculum = cfg.env.curriculum
        self.curriculum_level = self.curriculum.start_level
        self.segment_fell: list[bool] = []  # falls of the episodes that ended in the current segment
        self.dataset = None
        if self.kind == "student" or cfg.bc_iterations > 0 or cfg.init_from:
            group = "student" if self.kind == "student" else "teacher"
            dcfg = cfg.dataset if self.kind == "student" else cfg.bc.dataset
            self.dataset_group = group
            self.dataset = AggregateDataset(dcfg.capacity, env.get_observations()[group].shape[1], ACTION_DIM)

    def initialise(self, init_ckpt: tuple[Path, dict] | None = None) -> None:
        """Fresh run: episode counters at zero, near-zero initial actions; a student also loads its
        teacher. init_ckpt: the (path, checkpoint) of `init_from` (`_init_from_checkpoint`)."""
        import torch

        self.env.set_counters(np.zeros((self.env.num_envs, 3), dtype=np.int64))

        if self.kind == "teacher":
            if init_ckpt is not None:
                self._load_init_from(*init_ckpt)
            else:
                scale_output_layer(self.alg.actor, self.cfg.actor.output_init_scale)
            if self.cfg.joint_action_std is not None:
                with torch.no_grad():
                    self.alg.actor.distribution.std_param[:NUM_JOINTS] = self.cfg.joint_action_std
        else:
            payload = load_plain_file(Path(self.cfg.teacher), "teacher")  # checked by check_teacher
            self.alg.load({"actor_state_dict": payload["state_dict"]}, {"teacher": True}, strict=True)
            # the student starts as the WBC alone too (a random student's actions make the first rollouts falls)
            scale_output_layer(self.alg.student, self.cfg.student.output_init_scale)

    def _load_init_from(self, path: Path, ckpt: dict) -> None:
        """Actor, critic (with normalisers) and DAgger dataset of a teacher training checkpoint, or the
        actor alone (with its normaliser and action std) of a policy file (`init_from`)."""
        try:
            if "policy_state_dict" in ckpt:
                self.alg.load({"actor_state_dict": ckpt["policy_state_dict"]}, {"actor": True}, strict=True)
                return
            self.alg.load(ckpt["runner"], {"actor": True, "critic": True}, strict=True)
            if "dataset" in ckpt:
                self.dataset.load_state_dict(ckpt["dataset"])
        except (RuntimeError, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(f"init_from {path}: its networks do not fit this run: {' '.join(str(exc).split())}") from None

    def restore(self, path: Path, ckpt: dict) -> int:
        """Load a training checkpoint's runner state, RNGs and env counters; returns its iteration.
        CheckpointError naming the file if its contents do not fit this run."""
        try:
            self.alg.load(ckpt["runner"], None, strict=True)
            if self.dataset is not None and "dataset" in ckpt:
                self.dataset.load_state_dict(ckpt["dataset"])
            if "ppo_learning_rate" in ckpt:  # rsl_rl's load reads it off the optimiser, which BC iterations set to theirs
                self.alg.learning_rate = float(ckpt["ppo_learning_rate"])
            self.env.set_counters(ckpt["env_counters"].numpy())
            self.curriculum_level = float(ckpt.get("curriculum_level", self.curriculum.start_level))
            self.runner.logger.tot_timesteps = int(ckpt["logger"]["tot_timesteps"])
            self.runner.logger.tot_time = float(ckpt["logger"]["tot_time"])
            set_rng_state(ckpt["rng"])
        except (RuntimeError, KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            raise CheckpointError(f"training checkpoint {path}: does not fit this run: "
                                  f"{type(exc).__name__}: {' '.join(str(exc).split())}") from None
        return int(ckpt["iteration"])

    def is_boundary(self, iteration: int) -> bool:
        """True if the envs restart after `iteration` iterations (a segment boundary, module docstring)."""
        return iteration % self.cfg.restart_every_iterations == 0 or (
            self.kind == "teacher" and iteration == self.cfg.bc_iterations)

    def save(self, iteration: int, bc_copy: bool = False) -> Path:
        """Checkpoint after `iteration` iterations (atomic, durable), prune old ones, write policy.pt
        (and policy_bc.pt if `bc_copy`: the cloned teacher at the switch to PPO)."""
        import torch

        ckpt = {"format": TRAIN_FORMAT, "kind": self.kind, "iteration": int(iteration), "runner": self.alg.save(),
                "rng": rng_state(), "env_counters": torch.from_numpy(np.asarray(self.env.counters(), dtype=np.int64)),
                "config": config_to_dict(self.cfg), "backend": self.env.backend_info(),
                "logger": {"tot_timesteps": int(self.runner.logger.tot_timesteps),
                           "tot_time": float(self.runner.logger.tot_time)}}
        if self.kind == "teacher":
            ckpt["ppo_learning_rate"] = float(self.alg.learning_rate)
        if self.curriculum.enabled:
            ckpt["curriculum_level"] = float(self.curriculum_level)
        if self.dataset is not None:
            ckpt["dataset"] = self.dataset.state_dict()
        path = self.ckpt_dir / f"model_{iteration:06d}.pt"
        atomic_torch_save(ckpt, path)
        meta, state = policy_meta_of(ckpt)
        save_policy_file(self.run_dir / "policy.pt", meta, state)
        save_policy_file(self.run_dir / "policies" / f"policy_{iteration:06d}.pt", meta, state)
        if bc_copy:
            save_policy_file(self.run_dir / "policy_bc.pt", meta, state)
        for _, old in checkpoint_files(self.run_dir)[:-self.cfg.keep_checkpoints]:
            old.unlink()
        return path

    def advance_curriculum(self, iteration: int, log_file) -> None:
        """At a segment boundary (after `iteration` iterations): the curriculum's next level from the
        segment's finished episodes (`CurriculumConfig.next_level`), logged; the segment's record cleared."""
        fell, self.segment_fell = self.segment_fell, []
        if not self.curriculum.enabled:
            return
        self.curriculum_level = self.curriculum.next_level(self.curriculum_level, fell)
        success = 1.0 - sum(fell) / len(fell) if fell else float("nan")
        speed_cap, yaw_cap = self.curriculum.caps(self.curriculum_level)
        print(f"curriculum after iteration {iteration}: {len(fell)} episodes, success {success:.2f} -> level "
              f"{self.curriculum_level:.2f} (random partner <= {speed_cap:.2f} m/s, {yaw_cap:.2f} rad/s)", file=log_file)
        writer = self.runner.logger.writer
        if writer is not None and hasattr(writer, "add_scalar"):
            writer.add_scalar("Curriculum/level", self.curriculum_level, iteration)
            writer.add_scalar("Curriculum/segment_success", success, iteration)

    def restart_envs(self, epoch: int):
        """Deterministic reset of every env (reset epoch = `epoch`, at the curriculum's level) and of
        the logger's running sums."""
        if self.curriculum.enabled:
            self.env.set_curriculum_level(self.curriculum_level)
        obs = self.env.reset_all(epoch)
        self.runner.logger.cur_reward_sum.zero_()
        self.runner.logger.cur_episode_length.zero_()
        return obs

    def iteration(self, obs, it: int, start_it: int, log_file):
        """One learning iteration (rollout, returns, update, log); returns (obs, loss dict)."""
        import torch
        from rsl_rl.utils import check_nan

        alg, env, logger = self.alg, self.env, self.runner.logger
        bc = self.kind == "teacher" and it < self.cfg.bc_iterations
        beta = self.cfg.bc.expert_fraction(it, self.cfg.bc_iterations) if bc else 0.0
        if self.kind == "teacher":  # BC and PPO share the optimiser; PPO's own schedule sets its lr from here on
            for group in alg.optimizer.param_groups:
                group["lr"] = self.cfg.bc.learning_rate if bc else alg.learning_rate
        masked = self.kind == "teacher" and self.cfg.replan_masked_exploration
        t0 = time.time()
        with torch.inference_mode():
            for _ in range(self.cfg.num_steps_per_env):
                actions = alg.act(obs)
                if beta > 0.0:
                    use_expert = (torch.rand(env.num_envs) < beta).unsqueeze(1)
                    actions = torch.where(use_expert, obs["expert"].to(actions.dtype), actions)
                obs, rewards, dones, extras = env.step(actions)
                check_nan(obs, rewards, dones)
                if self.curriculum.enabled and "/episode/fell" in extras["log"]:
                    self.segment_fell.extend(bool(f > 0.5) for f in extras["log"]["/episode/fell"].tolist())
                alg.process_env_step(obs, rewards, dones, extras)
                if masked:  # the transition's flag: did ITS step replan (the new observation's group)
                    alg.storage.observations[REPLAN_GROUP][alg.storage.step - 1] = obs[REPLAN_GROUP]
                logger.process_env_step(rewards, dones, extras, None)
            collect_s = time.time() - t0
            alg.compute_returns(obs)
        t1 = time.time()
        if bc:
            losses = self._bc_update()
        elif self.kind == "teacher" and self.cfg.critic_only(it):
            losses = self._critic_update()
        elif self.kind == "student":
            losses = self._student_update()
        else:
            weight = self.cfg.bc.regularisation_weight(self.cfg.ppo_update_index(it)) if self._regularised else 0.0
            expert_obs = alg.storage.observations.flatten(0, 1).clone() if weight > 0.0 else None
            if masked:
                self._recompute_masked_log_probs()
            losses = alg.update()
            if expert_obs is not None:
                self.dataset.add(expert_obs["teacher"], expert_obs["expert"])
                losses["expert_regularisation"] = self._fit_dataset(alg.actor, self.cfg.bc.dataset, scale=weight)
                losses["expert_regularisation_weight"] = weight
        learn_s = time.time() - t1
        self.runner.current_learning_iteration = it
        with contextlib.redirect_stdout(log_file):
            logger.log(it=it, start_it=start_it, total_it=self.cfg.iterations, collect_time=collect_s,
                       learn_time=learn_s, loss_dict=losses, learning_rate=alg.learning_rate,
                       action_std=alg.get_policy().output_std, rnd_weight=None)
        return obs, losses


def _progress_bar(total: int, initial: int, enabled: bool, kind: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, desc=f"train {kind}", unit="it", dynamic_ncols=True)


def train(cfg: TrainConfig, run_dir: str | Path, *, resume: bool = False, env=None, progress: bool = True,
          store_code_state: bool = True, backend: str = "local", address: str | None = None) -> TrainSummary:
    """Train a teacher (`TeacherTrainConfig`) or a student (`StudentTrainConfig`) up to `cfg.iterations`.

    run_dir: the run folder (see the module docstring). resume: continue from the newest intact
    checkpoint of run_dir (`resume_checkpoint`); ValueError (nothing in run_dir written) if there is
    none, if the config differs beyond RESUMABLE_OVERRIDES or if `cfg.iterations` is below the
    checkpoint's iteration; equal to it: nothing to do (no iteration, nothing written, no env built).
    env: an existing `CollabVecEnv` with `cfg.env` and `cfg.num_envs` (not closed here; default: one
    is built and closed). store_code_state: let rsl_rl's logger write the git state to run_dir/git.
    backend, address: where the env built here runs its workers (`CollabVecEnv`: "local", or "ray"
    on the cluster at address / a local Ray instance); BackendError (a ValueError) if ray is missing.
    Every file given (checkpoint, init_from, teacher) is checked before any env is built. The run
    holds run_dir (`hybrid_cola.folder_lock`): a second train() into the same folder, from any
    process, is a FolderBusyError (a ValueError) before it reads or writes anything there.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with exclusive_folder(run_dir, "training run folder"):
        ckpt = init_ckpt = None
        if resume:
            path, ckpt = resume_checkpoint(run_dir)
            if ckpt["kind"] != kind_of(cfg):
                raise ValueError(f"cannot resume from {path}: it is a {ckpt['kind']} run")
            check_resumable(ckpt["config"], cfg, path)
            done = int(ckpt["iteration"])
            if cfg.iterations < done:
                raise ValueError(f"--iterations {cfg.iterations} is below the iteration {done} of {path}: "
                                 f"iterations is the run's TOTAL (give at least {done})")
            if cfg.iterations == done:
                return TrainSummary(run_dir, done, done, [], {}, run_dir / "policy.pt")
        elif isinstance(cfg, TeacherTrainConfig) and cfg.init_from:
            init_ckpt = init_from_checkpoint(cfg)
        if isinstance(cfg, StudentTrainConfig):
            check_teacher(cfg)
        if env is not None and (env.num_envs != cfg.num_envs or env.env_cfg != cfg.env):
            raise ValueError("train: the given env does not match cfg.env / cfg.num_envs")
        own_env = env is None
        if own_env:
            env = CollabVecEnv(cfg.env, cfg.num_envs, backend=backend, address=address)
        checkpoints, losses, run = [], {}, None
        with open_train_log(run_dir / "train_log.txt") as log_file, naming_run_files(run_dir):
            try:
                run = _Run(cfg, run_dir, env, log_file)
                if ckpt is None:
                    run.initialise(init_ckpt)
                    start_it = 0
                else:
                    start_it = run.restore(path, ckpt)
                    if not run.is_boundary(start_it):
                        print(f"hybrid-cola: warning: {path} is not at a segment boundary (restart_every_iterations "
                              f"{cfg.restart_every_iterations}): the envs restart at iteration {start_it}, so this run "
                              f"differs from one trained to {cfg.iterations} iterations in one go", file=sys.stderr, flush=True)
                write_text_atomic(run_dir / "config.json", json.dumps(
                    {"kind": run.kind, "config": config_to_dict(cfg), "rsl_rl": run.train_cfg,
                     "resumed_from_iteration": start_it if resume else None, "backend": env.backend_info()},
                    indent=2, default=str))
                obs = run.restart_envs(start_it)
                if not store_code_state:
                    run.runner.logger.git_status_repos = []
                with contextlib.redirect_stdout(log_file), temporary_env({"GIT_OPTIONAL_LOCKS": "0"}):
                    run.runner.logger.init_logging_writer()
                run.alg.train_mode()
                last_ckpt_s = time.monotonic()
                with _progress_bar(cfg.iterations, start_it, progress, run.kind) as bar:
                    for it in range(start_it, cfg.iterations):
                        obs, losses[it] = run.iteration(obs, it, start_it, log_file)
                        bar.update(1)
                        bar.set_postfix({k: f"{v:.3g}" for k, v in losses[it].items()}, refresh=False)
                        done_it = it + 1
                        switch = run.kind == "teacher" and done_it == cfg.bc_iterations  # BC ends: keep the clone
                        boundary = run.is_boundary(done_it)
                        if boundary:
                            run.advance_curriculum(done_it, log_file)
                        due = boundary and time.monotonic() - last_ckpt_s >= cfg.checkpoint_every_s
                        if switch or done_it == cfg.iterations or due:
                            checkpoints.append(run.save(done_it, bc_copy=switch))
                            last_ckpt_s = time.monotonic()
                        if boundary and done_it < cfg.iterations:  # never depends on the checkpoints
                            obs = run.restart_envs(done_it)
            finally:
                writer = run.runner.logger.writer if run is not None else None
                if writer is not None and hasattr(writer, "close"):  # TensorBoard's SummaryWriter
                    writer.close()
                if own_env:
                    env.close()
        return TrainSummary(run_dir, start_it, cfg.iterations, checkpoints, losses, run_dir / "policy.pt")
