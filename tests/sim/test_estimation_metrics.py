"""The estimate-vs-truth metrics of `sim.estimation_metrics` on hand-made logs with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.sim.estimation_metrics import (
    ESTIMATION_METRIC_NAMES,
    EVENT_WINDOW_S,
    EstimationMonitor,
    event_delays_s,
    transitions,
)

T_S = np.round(np.arange(0.0, 0.8, 0.01), 2)  # (80,) a 100 Hz log


def flags(on_intervals_s: list[tuple[float, float]]) -> np.ndarray:
    """(80,) bool: True on [start, end) of each interval."""
    out = np.zeros(T_S.size, dtype=bool)
    for start, end in on_intervals_s:
        out |= (T_S >= start - 1e-9) & (T_S < end - 1e-9)
    return out


def test_transitions():
    f = np.array([False, False, True, True, False, True, True])
    np.testing.assert_array_equal(transitions(f, rising=True), [2, 5])
    np.testing.assert_array_equal(transitions(f, rising=False), [4])
    # the first sample is a state, not an event
    np.testing.assert_array_equal(transitions(np.array([True, True, False]), rising=True), [])
    np.testing.assert_array_equal(transitions(np.array([True, True, False]), rising=False), [2])
    assert transitions(np.array([True]), rising=True).size == 0


def test_touchdown_and_liftoff_delays():
    # true: in the air until 0.30 s, down until 0.60 s; estimate: down at 0.32 s, up at 0.59 s
    true = flags([(0.30, 0.60)])
    est = flags([(0.32, 0.59)])
    delays, missed = event_delays_s(T_S, true, est, rising=True)
    assert missed == 0
    np.testing.assert_allclose(delays, [0.02], atol=1e-12)
    delays, missed = event_delays_s(T_S, true, est, rising=False)
    assert missed == 0
    np.testing.assert_allclose(delays, [-0.01], atol=1e-12)  # early lift-off: negative


def test_event_beyond_the_window_is_missed():
    true = flags([(0.30, 0.60)])
    late = flags([(0.45, 0.60)])  # 0.15 s late > 0.1 s window
    assert EVENT_WINDOW_S == 0.1
    assert event_delays_s(T_S, true, late, rising=True) == ([], 1)
    delays, missed = event_delays_s(T_S, true, late, rising=True, window_s=0.2)
    assert missed == 0
    np.testing.assert_allclose(delays, [0.15], atol=1e-12)
    # exactly at the window: matched
    delays, missed = event_delays_s(T_S, true, flags([(0.40, 0.60)]), rising=True)
    assert missed == 0
    np.testing.assert_allclose(delays, [0.10], atol=1e-12)
    # no estimated event at all: every true event missed
    assert event_delays_s(T_S, flags([(0.1, 0.2), (0.4, 0.5)]), np.zeros(T_S.size, bool), rising=True) == ([], 2)


def test_nearest_estimated_event_is_matched():
    true = flags([(0.30, 0.60)])
    est = flags([(0.25, 0.27), (0.32, 0.60)])  # touchdowns at 0.25 (0.05 early) and 0.32 (0.02 late)
    delays, missed = event_delays_s(T_S, true, est, rising=True)
    assert missed == 0
    np.testing.assert_allclose(delays, [0.02], atol=1e-12)
    # two true steps, each matched to its own estimate
    true = flags([(0.10, 0.30), (0.50, 0.70)])
    est = flags([(0.12, 0.30), (0.53, 0.70)])
    delays, missed = event_delays_s(T_S, true, est, rising=True)
    assert missed == 0
    np.testing.assert_allclose(delays, [0.02, 0.03], atol=1e-12)


def record(mon: EstimationMonitor, t_s: float, v_err: tuple[float, float, float], z_err: float,
           est: tuple[bool, bool], force_N: tuple[float, float]) -> None:
    v_true = np.array([0.3, -0.1, 0.05])
    mon.record(t_s, v_true + np.array(v_err), v_true, 0.75 + z_err, 0.75, {"left": est[0], "right": est[1]},
               {"left": force_N[0], "right": force_N[1]})


def test_monitor_metrics_hand_computed():
    mon = EstimationMonitor(contact_threshold_N=20.0)
    record(mon, 0.0, (10.0, 0.0, 0.0), 1.0, (False, False), (30.0, 30.0))  # cut by settle_s = 0.1
    record(mon, 0.1, (0.3, 0.4, 0.0), 0.01, (True, True), (30.0, 25.0))
    record(mon, 0.2, (0.0, 0.0, 0.0), -0.02, (True, True), (10.0, 20.0))  # 20 N is not above 20 N
    record(mon, 0.3, (0.0, 0.0, 1.0), 0.02, (False, True), (10.0, 21.0))
    m = mon.metrics(settle_s=0.1)
    assert set(m) == set(ESTIMATION_METRIC_NAMES)
    # |v err|^2: 0.25, 0, 1 -> sqrt(1.25 / 3)
    assert m["est_vel_rms_mps"] == pytest.approx(np.sqrt(1.25 / 3.0), rel=1e-12)
    # z err: 0.01, -0.02, 0.02 -> sqrt(9e-4 / 3)
    assert m["est_height_err_m"] == pytest.approx(np.sqrt(3e-4), rel=1e-12)
    # true contact: left T F F, right T F T; estimate: left T T F, right T T T -> 2 of 6 differ
    assert m["contact_mismatch"] == pytest.approx(1.0 / 3.0, rel=1e-12)
    # left: true lift-off at 0.2, estimated at 0.3 -> 0.1 (at the window); right: true lift-off at 0.2 and
    # touchdown at 0.3, no estimated event -> 2 missed
    assert m["liftoff_delay_s"] == pytest.approx(0.1, abs=1e-12)
    assert m["touchdown_delay_s"] is None
    assert m["contact_events_missed"] == 2.0


def test_monitor_settle_cut_and_empty():
    mon = EstimationMonitor(contact_threshold_N=20.0)
    for k, t in enumerate((0.0, 0.1, 0.2)):
        record(mon, t, (0.1 * k, 0.0, 0.0), 0.0, (True, True), (50.0, 50.0))
    assert mon.metrics(settle_s=0.2)["est_vel_rms_mps"] == pytest.approx(0.2, rel=1e-12)
    # sample at t = settle_s is kept: 0.1 and 0.2 -> sqrt((0.01 + 0.04) / 2)
    assert mon.metrics(settle_s=0.1)["est_vel_rms_mps"] == pytest.approx(np.sqrt(0.025), rel=1e-12)
    m = mon.metrics(settle_s=0.0)
    assert m["contact_mismatch"] == 0.0 and m["contact_events_missed"] == 0.0
    assert m["touchdown_delay_s"] is None and m["liftoff_delay_s"] is None
    assert mon.metrics(settle_s=1.0) == {name: None for name in ESTIMATION_METRIC_NAMES}
    assert EstimationMonitor(20.0).metrics(settle_s=0.0) == {name: None for name in ESTIMATION_METRIC_NAMES}


def test_monitor_mean_delays_over_both_feet():
    mon = EstimationMonitor(contact_threshold_N=20.0)
    true_left, est_left = flags([(0.0, 0.20), (0.40, 0.80)]), flags([(0.0, 0.23), (0.41, 0.80)])
    true_right, est_right = flags([(0.0, 0.50)]), flags([(0.0, 0.52)])
    for i, t in enumerate(T_S):
        record(mon, float(t), (0.0, 0.0, 0.0), 0.0, (bool(est_left[i]), bool(est_right[i])),
               (100.0 if true_left[i] else 0.0, 100.0 if true_right[i] else 0.0))
    m = mon.metrics(settle_s=0.0)
    assert m["liftoff_delay_s"] == pytest.approx((0.03 + 0.02) / 2.0, abs=1e-12)
    assert m["touchdown_delay_s"] == pytest.approx(0.01, abs=1e-12)
    assert m["contact_events_missed"] == 0.0
    assert m["contact_mismatch"] == pytest.approx((3 + 1 + 2) / (2 * T_S.size), rel=1e-12)
    assert m["est_vel_rms_mps"] == 0.0
