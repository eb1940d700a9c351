"""Benchmark metrics on synthetic trajectories with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.bench.metrics import mean_ci95
from hybrid_cola.sim.scoring import (
    METRIC_NAMES,
    height_err_m,
    lin_vel_err_mps,
    partner_force_N,
    summarise_episode,
    yaw_rate_err_radps,
)

T = 100


def test_lin_vel_constant_offset():
    ref = np.column_stack([np.linspace(0, 0.5, T), np.zeros(T)])
    robot = ref + np.array([0.06, -0.08])  # |offset| = 0.1
    assert lin_vel_err_mps(robot, ref) == pytest.approx(0.1)


def test_lin_vel_start_index_and_mask():
    ref = np.zeros((4, 2))
    robot = np.array([[1.0, 0.0], [0.0, 2.0], [3.0, 4.0], [0.0, 0.0]])  # errors 1, 2, 5, 0
    assert lin_vel_err_mps(robot, ref) == pytest.approx(2.0)
    assert lin_vel_err_mps(robot, ref, start_index=1) == pytest.approx(7.0 / 3.0)
    mask = np.array([True, False, True, True])
    assert lin_vel_err_mps(robot, ref, mask=mask) == pytest.approx(2.0)
    assert lin_vel_err_mps(robot, ref, start_index=1, mask=mask) == pytest.approx(2.5)


def test_yaw_rate_mean_abs():
    assert yaw_rate_err_radps(np.array([0.1, -0.2, 0.3, 0.0]), np.zeros(4)) == pytest.approx(0.15)


def test_height_err_mean_abs():
    assert height_err_m(np.full(3, 0.75), np.array([0.70, 0.80, 0.75])) == pytest.approx(0.1 / 3)


def test_partner_force_3_4_5():
    force = np.tile([3.0, -4.0], (T, 1))
    assert partner_force_N(force) == pytest.approx(5.0)


@pytest.mark.parametrize("call, match", [
    (lambda: lin_vel_err_mps(np.zeros((3, 2)), np.zeros((4, 2))), "different lengths"),
    (lambda: lin_vel_err_mps(np.zeros((3, 3)), np.zeros((3, 3))), r"shape \(T, 2\)"),
    (lambda: yaw_rate_err_radps(np.zeros((3, 1)), np.zeros((3, 1))), r"shape \(T,\)"),
    (lambda: yaw_rate_err_radps(np.zeros(0), np.zeros(0)), "empty"),
    (lambda: height_err_m(np.array([0.7, np.nan]), np.zeros(2)), "NaN"),
    (lambda: partner_force_N(np.zeros((3, 2)), start_index=3), "no samples left"),
    (lambda: partner_force_N(np.zeros((3, 2)), mask=np.array([1, 0, 1])), "mask"),
    (lambda: partner_force_N(np.zeros((3, 2)), start_index=-1), "start_index"),
])
def test_invalid_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_mean_ci95_known_samples():
    mean, half = mean_ci95(np.array([1.0, 2.0, 3.0, 4.0, 5.0]))
    # s = sqrt(2.5), t(0.975, 4) = 2.776445: 2.776445 * sqrt(2.5) / sqrt(5) = 1.963243
    assert mean == pytest.approx(3.0)
    assert half == pytest.approx(1.963243, rel=1e-6)
    mean, half = mean_ci95(np.array([2.0, 4.0]))  # s = sqrt(2), se = 1, t(0.975, 1) = 12.7062
    assert (mean, half) == (pytest.approx(3.0), pytest.approx(12.7062, rel=1e-5))
    mean, half = mean_ci95(np.array([0.4]))
    assert mean == pytest.approx(0.4) and np.isnan(half)
    assert mean_ci95(np.full(6, 1.5)) == (pytest.approx(1.5), pytest.approx(0.0))


def _log(with_object: bool) -> dict[str, np.ndarray]:
    # 2 s at dt 0.02: first second (50 samples) large errors, last second small constant ones.
    n, settle = 100, 50
    log = {
        "vel_robot_xy_world_mps": np.zeros((n, 2)),
        "vel_ref_xy_world_mps": np.zeros((n, 2)),
        "yaw_rate_robot_radps": np.zeros(n),
        "yaw_rate_ref_radps": np.zeros(n),
    }
    log["vel_robot_xy_world_mps"][:settle] = [10.0, 0.0]
    log["vel_robot_xy_world_mps"][settle:] = [0.3, 0.4]
    log["yaw_rate_robot_radps"][:settle] = 10.0
    log["yaw_rate_robot_radps"][settle:] = -0.2
    if with_object:
        log["end_height_partner_m"] = np.full(n, 0.75)
        log["end_height_robot_m"] = np.where(np.arange(n) < settle, 0.0, 0.72)
        log["force_partner_xy_N"] = np.tile([6.0, 8.0], (n, 1))
        log["force_partner_xy_N"][:settle] = 1000.0
    return log


def test_summarise_episode_skips_settling():
    summary = summarise_episode(_log(with_object=True), skip_s=1.0, dt_s=0.02)
    assert tuple(summary) == METRIC_NAMES
    assert summary["lin_vel_err_mps"] == pytest.approx(0.5)
    assert summary["yaw_rate_err_radps"] == pytest.approx(0.2)
    assert summary["height_err_m"] == pytest.approx(0.03)
    assert summary["partner_force_N"] == pytest.approx(10.0)


def test_summarise_episode_without_object():
    summary = summarise_episode(_log(with_object=False), skip_s=1.0, dt_s=0.02)
    assert summary["height_err_m"] is None and summary["partner_force_N"] is None
    assert summary["lin_vel_err_mps"] == pytest.approx(0.5)
    # No skip: (50 * 10 + 50 * 0.5) / 100
    assert summarise_episode(_log(False), skip_s=0.0, dt_s=0.02)["lin_vel_err_mps"] == pytest.approx(5.25)


def test_summarise_episode_bad_logs():
    log = _log(False)
    del log["yaw_rate_ref_radps"]
    with pytest.raises(ValueError, match="yaw_rate_ref_radps"):
        summarise_episode(log, skip_s=1.0, dt_s=0.02)
    partial = _log(True)
    del partial["end_height_robot_m"]
    with pytest.raises(ValueError, match="both or none"):
        summarise_episode(partial, skip_s=1.0, dt_s=0.02)
    with pytest.raises(ValueError, match="dt_s"):
        summarise_episode(_log(False), skip_s=1.0, dt_s=0.0)
