"""Shared test fakes (no simulation) and the `slow` marker's meaning.

`slow`: the notebook, training, learning-env, ONNX and import-alone tests (tens of seconds); CI runs
them all, `pytest -m "not slow"` leaves them out.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class FakeResult:
    """The fields of `hybrid_cola.sim.episode.EpisodeResult` that the bench and CLI read."""

    config: object
    fell: bool
    failure_reason: str | None
    sim_time_s: float
    wall_time_s: float
    metrics: dict
    log: dict = field(default_factory=dict)


def legacy_student_payload() -> dict:
    """The shipped student's file as the older format writes it: the MLP's sizes in a top-level
    `hidden_dims` field instead of `network` (files that format wrote still load)."""
    import torch

    from hybrid_cola.learning import policy as policy_mod

    payload = torch.load(policy_mod.CHECKPOINT_DIR / "student.pt", weights_only=True)
    network = payload.pop("network", None)
    if network is not None:
        assert network["kind"] == "mlp"
        payload["hidden_dims"] = list(network["hidden_dims"])
    return payload
