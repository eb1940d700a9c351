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
