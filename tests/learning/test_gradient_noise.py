import numpy as np
import pytest

from hybrid_cola.learning.gradient_noise import noise_scale


def test_hand_computed_two_estimates():
    # g1 = (1, 3), g2 = (3, 1): mean (2, 2), S = (1 + 1 + 1 + 1) / 1 = 4, |G|^2 = 8 - 4 / 2 = 6
    r = noise_scale(np.array([[1.0, 3.0], [3.0, 1.0]]), samples_per_estimate=10)
    assert r.trace_cov_estimate == pytest.approx(4.0)
    assert r.true_grad_sq_norm == pytest.approx(6.0)
    assert r.noise_scale_samples == pytest.approx(10 * 4.0 / 6.0)
    assert r.pairwise_cosine == pytest.approx(6.0 / 10.0)  # (1*3 + 3*1) / (sqrt(10) sqrt(10))
    assert r.grad_norm_mean == pytest.approx(np.sqrt(10.0))


def test_recovers_the_noise_scale_of_a_known_distribution():
    # per-sample gradients: G + noise of covariance sigma^2 I in P dims -> B_noise = P sigma^2 / |G|^2
    rng = np.random.default_rng(0)
    p, n, k, sigma = 50, 100, 400, 2.0
    true_g = np.full(p, 0.5)
    estimates = true_g + rng.normal(0.0, sigma / np.sqrt(n), size=(k, p))
    r = noise_scale(estimates, n)
    expected = p * sigma**2 / float(true_g @ true_g)
    assert r.noise_scale_samples == pytest.approx(expected, rel=0.1)


def test_pure_noise_has_no_resolved_signal():
    rng = np.random.default_rng(1)
    r = noise_scale(rng.normal(size=(2000, 3)), 1)
    assert abs(r.true_grad_sq_norm) < 0.05 * r.trace_cov_estimate
    assert abs(r.pairwise_cosine) < 0.02


def test_rejects_a_single_estimate():
    with pytest.raises(ValueError, match="K >= 2"):
        noise_scale(np.ones((1, 3)), 10)
