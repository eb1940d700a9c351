"""Hand-load splits on hand-made wrenches (hand_load.py)."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.controllers.wbc.hand_load import mean_split, net_wrench_split, split_hand_load

POS = {"left": np.array([0.3, 0.2, 0.9]), "right": np.array([0.3, -0.2, 0.9])}


def net_wrench_about(point, wrench, pos):
    f = sum(w[:3] for w in wrench.values())
    m = sum(w[3:] + np.cross(pos[s] - point, w[:3]) for s, w in wrench.items())
    return np.concatenate([f, m])


def test_a_squeeze_is_dropped_by_both_splits():
    squeeze = {"left": np.array([0.0, -30.0, 0.0, 0, 0, 0]), "right": np.array([0.0, 30.0, 0.0, 0, 0, 0])}
    for split in (mean_split(squeeze), net_wrench_split(squeeze, POS)):
        np.testing.assert_allclose(split["left"], 0.0, atol=1e-12)
        np.testing.assert_allclose(split["right"], 0.0, atol=1e-12)


def test_a_yaw_couple_is_kept_by_net_wrench_only():
    # +10 N forward on the right hand, -10 N on the left: a yaw couple of 2 x 0.2 x 10 = 4 N m (z up)
    couple = {"left": np.array([-10.0, 0, 0, 0, 0, 0]), "right": np.array([10.0, 0, 0, 0, 0, 0])}
    mid = 0.5 * (POS["left"] + POS["right"])
    np.testing.assert_allclose(net_wrench_about(mid, couple, POS), [0, 0, 0, 0, 0, 4.0], atol=1e-12)
    split = net_wrench_split(couple, POS)
    np.testing.assert_allclose(split["left"], [0, 0, 0, 0, 0, 2.0], atol=1e-12)
    np.testing.assert_allclose(net_wrench_about(mid, split, POS), [0, 0, 0, 0, 0, 4.0], atol=1e-12)
    np.testing.assert_allclose(net_wrench_about(mid, mean_split(couple), POS), 0.0, atol=1e-12)


def test_a_weight_is_kept_by_both_splits():
    load = {"left": np.array([0, 0, -25.0, 0, 0, 0]), "right": np.array([0, 0, -15.0, 0, 0, 0])}
    mid = 0.5 * (POS["left"] + POS["right"])
    expected = net_wrench_about(mid, load, POS)  # -40 N and the roll moment of the uneven share
    np.testing.assert_allclose(net_wrench_about(mid, net_wrench_split(load, POS), POS), expected, atol=1e-12)
    np.testing.assert_allclose(mean_split(load)["left"], [0, 0, -20.0, 0, 0, 0])
    with pytest.raises(ValueError, match="hand_load_split"):
        split_hand_load(load, POS, "median")
