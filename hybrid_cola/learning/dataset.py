"""The aggregated DAgger dataset of the behaviour-cloning updates (teacher start and student).

rsl_rl's on-policy updates see only the newest rollout: with 2 envs x 48 steps that is 96
strongly correlated samples from 2 episodes, and a network fitted to it forgets the rest (measured:
a teacher cloned that way reached a BC loss of 1e-3 on its rollouts but gave 2x the expert's
partner force). DAgger aggregates: every visited state and its label is kept (up to `capacity`,
then the oldest are overwritten) and each update draws mini-batches from all of it.

Observations are stored as float16 (halves the memory and the checkpoints; the networks normalise
them anyway), labels as float32. The ring buffer and its counters go into the training checkpoint,
so a resumed run continues exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from hybrid_cola.validation import is_int

__all__ = ["DatasetConfig", "AggregateDataset"]


@dataclass(frozen=True)
class DatasetConfig:
    """capacity: samples kept (the oldest are overwritten); batch_size: samples per Adam step;
    updates_per_iteration: Adam steps per learning iteration."""

    capacity: int = 40000
    batch_size: int = 256
    updates_per_iteration: int = 8

    def __post_init__(self) -> None:
        for name in ("capacity", "batch_size", "updates_per_iteration"):
            value = getattr(self, name)
            if not is_int(value) or value < 1:
                raise ValueError(f"DatasetConfig.{name} must be an integer >= 1, got {value!r}")


class AggregateDataset:
    """Ring buffer of (observation (obs_dim,), label (label_dim,)) pairs."""

    def __init__(self, capacity: int, obs_dim: int, label_dim: int):
        self.capacity, self.obs_dim, self.label_dim = int(capacity), int(obs_dim), int(label_dim)
        self.obs = torch.zeros(self.capacity, self.obs_dim, dtype=torch.float16)
        self.labels = torch.zeros(self.capacity, self.label_dim, dtype=torch.float32)
        self.added = 0  # samples ever added

    def __len__(self) -> int:
        return min(self.added, self.capacity)

    def add(self, obs: torch.Tensor, labels: torch.Tensor) -> None:
        """Append a batch: obs (B, obs_dim), labels (B, label_dim); ValueError on bad shapes or NaN."""
        obs, labels = obs.detach().reshape(-1, self.obs_dim), labels.detach().reshape(-1, self.label_dim)
        if obs.shape[0] != labels.shape[0]:
            raise ValueError(f"AggregateDataset.add: {obs.shape[0]} observations but {labels.shape[0]} labels")
        if not (torch.isfinite(obs).all() and torch.isfinite(labels).all()):
            raise ValueError("AggregateDataset.add: NaN or inf in the batch")
        idx = (self.added + torch.arange(obs.shape[0])) % self.capacity
        self.obs[idx] = obs.to(torch.float16)
        self.labels[idx] = labels.to(torch.float32)
        self.added += obs.shape[0]

    def sample(self, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(obs float32 (b, obs_dim), labels (b, label_dim)), b = min(batch_size, len), uniform with replacement
        (torch's global RNG, which the training checkpoint saves)."""
        n = len(self)
        if n == 0:
            raise ValueError("AggregateDataset.sample: the dataset is empty")
        idx = torch.randint(0, n, (min(batch_size, n),))
        return self.obs[idx].to(torch.float32), self.labels[idx]

    def state_dict(self) -> dict:
        """Tensors and ints only (a training checkpoint is loaded with weights_only): capacity, obs_dim,
        label_dim, added (int), obs (n, obs_dim) float16, labels (n, label_dim) float32, n = len(self)."""
        n = len(self)
        return {"capacity": int(self.capacity), "obs_dim": int(self.obs_dim), "label_dim": int(self.label_dim),
                "added": int(self.added), "obs": self.obs[:n].clone(), "labels": self.labels[:n].clone()}

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`; ValueError if it has another capacity or shape, or bad entries."""
        try:
            sizes = (int(state["capacity"]), int(state["obs_dim"]), int(state["label_dim"]))
            obs, labels, added = state["obs"], state["labels"], int(state["added"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"AggregateDataset: bad checkpoint dataset ({type(exc).__name__}: {exc})") from None
        if sizes != (self.capacity, self.obs_dim, self.label_dim):
            raise ValueError("AggregateDataset: the checkpoint's dataset has another capacity or shape")
        n = min(added, self.capacity)
        if not (isinstance(obs, torch.Tensor) and isinstance(labels, torch.Tensor)
                and obs.shape == (n, self.obs_dim) and labels.shape == (n, self.label_dim)):
            raise ValueError(f"AggregateDataset: the checkpoint's dataset does not hold {n} samples of its sizes")
        self.obs.zero_()
        self.labels.zero_()
        self.obs[:n] = obs
        self.labels[:n] = labels
        self.added = added
