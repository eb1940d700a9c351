"""The gradient noise scale of a stochastic gradient: how many samples one update needs for its
signal to match its noise.

K independent gradient estimates g_k (each the mean over N samples) of a true gradient G with
per-sample covariance Sigma have mean G and covariance Sigma / N. With gbar their mean and
S = sum_k |g_k - gbar|^2 / (K - 1) (an unbiased estimate of tr(Sigma) / N),

    |G|^2  ~  |gbar|^2 - S / K                  (unbiased)
    B_noise = N S / |G|^2  =  tr(Sigma) / |G|^2   (McCandlish et al. 2018, "An empirical model of
                                                   large-batch training", the "simple" noise scale)

A batch of B samples gives an update whose noise power tr(Sigma) / B equals the signal power
|G|^2 at B = B_noise; at B << B_noise an update is mostly noise. The mean cosine between two
different estimates is about B / (B + B_noise) for B = N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NoiseScale:
    """Noise-scale statistics of K gradient estimates of N samples each.

    grad_norm_mean: mean |g_k|. trace_cov_estimate: S (the noise power of one estimate).
    true_grad_sq_norm: the unbiased |G|^2 (may come out <= 0 when the signal is below what K
    estimates resolve). noise_scale_samples: B_noise (inf if true_grad_sq_norm <= 0).
    pairwise_cosine: the mean cosine over all pairs k != l.
    """

    estimates: int
    samples_per_estimate: int
    grad_norm_mean: float
    trace_cov_estimate: float
    true_grad_sq_norm: float
    noise_scale_samples: float
    pairwise_cosine: float


def noise_scale(grads: np.ndarray, samples_per_estimate: int) -> NoiseScale:
    """`NoiseScale` of grads (K, P), K >= 2 gradient estimates each averaged over
    `samples_per_estimate` samples."""
    g = np.asarray(grads, dtype=np.float64)
    if g.ndim != 2 or g.shape[0] < 2:
        raise ValueError(f"noise_scale: grads must be (K >= 2, P), got shape {g.shape}")
    if samples_per_estimate < 1:
        raise ValueError(f"noise_scale: samples_per_estimate must be >= 1, got {samples_per_estimate}")
    k = g.shape[0]
    mean = g.mean(axis=0)
    spread = float(np.sum((g - mean) ** 2) / (k - 1))
    signal = float(mean @ mean) - spread / k
    norms = np.linalg.norm(g, axis=1)
    unit = g / np.where(norms > 0, norms, 1.0)[:, None]
    cos = unit @ unit.T
    pair_cos = float((cos.sum() - np.trace(cos)) / (k * (k - 1)))
    b_noise = samples_per_estimate * spread / signal if signal > 0 else float("inf")
    return NoiseScale(k, int(samples_per_estimate), float(norms.mean()), spread, signal, float(b_noise), pair_cos)
