"""Training checkpoints: `run_dir/checkpoints/model_<iteration>.pt` files, the RNG states they hold,
and the policy file a checkpoint's actor makes (`export_policy_checkpoint`).

A checkpoint holds tensors and plain Python data only, written atomically and loaded with
`torch.load(weights_only=True)` (`learning.policy.load_plain_file`), so that loading one runs no code.
"""

from __future__ import annotations

import random
import re
import sys
from pathlib import Path

import numpy as np

from hybrid_cola.learning.observations import frame_dim
from hybrid_cola.learning.policy import CheckpointError, PolicyMeta, UnsafeCheckpointError, load_plain_file, save_policy_file
from hybrid_cola.learning.residual import ACTION_DIM
from hybrid_cola.learning.train_config import KINDS, StudentTrainConfig, TeacherTrainConfig, config_from_dict

TRAIN_FORMAT = "hybrid-cola-train-v2"  # v2: tensors and plain data only (weights_only loading)
CHECKPOINT_RE = re.compile(r"^model_(\d+)\.pt$")


def checkpoint_files(run_dir: str | Path) -> list[tuple[int, Path]]:
    """(iteration, path) of every `checkpoints/model_<iteration>.pt` of a run folder, oldest first."""
    folder = Path(run_dir) / "checkpoints"
    if not folder.is_dir():
        return []
    return sorted((int(m.group(1)), p) for p in folder.iterdir() if (m := CHECKPOINT_RE.match(p.name)))


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest `checkpoints/model_<iteration>.pt` of a run folder (by name, intact or not), or None."""
    found = checkpoint_files(run_dir)
    return found[-1][1] if found else None


def resume_checkpoint(run_dir: str | Path, *, warn: bool = True) -> tuple[Path, dict]:
    """(path, checkpoint) of the newest INTACT training checkpoint of a run folder.

    A newer file that cannot be loaded (truncated, corrupt, not a checkpoint) is skipped, with a
    one-line warning on stderr per skipped file if `warn`. CheckpointError if there is no checkpoint
    or none is intact (naming the folder and the files), UnsafeCheckpointError (no fallback) if the
    newest loadable candidate asks for a Python object: a tampered folder is not resumed.
    """
    folder = Path(run_dir) / "checkpoints"
    found = checkpoint_files(run_dir)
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
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"training checkpoint {path} not found")
    return training_checkpoint_from(load_checkpoint_payload(path, "training checkpoint"), path)


def load_checkpoint_payload(path: Path, what: str):
    """`load_plain_file(path, what)`, with the hint that a refused numpy-holding file is an old-format
    training checkpoint (UnsafeCheckpointError naming the file)."""
    try:
        return load_plain_file(path, what)
    except UnsafeCheckpointError as exc:
        if "numpy" not in str(exc):
            raise
        raise UnsafeCheckpointError(f"{exc}; training checkpoints of format 'hybrid-cola-train-v1' hold numpy "
                                    f"arrays and are not loaded (start a new run)") from None


def training_checkpoint_from(ckpt, path: Path) -> dict:
    """The loaded contents `ckpt` of the file `path` as a training checkpoint; CheckpointError naming
    the file if they are not one."""
    import torch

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
    group = cfg.actor_group if kind == "teacher" else "student"
    history = cfg.env.teacher_history if group == "teacher" else cfg.env.student_history
    mlp = net.kind == "mlp"
    meta = PolicyMeta(obs_group=group, obs_dim=history * frame_dim(group), action_dim=ACTION_DIM,
                      hidden_dims=tuple(net.hidden_dims) if mlp else (), activation=net.activation,
                      obs_normalization=net.obs_normalization, role=cfg.env.role, history=history,
                      policy_dt_s=cfg.env.policy_dt_s, action=cfg.env.action,
                      transformer=None if mlp else net.transformer)
    return meta, state


def rng_state() -> dict:
    """torch / numpy / python global RNG states as tensors and plain data (`set_rng_state` restores them)."""
    import torch

    name, keys, pos, has_gauss, cached_gaussian = np.random.get_state(legacy=True)
    version, internal, gauss_next = random.getstate()
    return {"torch": torch.get_rng_state(),
            "numpy": {"bit_generator": str(name), "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
                      "pos": int(pos), "has_gauss": int(has_gauss), "cached_gaussian": float(cached_gaussian)},
            "python": {"version": int(version), "internal": torch.tensor(internal, dtype=torch.int64),
                       "gauss_next": None if gauss_next is None else float(gauss_next)}}


def set_rng_state(state: dict) -> None:
    import torch

    torch.set_rng_state(state["torch"])
    n, p = state["numpy"], state["python"]
    np.random.set_state((n["bit_generator"], n["keys"].numpy().astype(np.uint32), int(n["pos"]), int(n["has_gauss"]),
                         float(n["cached_gaussian"])))
    random.setstate((int(p["version"]), tuple(int(x) for x in p["internal"].tolist()), p["gauss_next"]))


def export_policy_checkpoint(run_checkpoint: str | Path, out_path: str | Path) -> Path:
    """Write the policy file of a training checkpoint (`learning.train`): the teacher's or the student's actor."""
    ckpt = load_training_checkpoint(run_checkpoint)
    meta, state = policy_meta_of(ckpt)
    return save_policy_file(out_path, meta, state)
