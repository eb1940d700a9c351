"""The typed configs of a training run (teacher: BC + PPO, student: DAgger), their JSON form and
the rsl_rl runner dicts built from them (`learning.train` runs them)."""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import asdict, dataclass, field

import numpy as np

from hybrid_cola.learning.dataset import DatasetConfig
from hybrid_cola.learning.env import CollabEnvConfig, default_num_envs
from hybrid_cola.learning.networks import NETWORK_KINDS, TRANSFORMER_CLASS, TransformerSizes
from hybrid_cola.learning.policy import PolicyMeta
from hybrid_cola.learning.replan_masked_actor import CLASS_PATH as REPLAN_MASKED_ACTOR_CLASS
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive, is_int

KINDS = ("teacher", "student")
ACTOR_GROUPS = ("teacher", "student")  # what a PPO-trained actor observes (`TeacherTrainConfig.actor_group`)
# config fields a resumed run may change (the others must match the run's)
RESUMABLE_OVERRIDES = ("iterations", "checkpoint_every_s", "keep_checkpoints")


def _check_positive(owner: str, name: str, value, integer: bool = False) -> None:
    ok = is_int(value) if integer else np.isfinite(value)
    if not ok or value <= 0:
        raise ValueError(f"{owner}.{name} must be {'an integer' if integer else 'finite and'} > 0, got {value!r}")


@dataclass(frozen=True)
class NetworkConfig:
    """An rsl_rl model: kind "mlp" (rsl_rl's `MLPModel` of `hidden_dims`) or "transformer" (the history
    transformer of `networks`, of `transformer`'s sizes; hidden_dims unused).

    activation: the MLP's, or the transformer's feed-forward layers'. init_std: initial action-noise
    std (stochastic actors only). output_init_scale: the last layer's weights and bias are multiplied
    by this at initialisation (PPO actor), so that the initial actions are ~0: the policy starts as
    the WBC alone.
    """

    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    obs_normalization: bool = True
    init_std: float = 0.3
    output_init_scale: float = 0.01
    kind: str = "mlp"
    transformer: TransformerSizes = field(default_factory=TransformerSizes)

    def __post_init__(self) -> None:
        if not self.hidden_dims or not all(isinstance(h, int) and h > 0 for h in self.hidden_dims):
            raise ValueError(f"NetworkConfig.hidden_dims must be positive integers, got {self.hidden_dims}")
        _check_positive("NetworkConfig", "init_std", self.init_std)
        if not is_finite_nonnegative(self.output_init_scale):
            raise ValueError(f"NetworkConfig.output_init_scale must be finite and >= 0, got {self.output_init_scale}")
        if self.kind not in NETWORK_KINDS:
            raise ValueError(f"NetworkConfig.kind must be one of {', '.join(NETWORK_KINDS)}, got {self.kind!r}")

    def rsl_rl(self, stochastic: bool, num_frames: int | None = None) -> dict:
        """The rsl_rl model dict (class MLPModel, or `networks.TransformerModel` over `num_frames`
        history frames; Gaussian output with a learned scalar std if stochastic)."""
        if self.kind == "mlp":
            d = {"class_name": "MLPModel", "hidden_dims": list(self.hidden_dims)}
        elif num_frames is None:
            raise ValueError("NetworkConfig.rsl_rl: a transformer needs the number of history frames")
        else:
            d = {"class_name": TRANSFORMER_CLASS, "num_frames": int(num_frames), **self.transformer.to_dict()}
        d.update(activation=self.activation, obs_normalization=self.obs_normalization)
        if stochastic:
            d["distribution_cfg"] = {"class_name": "GaussianDistribution", "init_std": self.init_std, "std_type": "scalar"}
        return d


@dataclass(frozen=True)
class PPOConfig:
    """rsl_rl PPO (docs/method.md, training: the release's values)."""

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
    """rsl_rl Distillation (docs/method.md, training)."""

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
    ppo_regularisation_decay_iterations: 0 keeps that weight constant; N > 0 decays it linearly
    from ppo_regularisation at the first PPO update to 0 after N PPO updates
    (`regularisation_weight`), so that PPO starts near the expert and is free of it later.
    """

    learning_rate: float = 1e-3
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    expert_fraction_start: float = 1.0
    expert_fraction_zero_at: float = 0.5
    value_loss_coef: float = 1.0
    ppo_regularisation: float = 0.0
    ppo_regularisation_decay_iterations: int = 0

    def __post_init__(self) -> None:
        _check_positive("BCConfig", "learning_rate", self.learning_rate)
        n = self.ppo_regularisation_decay_iterations
        if not is_int(n) or n < 0:
            raise ValueError(f"BCConfig.ppo_regularisation_decay_iterations must be an integer >= 0, got {n!r}")
        if not is_finite_nonnegative(self.ppo_regularisation):
            raise ValueError(f"BCConfig.ppo_regularisation must be finite and >= 0, got {self.ppo_regularisation}")
        if not 0.0 <= self.expert_fraction_start <= 1.0:
            raise ValueError(f"BCConfig.expert_fraction_start must be in [0, 1], got {self.expert_fraction_start}")
        if not 0.0 < self.expert_fraction_zero_at <= 1.0:
            raise ValueError(f"BCConfig.expert_fraction_zero_at must be in (0, 1], got {self.expert_fraction_zero_at}")
        if not is_finite_nonnegative(self.value_loss_coef):
            raise ValueError(f"BCConfig.value_loss_coef must be finite and >= 0, got {self.value_loss_coef}")

    def regularisation_weight(self, ppo_update: int) -> float:
        """The expert-regularisation weight of PPO update `ppo_update` (0 = the first one)."""
        n = self.ppo_regularisation_decay_iterations
        if n == 0:
            return float(self.ppo_regularisation)
        return float(self.ppo_regularisation * max(0.0, 1.0 - ppo_update / n))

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
        if not is_finite_nonnegative(self.checkpoint_every_s):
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
    run (e.g. PPO fine-tuning of a finished clone with bc_iterations = 0); or a teacher policy file
    (e.g. the shipped `teacher.pt`): its actor alone (normaliser and action std included), the
    critic and the dataset start empty (a critic warm-up fits the critic first). Its networks,
    role and observation sizes must be this config's. "": start from scratch.
    critic_warmup_iterations: the first PPO iterations (after bc_iterations) fit only the critic
    (value regression on the rollouts' GAE returns, PPO's epochs x mini-batches; the actor is
    untouched), so that PPO's first policy gradients use a critic of the policy it starts from.
    actor_group: the observation group of the actor: "teacher" (privileged, the residual teacher) or
    "student" (proprioceptive: the Vanilla MLP baseline, PPO alone, so bc_iterations 0 and no
    init_from); the critic reads the privileged `critic` group either way.
    joint_action_std: if set, the actor's action std of the 29 joint-target dims at the start
    (after `init_from`; the command dims keep `actor.init_std` or the loaded std): a small value
    makes PPO explore in the command channel only (joint noise of std 0.1 x 0.05 rad makes the
    clone fall in training much more often, docs/learning.md). None: every dim as loaded / init_std.
    replan_masked_exploration: the actor's vx / vy / wz correction counts in PPO's likelihood only
    at the steps in which the walk reference planned footsteps (`replan_masked_actor`; its noise at
    the other steps moves nothing), which takes its score-function noise out of the gradient.
    freeze_actor_normaliser: the actor's observation normaliser keeps the statistics loaded with
    `init_from` (rsl_rl's PPO otherwise updates them with every rollout: from the shipped clone, 4
    updates of 32 768 samples moved them enough to change its command output by ~9 % RMS with
    no gradient step, docs/learning.md). Needs init_from.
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
    actor_group: str = "teacher"
    replan_masked_exploration: bool = False
    freeze_actor_normaliser: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.actor_group not in ACTOR_GROUPS:
            raise ValueError(f"TeacherTrainConfig.actor_group must be one of {ACTOR_GROUPS}, got {self.actor_group!r}")
        if self.actor_group == "student" and (self.bc_iterations or self.init_from):
            raise ValueError("TeacherTrainConfig.actor_group 'student' (--actor-group student) is PPO alone: it needs "
                             "bc_iterations 0 (--bc-iterations 0) and no init_from (the expert is cloned on the teacher group)")
        for name in ("bc_iterations", "critic_warmup_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"TeacherTrainConfig.{name} must be an integer >= 0, got {value!r}")
        if self.joint_action_std is not None and not is_finite_positive(self.joint_action_std):
            raise ValueError(f"TeacherTrainConfig.joint_action_std must be finite and > 0, got {self.joint_action_std!r}")
        for name in ("replan_masked_exploration", "freeze_actor_normaliser"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"TeacherTrainConfig.{name} must be a bool, got {getattr(self, name)!r}")
        if self.freeze_actor_normaliser and not self.init_from:
            raise ValueError("TeacherTrainConfig.freeze_actor_normaliser (--freeze-actor-normaliser) keeps the "
                             "statistics of init_from (--init-from): give one")
        for name in ("actor", "critic"):
            if getattr(self, name).kind != "mlp":
                raise ValueError(f"TeacherTrainConfig.{name}.kind must be 'mlp' (the transformer is a student "
                                 f"network), got {getattr(self, name).kind!r}")

    def ppo_update_index(self, iteration: int) -> int:
        """The index of iteration `iteration` among the PPO updates (0 = the first after BC and the critic warm-up)."""
        return iteration - self.bc_iterations - self.critic_warmup_iterations

    def critic_only(self, iteration: int) -> bool:
        """True for the critic warm-up iterations (the first `critic_warmup_iterations` after BC)."""
        return self.bc_iterations <= iteration < self.bc_iterations + self.critic_warmup_iterations


STUDENT_NETWORK = NetworkConfig(hidden_dims=(256, 128, 64), init_std=0.05)  # the shipped students'


@dataclass(frozen=True)
class StudentTrainConfig(_RunConfig):
    """Distilled student on the `student` group; teacher: a teacher policy file (its role = env.role).

    student.init_std: the noise of the student's actions during the rollouts. Defaults = the recipe
    of the shipped students (docs/learning.md). The update is DAgger's: every visited (student
    observation, teacher action) joins the aggregated dataset and `dataset.updates_per_iteration`
    Adam steps (`distillation.learning_rate`, `max_grad_norm`, `loss_type`) fit mini-batches of all
    of it (rsl_rl's `Distillation.update` sees only the newest 96 samples with 2 envs); rsl_rl's
    Distillation supplies the models, the acting, the teacher labels and the rollout storage.
    student.kind: "mlp" or "transformer" (over the `env.student_history` frames of the observation).
    """

    iterations: int = 1500
    num_steps_per_env: int = 48
    teacher: str = ""
    student: NetworkConfig = field(default_factory=lambda: STUDENT_NETWORK)
    distillation: DistillationConfig = field(default_factory=DistillationConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.teacher:
            raise ValueError("StudentTrainConfig.teacher must name a teacher policy file")


TrainConfig = TeacherTrainConfig | StudentTrainConfig


def kind_of(cfg: TrainConfig) -> str:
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
    actor = cfg.actor.rsl_rl(stochastic=True)
    if cfg.replan_masked_exploration:  # the same network and parameters, the masked likelihood
        actor["class_name"] = REPLAN_MASKED_ACTOR_CLASS
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.iterations + 1,  # unused: this module checkpoints
        "obs_groups": {"actor": [cfg.actor_group], "critic": ["critic"]},
        "algorithm": {"class_name": "PPO", **asdict(cfg.ppo), "rnd_cfg": None, "symmetry_cfg": None},
        "actor": actor,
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
        "student": cfg.student.rsl_rl(stochastic=True, num_frames=cfg.env.student_history),
        "teacher": teacher_net.rsl_rl(stochastic=True),  # its std is loaded (unused: the teacher labels with its mean)
        "check_for_nan": True,
        "logger": "tensorboard",
    }
