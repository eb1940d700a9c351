"""The checks a training run makes before it builds an env: that a resumed run's config is the
checkpoint's (`check_resumable`), that a student's teacher file fits it (`check_teacher`) and that
an `init_from` checkpoint or policy file fits the teacher config (`init_from_checkpoint`)."""

from __future__ import annotations

from pathlib import Path

from hybrid_cola.learning.checkpoints import load_checkpoint_payload, training_checkpoint_from
from hybrid_cola.learning.policy import POLICY_FORMAT, CheckpointError, PolicyMeta, load_policy_file, policy_network_from
from hybrid_cola.learning.train_config import (
    RESUMABLE_OVERRIDES,
    StudentTrainConfig,
    TeacherTrainConfig,
    TrainConfig,
    config_from_dict,
    config_to_dict,
)

__all__ = ["check_resumable", "check_teacher", "init_from_checkpoint"]


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_resumable(saved: dict, cfg: TrainConfig, path: Path) -> None:
    """ValueError naming the config fields (dotted) in which `cfg` differs from the run's `saved` one
    (a field the saved config lacks counts as its default, as `config_from_dict` reads it)."""
    try:
        saved = config_to_dict(config_from_dict(type(cfg), saved))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"cannot resume from {path}: bad config: {exc}") from None
    old, now = _flatten(saved), _flatten(config_to_dict(cfg))
    diff = sorted(k for k in set(old) | set(now) if k not in RESUMABLE_OVERRIDES and old.get(k) != now.get(k))
    if diff:
        raise ValueError(f"cannot resume from {path}: the config differs in {', '.join(diff)} "
                         f"(only {', '.join(RESUMABLE_OVERRIDES)} may change)")


def check_teacher(cfg: StudentTrainConfig) -> PolicyMeta:
    """The teacher policy file's header; CheckpointError unless it is an MLP teacher of the student's role."""
    meta = load_policy_file(cfg.teacher).meta
    if meta.obs_group != "teacher" or meta.role != cfg.env.role or meta.kind != "mlp":
        raise CheckpointError(f"teacher {cfg.teacher}: holds a {meta.role} {meta.obs_group} ({meta.kind}), "
                              f"the student needs a {cfg.env.role} teacher (mlp)")
    return meta


def init_from_checkpoint(cfg: TeacherTrainConfig) -> tuple[Path, dict]:
    """(path, checkpoint) of `cfg.init_from`: a teacher training checkpoint, or a teacher policy file
    (then the checkpoint is {"policy_state_dict": its actor state}), whose networks, role and
    observation sizes are this config's; CheckpointError naming the file otherwise."""
    path = Path(cfg.init_from)
    if not path.is_file():
        raise CheckpointError(f"init_from {path} not found")
    payload = load_checkpoint_payload(path, "init_from")  # read once, whichever kind of file it is
    if isinstance(payload, dict) and payload.get("format") == POLICY_FORMAT:
        meta = policy_network_from(payload, path).meta
        mismatch = [name for name, a, b in (("obs_group", meta.obs_group, cfg.actor_group),
                                              ("actor", tuple(meta.hidden_dims), cfg.actor.hidden_dims),
                                              ("env.role", meta.role, cfg.env.role),
                                              ("env.teacher_history", meta.history, cfg.env.teacher_history),
                                              ("env.action", meta.action, cfg.env.action)) if a != b]
        if mismatch:
            raise CheckpointError(f"init_from {path}: the policy file differs from the run in {', '.join(mismatch)}")
        return path, {"policy_state_dict": payload["state_dict"]}
    ckpt = training_checkpoint_from(payload, path)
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
