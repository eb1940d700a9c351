"""Training: the residual teacher (BC start + rsl_rl PPO) and the proprioceptive student (DAgger).

`train(cfg, run_dir)` builds the `CollabVecEnv`, rsl_rl's `OnPolicyRunner` (teacher) or
`DistillationRunner` (student) from the typed configs below (`ppo_runner_cfg`, `distillation_runner_cfg`
give the rsl_rl dicts), and drives the iterations itself (rollout, update, log: the body of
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
  file of the trained actor (`policy.save_policy_file`, what `hybrid_cola/checkpoints/` ships), and
  at the switch `run_dir/policy_bc.pt` (the cloned teacher). A killed run loses at most
  `checkpoint_every_s` of wall time plus one segment.

A checkpoint holds tensors and plain Python data only (the numpy and python RNG states and the
env counters converted to tensors and ints), written atomically and durably (`hybrid_cola.atomic_io`:
tmp file, fsync, os.replace) and loaded with `torch.load(weights_only=True)`, so that loading a file runs no
code (one that asks for a Python object is refused: `UnsafeCheckpointError`). Resuming uses the
newest intact checkpoint (a truncated or corrupt newer one is skipped with a one-line warning on
stderr); resuming a run from its last checkpoint when that is not a boundary (a finished run
extended with a larger `iterations`) restarts the envs there, so it differs from a run trained to
the larger total in one go (a warning says so).

`run_dir` also gets `config.json` (the resolved config and the rsl_rl dicts), TensorBoard event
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
import dataclasses
import errno
import json
import random
import re
import sys
import time
import typing
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hybrid_cola.atomic_io import write_text_atomic
from hybrid_cola.learning.dataset import AggregateDataset, DatasetConfig
from hybrid_cola.learning.env import CollabEnvConfig, default_num_envs
from hybrid_cola.learning.policy import (
    CheckpointError,
    PolicyMeta,
    UnsafeCheckpointError,
    load_plain_file,
    load_policy_file,
    save_policy_file,
)
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.learning.torch_files import atomic_torch_save
from hybrid_cola.procenv import temporary_env
from hybrid_cola.robots.g1 import NUM_JOINTS

TRAIN_FORMAT = "hybrid-cola-train-v2"  # v2: tensors and plain data only (weights_only loading)
KINDS = ("teacher", "student")
CHECKPOINT_RE = re.compile(r"^model_(\d+)\.pt$")
# config fields a resumed run may change (the others must match the run's)
RESUMABLE_OVERRIDES = ("iterations", "checkpoint_every_s", "keep_checkpoints")

__all__ = ["NetworkConfig", "PPOConfig", "BCConfig", "DatasetConfig", "DistillationConfig", "TeacherTrainConfig", "StudentTrainConfig",
           "ppo_runner_cfg", "distillation_runner_cfg", "train", "TrainSummary", "latest_checkpoint",
           "resume_checkpoint", "load_training_checkpoint", "policy_meta_of", "config_to_dict", "config_from_dict"]


def _check_positive(owner: str, name: str, value, integer: bool = False) -> None:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool) if integer else np.isfinite(value)
    if not ok or value <= 0:
        raise ValueError(f"{owner}.{name} must be {'an integer' if integer else 'finite and'} > 0, got {value!r}")


@dataclass(frozen=True)
class NetworkConfig:
    """An rsl_rl `MLPModel`.

    init_std: initial action-noise std (stochastic actors only). output_init_scale: the last layer's
    weights and bias are multiplied by this at initialisation (PPO actor), so that the initial
    actions are ~0: the policy starts as the WBC alone.
    """

    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    obs_normalization: bool = True
    init_std: float = 0.3
    output_init_scale: float = 0.01

    def __post_init__(self) -> None:
        if not self.hidden_dims or not all(isinstance(h, int) and h > 0 for h in self.hidden_dims):
            raise ValueError(f"NetworkConfig.hidden_dims must be positive integers, got {self.hidden_dims}")
        _check_positive("NetworkConfig", "init_std", self.init_std)
        if not (np.isfinite(self.output_init_scale) and self.output_init_scale >= 0):
            raise ValueError(f"NetworkConfig.output_init_scale must be finite and >= 0, got {self.output_init_scale}")

    def rsl_rl(self, stochastic: bool) -> dict:
        """The rsl_rl model dict (class MLPModel; Gaussian output with a learned scalar std if stochastic)."""
        d = {"class_name": "MLPModel", "hidden_dims": list(self.hidden_dims), "activation": self.activation,
             "obs_normalization": self.obs_normalization}
        if stochastic:
            d["distribution_cfg"] = {"class_name": "GaussianDistribution", "init_std": self.init_std, "std_type": "scalar"}
        return d


@dataclass(frozen=True)
class PPOConfig:
    """rsl_rl PPO (cola-method.md section 4: the release's values)."""

    learning_rate: float = 1e-4
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    entropy_coef: float = 0.005
    clip_param: float = 0.2
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    gamma: float = 0.99
    lam: float = 0.95
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    use_clipped_value_loss: bool = True

    def __post_init__(self) -> None:
        for name in ("learning_rate", "desired_kl", "clip_param", "gamma", "lam", "max_grad_norm"):
            _check_positive("PPOConfig", name, getattr(self, name))
        for name in ("num_learning_epochs", "num_mini_batches"):
            _check_positive("PPOConfig", name, getattr(self, name), integer=True)
        if self.schedule not in ("adaptive", "fixed"):
            raise ValueError(f"PPOConfig.schedule must be 'adaptive' or 'fixed', got {self.schedule!r}")


@dataclass(frozen=True)
class DistillationConfig:
    """rsl_rl Distillation (cola-method.md section 4)."""

    learning_rate: float = 1e-3
    num_learning_epochs: int = 2
    gradient_length: int = 15
    loss_type: str = "mse"
    max_grad_norm: float | None = None

    def __post_init__(self) -> None:
        _check_positive("DistillationConfig", "learning_rate", self.learning_rate)
        for name in ("num_learning_epochs", "gradient_length"):
            _check_positive("DistillationConfig", name, getattr(self, name), integer=True)
        if self.loss_type not in ("mse", "huber"):
            raise ValueError(f"DistillationConfig.loss_type must be 'mse' or 'huber', got {self.loss_type!r}")


@dataclass(frozen=True)
class BCConfig:
    """The teacher's behaviour-cloning start (DAgger from the env's privileged expert, `expert.py`).

    Each BC iteration rolls out like PPO, except that every env step executes the expert's action
    with probability `expert_fraction(iteration)` (linearly from `expert_fraction_start` at
    iteration 0 to 0 at `expert_fraction_zero_at` x bc_iterations) and the actor's sampled action
    otherwise. Every visited (teacher observation, expert action) joins the aggregated dataset
    (`dataset.AggregateDataset`); then `dataset.updates_per_iteration` Adam steps (PPO's optimiser
    at `learning_rate`) on ||actor mean - expert action||^2 over a mini-batch of the dataset +
    value_loss_coef x the critic's return regression on the rollout (so that PPO starts with a
    critic of the cloned policy).

    ppo_regularisation: after each PPO update, `dataset.updates_per_iteration` more Adam steps (at
    PPO's learning rate) on ppo_regularisation x ||actor mean - expert action||^2 over dataset
    mini-batches, the PPO rollouts' states joining the dataset with the expert's labels (a DAPG-
    style pull towards the expert that keeps PPO from drifting off it); 0: plain PPO.
    """

    learning_rate: float = 1e-3
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    expert_fraction_start: float = 1.0
    expert_fraction_zero_at: float = 0.5
    value_loss_coef: float = 1.0
    ppo_regularisation: float = 0.0

    def __post_init__(self) -> None:
        _check_positive("BCConfig", "learning_rate", self.learning_rate)
        if not (np.isfinite(self.ppo_regularisation) and self.ppo_regularisation >= 0):
            raise ValueError(f"BCConfig.ppo_regularisation must be finite and >= 0, got {self.ppo_regularisation}")
        if not 0.0 <= self.expert_fraction_start <= 1.0:
            raise ValueError(f"BCConfig.expert_fraction_start must be in [0, 1], got {self.expert_fraction_start}")
        if not 0.0 < self.expert_fraction_zero_at <= 1.0:
            raise ValueError(f"BCConfig.expert_fraction_zero_at must be in (0, 1], got {self.expert_fraction_zero_at}")
        if not (np.isfinite(self.value_loss_coef) and self.value_loss_coef >= 0):
            raise ValueError(f"BCConfig.value_loss_coef must be finite and >= 0, got {self.value_loss_coef}")

    def expert_fraction(self, iteration: int, bc_iterations: int) -> float:
        """Share of env steps that execute the expert's action in BC iteration `iteration`."""
        zero_at = self.expert_fraction_zero_at * bc_iterations
        return float(self.expert_fraction_start * max(0.0, 1.0 - iteration / zero_at)) if zero_at > 0 else 0.0


@dataclass(frozen=True)
class _RunConfig:
    """Fields shared by both trainings.

    iterations: TOTAL learning iterations. num_envs: envs (default one per core; beyond the core
    count several share a worker process, `CollabVecEnv`). num_steps_per_env: policy steps per env
    and iteration. seed: torch / numpy / python seed (the env's episode draws use env.seed).
    restart_every_iterations: segment length: every env restarts (deterministically) at the
    iterations that are multiples of it (and at the teacher's switch from BC to PPO); checkpoints
    are written only there (see the module docstring). 100 iterations x 48 steps = 4800 policy
    steps per env (~5 episodes of 20 s), so a restart cuts off little of the episodes' later parts,
    and a checkpoint comes at most 100 iterations (~50 s on the 2-core machine) after
    `checkpoint_every_s`. Part of the trained result: a resumed run must keep it.
    checkpoint_every_s: wall time after which the next boundary writes a checkpoint (one is always
    written after the last iteration); it does not change what is trained. keep_checkpoints:
    newest checkpoints kept.
    torch_threads: intra-op threads of the learner (the workers use the other cores).
    """

    iterations: int = 1000
    num_envs: int = field(default_factory=default_num_envs)
    num_steps_per_env: int = 24
    seed: int = 0
    restart_every_iterations: int = 100
    checkpoint_every_s: float = 300.0
    keep_checkpoints: int = 3
    torch_threads: int = 1
    env: CollabEnvConfig = field(default_factory=CollabEnvConfig)

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f in ("iterations", "num_envs", "num_steps_per_env", "restart_every_iterations", "keep_checkpoints",
                  "torch_threads"):
            _check_positive(name, f, getattr(self, f), integer=True)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"{name}.seed must be an integer >= 0, got {self.seed!r}")
        if not (np.isfinite(self.checkpoint_every_s) and self.checkpoint_every_s >= 0):
            raise ValueError(f"{name}.checkpoint_every_s must be finite and >= 0, got {self.checkpoint_every_s}")


@dataclass(frozen=True)
class TeacherTrainConfig(_RunConfig):
    """Residual teacher: actor on the `teacher` group, critic on `critic` (`env.role` gives COLA-F / COLA-L).

    Defaults = the recipe of the shipped teachers (docs/learning.md): 500 BC iterations and no PPO
    (iterations = bc_iterations): `iterations` beyond `bc_iterations` fine-tune with PPO at a fixed
    3e-5 learning rate and 3 epochs, which on 2 envs made the cloned follower fall within 300
    iterations (measured, docs/learning.md); (256, 128, 64) networks, action std 0.1, 48 steps per
    env. The release's PPO values (`PPOConfig()`, from zero, 24 steps per env) did not learn either.
    bc_iterations: the first iterations (of `iterations`) clone the privileged expert (`BCConfig`);
    0: PPO from the near-zero initial action (or from `init_from`).
    init_from: a teacher run's training checkpoint (`checkpoints/model_<it>.pt`) to start from: its
    actor and critic (observation normalisers included) and its aggregated DAgger dataset (the
    expert labels of `BCConfig.ppo_regularisation`), with a fresh optimiser, at iteration 0 of this
    run (e.g. PPO fine-tuning of a finished clone with bc_iterations = 0). Its networks, role and
    observation sizes must be this config's. "": start from scratch.
    critic_warmup_iterations: the first PPO iterations (after bc_iterations) fit only the critic
    (value regression on the rollouts' GAE returns, PPO's epochs x mini-batches; the actor is
    untouched), so that PPO's first policy gradients use a critic of the policy it starts from.
    joint_action_std: if set, the actor's action std of the 29 joint-target dims at the start
    (after `init_from`; the command dims keep `actor.init_std` or the loaded std): a small value
    makes PPO explore in the command channel only (joint noise of std 0.1 x 0.05 rad makes the
    clone fall in training much more often, docs/learning.md). None: every dim as loaded / init_std.
    """

    iterations: int = 500
    num_steps_per_env: int = 48
    actor: NetworkConfig = field(default_factory=lambda: NetworkConfig(hidden_dims=(256, 128, 64), init_std=0.1))
    critic: NetworkConfig = field(default_factory=lambda: NetworkConfig(hidden_dims=(256, 128, 64)))
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(learning_rate=3e-5, schedule="fixed", num_learning_epochs=3))
    bc_iterations: int = 500
    bc: BCConfig = field(default_factory=BCConfig)
    init_from: str = ""
    critic_warmup_iterations: int = 0
    joint_action_std: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("bc_iterations", "critic_warmup_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"TeacherTrainConfig.{name} must be an integer >= 0, got {value!r}")
        if self.joint_action_std is not None and not (np.isfinite(self.joint_action_std) and self.joint_action_std > 0):
            raise ValueError(f"TeacherTrainConfig.joint_action_std must be finite and > 0, got {self.joint_action_std!r}")

    def critic_only(self, iteration: int) -> bool:
        """True for the critic warm-up iterations (the first `critic_warmup_iterations` after BC)."""
        return self.bc_iterations <= iteration < self.bc_iterations + self.critic_warmup_iterations


@dataclass(frozen=True)
class StudentTrainConfig(_RunConfig):
    """Distilled student on the `student` group; teacher: a teacher policy file (its role = env.role).

    student.init_std: the noise of the student's actions during the rollouts. Defaults = the recipe
    of the shipped students (docs/learning.md). The update is DAgger's: every visited (student
    observation, teacher action) joins the aggregated dataset and `dataset.updates_per_iteration`
    Adam steps (`distillation.learning_rate`, `max_grad_norm`, `loss_type`) fit mini-batches of all
    of it (rsl_rl's `Distillation.update` sees only the newest 96 samples with 2 envs); rsl_rl's
    Distillation supplies the models, the acting, the teacher labels and the rollout storage.
    """

    iterations: int = 1500
    num_steps_per_env: int = 48
    teacher: str = ""
    student: NetworkConfig = field(default_factory=lambda: NetworkConfig(hidden_dims=(256, 128, 64), init_std=0.05))
    distillation: DistillationConfig = field(default_factory=DistillationConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.teacher:
            raise ValueError("StudentTrainConfig.teacher must name a teacher policy file")


TrainConfig = TeacherTrainConfig | StudentTrainConfig


def _kind(cfg: TrainConfig) -> str:
    return "teacher" if isinstance(cfg, TeacherTrainConfig) else "student"


# -- config <-> dict ---------------------------------------------------------------------------------
def config_to_dict(cfg) -> dict:
    """A dataclass config as JSON-compatible nested dicts (tuples become lists)."""
    return json.loads(json.dumps(asdict(cfg)))


def config_from_dict(cls, data: dict, name: str | None = None):
    """Inverse of `config_to_dict` for the dataclass `cls` (nested dataclasses and tuples restored).

    `name` is the field path given in errors (default `cls.__name__`); ValueError naming it if `data`
    (or a nested config's value) is not a dict."""
    name = cls.__name__ if name is None else name
    if not isinstance(data, dict):
        raise ValueError(f"{name} must be a dict of {cls.__name__} fields, got {type(data).__name__} {data!r:.60}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value, hint = data[f.name], hints[f.name]
        if dataclasses.is_dataclass(hint):
            value = config_from_dict(hint, value, f"{name}.{f.name}")
        elif typing.get_origin(hint) is tuple and value is not None:
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        kwargs[f.name] = value
    return cls(**kwargs)


# -- rsl_rl dicts ------------------------------------------------------------------------------------
def ppo_runner_cfg(cfg: TeacherTrainConfig) -> dict:
    """The rsl_rl `OnPolicyRunner` train_cfg of a teacher config."""
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.iterations + 1,  # unused: this module checkpoints
        "obs_groups": {"actor": ["teacher"], "critic": ["critic"]},
        "algorithm": {"class_name": "PPO", **asdict(cfg.ppo), "rnd_cfg": None, "symmetry_cfg": None},
        "actor": cfg.actor.rsl_rl(stochastic=True),
        "critic": cfg.critic.rsl_rl(stochastic=False),
        "check_for_nan": True,
        "logger": "tensorboard",
    }


def distillation_runner_cfg(cfg: StudentTrainConfig, teacher: PolicyMeta) -> dict:
    """The rsl_rl `DistillationRunner` train_cfg of a student config and its teacher's policy file header."""
    teacher_net = NetworkConfig(hidden_dims=tuple(teacher.hidden_dims), activation=teacher.activation,
                                obs_normalization=teacher.obs_normalization)
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.iterations + 1,
        "obs_groups": {"student": ["student"], "teacher": ["teacher"]},
        "algorithm": {"class_name": "Distillation", **asdict(cfg.distillation)},
        "student": cfg.student.rsl_rl(stochastic=True),
        "teacher": teacher_net.rsl_rl(stochastic=True),  # its std is loaded (unused: the teacher labels with its mean)
        "check_for_nan": True,
        "logger": "tensorboard",
    }


# -- checkpoints -------------------------------------------------------------------------------------
def _checkpoints(run_dir: str | Path) -> list[tuple[int, Path]]:
    """(iteration, path) of every `checkpoints/model_<iteration>.pt` of a run folder, oldest first."""
    folder = Path(run_dir) / "checkpoints"
    if not folder.is_dir():
        return []
    return sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := CHECKPOINT_RE.match(p.name)))


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest `checkpoints/model_<iteration>.pt` of a run folder (by name, intact or not), or None."""
    found = _checkpoints(run_dir)
    return found[-1][1] if found else None


def resume_checkpoint(run_dir: str | Path, *, warn: bool = True) -> tuple[Path, dict]:
    """(path, checkpoint) of the newest INTACT training checkpoint of a run folder.

    A newer file that cannot be loaded (truncated, corrupt, not a checkpoint) is skipped, with a
    one-line warning on stderr per skipped file if `warn`. CheckpointError if there is no checkpoint
    or none is intact (naming the folder and the files), UnsafeCheckpointError (no fallback) if the
    newest loadable candidate asks for a Python object: a tampered folder is not resumed.
    """
    folder = Path(run_dir) / "checkpoints"
    found = _checkpoints(run_dir)
    if not found:
        raise CheckpointError(f"--resume: no checkpoint in {folder}")
    skipped = []
    for _, path in reversed(found):
        try:
            ckpt = load_training_checkpoint(path)
        except UnsafeCheckpointError:
            raise
        except CheckpointError as exc:
            skipped.append(str(exc))
            continue
        if warn:
            for reason in skipped:
                print(f"hybrid-cola: warning: {' '.join(reason.split())}; resuming from the newest intact one, {path}",
                      file=sys.stderr, flush=True)
        return path, ckpt
    raise CheckpointError(f"--resume: no intact checkpoint in {folder}: {'; '.join(' '.join(r.split()) for r in skipped)}")


# the checkpoint's entries and their types (anything else is not a checkpoint of this module)
_CHECKPOINT_FIELDS = {"format": str, "kind": str, "iteration": int, "runner": dict, "rng": dict, "config": dict,
                      "logger": dict}


def load_training_checkpoint(path: str | Path) -> dict:
    """A training checkpoint written by `train`, loaded with weights_only (tensors and plain data: the
    file runs no code); CheckpointError naming the file if it is missing, unreadable or not one
    (UnsafeCheckpointError if it asks for a Python object)."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"training checkpoint {path} not found")
    try:
        ckpt = load_plain_file(path, "training checkpoint")
    except UnsafeCheckpointError as exc:
        if "numpy" not in str(exc):
            raise
        raise UnsafeCheckpointError(f"{exc}; training checkpoints of format 'hybrid-cola-train-v1' hold numpy "
                                    f"arrays and are not loaded (start a new run)") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != TRAIN_FORMAT:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"training checkpoint {path}: not a {TRAIN_FORMAT!r} file (format {found!r})")
    bad = [k for k, t in _CHECKPOINT_FIELDS.items() if not isinstance(ckpt.get(k), t)]
    counters = ckpt.get("env_counters")
    if not (isinstance(counters, torch.Tensor) and counters.ndim == 2 and counters.shape[1] == 3):
        bad.append("env_counters")
    if ckpt.get("kind") not in KINDS:
        bad.append("kind")
    if bad:
        raise CheckpointError(f"training checkpoint {path}: missing or bad {', '.join(dict.fromkeys(bad))}")
    return ckpt


def policy_meta_of(ckpt: dict) -> tuple[PolicyMeta, dict]:
    """(header, actor state dict) of the policy a training checkpoint trains."""
    kind = ckpt["kind"]
    cls = TeacherTrainConfig if kind == "teacher" else StudentTrainConfig
    cfg = config_from_dict(cls, ckpt["config"])
    net = cfg.actor if kind == "teacher" else cfg.student
    state = ckpt["runner"]["actor_state_dict" if kind == "teacher" else "student_state_dict"]
    history = cfg.env.teacher_history if kind == "teacher" else cfg.env.student_history
    meta = PolicyMeta(obs_group=kind, obs_dim=int(state["mlp.0.weight"].shape[1]), action_dim=ACTION_DIM,
                      hidden_dims=tuple(net.hidden_dims), activation=net.activation,
                      obs_normalization=net.obs_normalization, role=cfg.env.role, history=history,
                      policy_dt_s=cfg.env.policy_dt_s, action=cfg.env.action)
    return meta, state


# -- the run -----------------------------------------------------------------------------------------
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
def _log_file(path: Path):
    """`_LogFile(path)`, closed at the end; a close error is raised only when nothing else failed."""
    log = _LogFile(path)
    try:
        yield log
    except BaseException:
        log.close(quiet=True)
        raise
    log.close()


@contextlib.contextmanager
def _naming_run_files(run_dir: Path):
    """An OSError of a failed write without a file name (rsl_rl's logger: git/, events.out.tfevents.*)
    is re-raised with `filename` naming the run folder."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None or exc.errno not in _WRITE_ERRNOS:
            raise
        raise OSError(exc.errno, exc.strerror, f"rsl_rl's log files in {run_dir}") from None


@dataclass
class TrainSummary:
    """What a `train` call did. losses: iteration -> rsl_rl loss dict of that iteration."""

    run_dir: Path
    start_iteration: int
    end_iteration: int
    checkpoints: list[Path]
    losses: dict[int, dict[str, float]]
    policy_path: Path


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _check_resumable(saved: dict, cfg: TrainConfig, path: Path) -> None:
    """ValueError naming the config fields (dotted) in which `cfg` differs from the run's `saved` one."""
    old, now = _flatten(saved), _flatten(config_to_dict(cfg))
    diff = sorted(k for k in set(old) | set(now) if k not in RESUMABLE_OVERRIDES and old.get(k) != now.get(k))
    if diff:
        raise ValueError(f"cannot resume from {path}: the config differs in {', '.join(diff)} "
                         f"(only {', '.join(RESUMABLE_OVERRIDES)} may change)")


def _scale_output_layer(model, scale: float) -> None:
    import torch

    last = [m for m in model.mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.mul_(scale)
        last.bias.mul_(scale)


def _rng_state() -> dict:
    """torch / numpy / python global RNG states as tensors and plain data (`_set_rng_state` restores them)."""
    import torch

    name, keys, pos, has_gauss, cached_gaussian = np.random.get_state(legacy=True)
    version, internal, gauss_next = random.getstate()
    return {"torch": torch.get_rng_state(),
            "numpy": {"bit_generator": str(name), "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
                      "pos": int(pos), "has_gauss": int(has_gauss), "cached_gaussian": float(cached_gaussian)},
            "python": {"version": int(version), "internal": torch.tensor(internal, dtype=torch.int64),
                       "gauss_next": None if gauss_next is None else float(gauss_next)}}


def _set_rng_state(state: dict) -> None:
    import torch

    torch.set_rng_state(state["torch"])
    n, p = state["numpy"], state["python"]
    np.random.set_state((n["bit_generator"], n["keys"].numpy().astype(np.uint32), int(n["pos"]), int(n["has_gauss"]),
                         float(n["cached_gaussian"])))
    random.setstate((int(p["version"]), tuple(int(x) for x in p["internal"].tolist()), p["gauss_next"]))


def check_teacher(cfg: StudentTrainConfig) -> PolicyMeta:
    """The teacher policy file's header; CheckpointError unless it is a teacher of the student's role."""
    meta = load_policy_file(cfg.teacher).meta
    if meta.obs_group != "teacher" or meta.role != cfg.env.role:
        raise CheckpointError(f"teacher {cfg.teacher}: holds a {meta.role} {meta.obs_group}, "
                              f"the student needs a {cfg.env.role} teacher")
    return meta


class _Run:
    """One training run (see `train`): the runner, its env and the checkpoint bookkeeping."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, env, log_file):
        import torch
        from rsl_rl.runners import DistillationRunner, OnPolicyRunner

        self.cfg, self.run_dir, self.env, self.kind = cfg, run_dir, env, _kind(cfg)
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
                _scale_output_layer(self.alg.actor, self.cfg.actor.output_init_scale)
            if self.cfg.joint_action_std is not None:
                with torch.no_grad():
                    self.alg.actor.distribution.std_param[:NUM_JOINTS] = self.cfg.joint_action_std
        else:
            payload = load_plain_file(Path(self.cfg.teacher), "teacher")  # checked by check_teacher
            self.alg.load({"actor_state_dict": payload["state_dict"]}, {"teacher": True}, strict=True)
            # the student starts as the WBC alone too (a random student's actions make the first rollouts falls)
            _scale_output_layer(self.alg.student, self.cfg.student.output_init_scale)

    def _load_init_from(self, path: Path, ckpt: dict) -> None:
        """Actor, critic (with normalisers) and DAgger dataset of a teacher training checkpoint (`init_from`)."""
        try:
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
            self.runner.logger.tot_timesteps = int(ckpt["logger"]["tot_timesteps"])
            self.runner.logger.tot_time = float(ckpt["logger"]["tot_time"])
            _set_rng_state(ckpt["rng"])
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
                "rng": _rng_state(), "env_counters": torch.from_numpy(np.asarray(self.env.counters(), dtype=np.int64)),
                "config": config_to_dict(self.cfg),
                "logger": {"tot_timesteps": int(self.runner.logger.tot_timesteps),
                           "tot_time": float(self.runner.logger.tot_time)}}
        if self.kind == "teacher":
            ckpt["ppo_learning_rate"] = float(self.alg.learning_rate)
        if self.dataset is not None:
            ckpt["dataset"] = self.dataset.state_dict()
        path = self.ckpt_dir / f"model_{iteration:06d}.pt"
        atomic_torch_save(ckpt, path)
        meta, state = policy_meta_of(ckpt)
        save_policy_file(self.run_dir / "policy.pt", meta, state)
        if bc_copy:
            save_policy_file(self.run_dir / "policy_bc.pt", meta, state)
        for _, old in _checkpoints(self.run_dir)[:-self.cfg.keep_checkpoints]:
            old.unlink()
        return path

    def restart_envs(self, epoch: int):
        """Deterministic reset of every env (reset epoch = `epoch`) and of the logger's running sums."""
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
        t0 = time.time()
        with torch.inference_mode():
            for _ in range(self.cfg.num_steps_per_env):
                actions = alg.act(obs)
                if beta > 0.0:
                    use_expert = (torch.rand(env.num_envs) < beta).unsqueeze(1)
                    actions = torch.where(use_expert, obs["expert"].to(actions.dtype), actions)
                obs, rewards, dones, extras = env.step(actions)
                check_nan(obs, rewards, dones)
                alg.process_env_step(obs, rewards, dones, extras)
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
            expert_obs = alg.storage.observations.flatten(0, 1).clone() if self._regularised else None
            losses = alg.update()
            if expert_obs is not None:
                self.dataset.add(expert_obs["teacher"], expert_obs["expert"])
                losses["expert_regularisation"] = self._fit_dataset(alg.actor, self.cfg.bc.dataset,
                                                                    scale=self.cfg.bc.ppo_regularisation)
        learn_s = time.time() - t1
        self.runner.current_learning_iteration = it
        with contextlib.redirect_stdout(log_file):
            logger.log(it=it, start_it=start_it, total_it=self.cfg.iterations, collect_time=collect_s,
                       learn_time=learn_s, loss_dict=losses, learning_rate=alg.learning_rate,
                       action_std=alg.get_policy().output_std, rnd_weight=None)
        return obs, losses


    @property
    def _regularised(self) -> bool:
        return self.kind == "teacher" and self.dataset is not None and self.cfg.bc.ppo_regularisation > 0

    def _fit_dataset(self, model, dataset_cfg: DatasetConfig, loss_fn=None, extra_loss=None, scale: float = 1.0) -> float:
        """`updates_per_iteration` Adam steps of scale x loss_fn(model(obs), label) (default MSE) on
        dataset mini-batches; the mean (unscaled) BC loss. extra_loss: a callable whose loss is added
        to each step (the teacher's value regression).
        """
        import torch
        from tensordict import TensorDict

        alg, total = self.alg, 0.0
        for _ in range(dataset_cfg.updates_per_iteration):
            obs_b, label_b = self.dataset.sample(dataset_cfg.batch_size)
            batch = TensorDict({self.dataset_group: obs_b}, batch_size=[obs_b.shape[0]])
            out = model(batch)
            bc_loss = loss_fn(out, label_b) if loss_fn is not None else torch.mean((out - label_b) ** 2)
            loss = scale * bc_loss + (extra_loss() if extra_loss is not None else 0.0)
            alg.optimizer.zero_grad()
            loss.backward()
            max_norm = getattr(alg, "max_grad_norm", None)
            if max_norm:
                torch.nn.utils.clip_grad_norm_([p for g in alg.optimizer.param_groups for p in g["params"]], max_norm)
            alg.optimizer.step()
            total += bc_loss.item()
        return total / dataset_cfg.updates_per_iteration

    def _bc_update(self) -> dict[str, float]:
        """The teacher's BC step (`BCConfig`): aggregate the rollout, fit; the critic regresses the rollout's returns."""
        import torch

        alg, bc = self.alg, self.cfg.bc
        st = alg.storage
        obs = st.observations.flatten(0, 1)
        returns = st.returns.flatten(0, 1)
        self.dataset.add(obs["teacher"], obs["expert"])
        values = []

        def value_loss():
            v = torch.mean((alg.critic(obs) - returns) ** 2)
            values.append(v.item())
            return bc.value_loss_coef * v

        bc_loss = self._fit_dataset(alg.actor, bc.dataset, extra_loss=value_loss)
        alg.actor.update_normalization(obs)
        alg.critic.update_normalization(obs)
        st.clear()
        return {"behaviour_cloning": bc_loss, "value": float(np.mean(values)), "dataset": float(len(self.dataset))}

    def _critic_update(self) -> dict[str, float]:
        """A critic warm-up step: PPO's epochs x mini-batches of value regression on the rollout's
        returns (the critic's observation normaliser updated first, as in PPO); the actor is untouched."""
        import torch

        alg, ppo = self.alg, self.cfg.ppo
        st = alg.storage
        obs = st.observations.flatten(0, 1)
        returns = st.returns.flatten(0, 1)
        alg.critic.update_normalization(obs)
        params = list(alg.critic.parameters())
        n, total, steps = returns.shape[0], 0.0, 0
        for _ in range(ppo.num_learning_epochs):
            for batch in torch.randperm(n).chunk(ppo.num_mini_batches):
                loss = torch.mean((alg.critic(obs[batch]) - returns[batch]) ** 2)
                alg.optimizer.zero_grad()
                (ppo.value_loss_coef * loss).backward()
                torch.nn.utils.clip_grad_norm_(params, ppo.max_grad_norm)
                alg.optimizer.step()
                total, steps = total + loss.item(), steps + 1
        st.clear()
        return {"value": total / steps}

    def _student_update(self) -> dict[str, float]:
        """The student's DAgger step: aggregate (student observation, teacher action) of the rollout, fit."""
        alg = self.alg
        st = alg.storage
        obs = st.observations.flatten(0, 1)
        self.dataset.add(obs["student"], st.privileged_actions.flatten(0, 1))
        loss = self._fit_dataset(alg.student, self.cfg.dataset, loss_fn=alg.loss_fn)
        alg.student.update_normalization(obs)
        st.clear()
        return {"behavior": loss, "dataset": float(len(self.dataset))}


def _progress_bar(total: int, initial: int, enabled: bool, kind: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, desc=f"train {kind}", unit="it", dynamic_ncols=True)


def _init_from_checkpoint(cfg: TeacherTrainConfig) -> tuple[Path, dict]:
    """(path, checkpoint) of `cfg.init_from`: a teacher training checkpoint whose networks, role and
    observation sizes are this config's; CheckpointError naming the file otherwise."""
    path = Path(cfg.init_from)
    ckpt = load_training_checkpoint(path)
    if ckpt["kind"] != "teacher":
        raise CheckpointError(f"init_from {path}: a {ckpt['kind']} checkpoint, not a teacher's")
    try:
        saved = config_from_dict(TeacherTrainConfig, ckpt["config"])
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(f"init_from {path}: bad config: {exc}") from None
    mismatch = [name for name, a, b in (("actor", saved.actor.hidden_dims, cfg.actor.hidden_dims),
                                          ("critic", saved.critic.hidden_dims, cfg.critic.hidden_dims),
                                          ("env.role", saved.env.role, cfg.env.role),
                                          ("env.teacher_history", saved.env.teacher_history, cfg.env.teacher_history),
                                          ("env.action", saved.env.action, cfg.env.action)) if a != b]
    if mismatch:
        raise CheckpointError(f"init_from {path}: its config differs in {', '.join(mismatch)}")
    return path, ckpt


def train(cfg: TrainConfig, run_dir: str | Path, *, resume: bool = False, env=None, progress: bool = True,
          store_code_state: bool = True) -> TrainSummary:
    """Train a teacher (`TeacherTrainConfig`) or a student (`StudentTrainConfig`) up to `cfg.iterations`.

    run_dir: the run folder (see the module docstring). resume: continue from the newest intact
    checkpoint of run_dir (`resume_checkpoint`); ValueError (nothing in run_dir written) if there is
    none, if the config differs beyond RESUMABLE_OVERRIDES or if `cfg.iterations` is below the
    checkpoint's iteration; equal to it: nothing to do (no iteration, nothing written, no env built).
    env: an existing `CollabVecEnv` with `cfg.env` and `cfg.num_envs` (not closed here; default: one
    is built and closed). store_code_state: let rsl_rl's logger write the git state to run_dir/git.
    Every file given (checkpoint, init_from, teacher) is checked before any env is built.
    """
    from hybrid_cola.learning.vec_env import CollabVecEnv

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = init_ckpt = None
    if resume:
        path, ckpt = resume_checkpoint(run_dir)
        if ckpt["kind"] != _kind(cfg):
            raise ValueError(f"cannot resume from {path}: it is a {ckpt['kind']} run")
        _check_resumable(ckpt["config"], cfg, path)
        done = int(ckpt["iteration"])
        if cfg.iterations < done:
            raise ValueError(f"--iterations {cfg.iterations} is below the iteration {done} of {path}: "
                             f"iterations is the run's TOTAL (give at least {done})")
        if cfg.iterations == done:
            return TrainSummary(run_dir, done, done, [], {}, run_dir / "policy.pt")
    elif isinstance(cfg, TeacherTrainConfig) and cfg.init_from:
        init_ckpt = _init_from_checkpoint(cfg)
    if isinstance(cfg, StudentTrainConfig):
        check_teacher(cfg)
    if env is not None and (env.num_envs != cfg.num_envs or env.env_cfg != cfg.env):
        raise ValueError("train: the given env does not match cfg.env / cfg.num_envs")
    own_env = env is None
    if own_env:
        env = CollabVecEnv(cfg.env, cfg.num_envs)
    checkpoints, losses, run = [], {}, None
    with _log_file(run_dir / "train_log.txt") as log_file, _naming_run_files(run_dir):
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
                 "resumed_from_iteration": start_it if resume else None}, indent=2, default=str))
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
