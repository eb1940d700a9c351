"""The aggregated DAgger dataset: ring order, sampling, checkpoint round trip."""

from __future__ import annotations

import pytest
import torch

from hybrid_cola.learning.dataset import AggregateDataset, DatasetConfig


def test_ring_buffer_keeps_the_newest_samples():
    d = AggregateDataset(capacity=4, obs_dim=2, label_dim=1)
    d.add(torch.tensor([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]), torch.tensor([[0.0], [1.0], [2.0]]))
    assert len(d) == 3 and d.added == 3
    d.add(torch.tensor([[3.0, 3.0], [4.0, 4.0]]), torch.tensor([[3.0], [4.0]]))  # 4 overwrites the oldest (0)
    assert len(d) == 4 and d.added == 5
    assert sorted(d.labels[:, 0].tolist()) == [1.0, 2.0, 3.0, 4.0]
    torch.testing.assert_close(d.obs[0], torch.tensor([4.0, 4.0], dtype=torch.float16))
    with pytest.raises(ValueError, match="NaN"):
        d.add(torch.tensor([[float("nan"), 0.0]]), torch.tensor([[0.0]]))
    with pytest.raises(ValueError, match="labels"):
        d.add(torch.zeros(2, 2), torch.zeros(3, 1))


def test_sampling_draws_pairs_and_only_filled_rows():
    d = AggregateDataset(capacity=100, obs_dim=3, label_dim=2)
    obs = torch.arange(30.0).reshape(10, 3)
    d.add(obs, obs[:, :2] * 10)
    torch.manual_seed(0)
    o, lab = d.sample(64)
    assert o.dtype == torch.float32 and o.shape == (10, 3)  # at most the filled rows
    torch.testing.assert_close(lab, o[:, :2] * 10)  # each label stays with its observation
    assert float(o.max()) <= 29.0  # the 90 empty rows are never drawn
    with pytest.raises(ValueError, match="empty"):
        AggregateDataset(4, 1, 1).sample(2)


def test_state_dict_round_trip_continues_identically():
    d = AggregateDataset(capacity=5, obs_dim=2, label_dim=1)
    d.add(torch.randn(7, 2), torch.randn(7, 1))
    e = AggregateDataset(capacity=5, obs_dim=2, label_dim=1)
    e.load_state_dict(d.state_dict())
    assert e.added == 7 and torch.equal(e.obs, d.obs) and torch.equal(e.labels, d.labels)
    batch = (torch.randn(2, 2), torch.randn(2, 1))
    d.add(*batch)
    e.add(*batch)
    assert torch.equal(e.obs, d.obs)  # the write position was restored too
    with pytest.raises(ValueError, match="capacity"):
        AggregateDataset(6, 2, 1).load_state_dict(d.state_dict())
    with pytest.raises(ValueError, match="batch_size"):
        DatasetConfig(batch_size=0)
