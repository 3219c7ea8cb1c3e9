"""The failsafe metrics (``uavdiagram/metrics.py``) on a small synthetic log with
hand-computed answers."""

import numpy as np
import pytest

from systems.flight_supervisor import FlightMode
from uavdiagram.config import load_scenario
from uavdiagram.metrics import _failsafe_metrics
from uavdiagram.signals import Signal

T = np.round(np.arange(0.0, 10.0 + 1e-9, 0.01), 10)


def _between(t0, t1):
    return (T >= t0 - 1e-9) & (T < t1 - 1e-9)


def _signals() -> dict:
    mode = np.full(T.size, float(FlightMode.LANDED))
    for (t0, t1), m in {(0, 1): FlightMode.ON_GROUND, (1, 2): FlightMode.TAKEOFF,
                        (2, 5): FlightMode.FLYING, (5, 6): FlightMode.HOLD, (6, 8): FlightMode.FLYING,
                        (8, 9.5): FlightMode.FAILSAFE_LANDING}.items():
        mode[_between(t0, t1)] = float(m)
    v_true = np.zeros((T.size, 3))
    v_true[:, 0] = 0.3
    v_true[_between(5, 6), 0] = 0.45  # the fastest while untrusted: in HOLD
    v_true[_between(9.6, 10.1), 0] = 2.0  # on the ground (LANDED): not airborne
    error = np.zeros(T.size)
    error[_between(5, 6.4)] = 0.2  # inside the fault window + 0.5 s
    error[_between(7, 7.5)] = 0.1
    v_hat = v_true + error[:, None] * [1.0, 0.0, 0.0]
    sigma = np.full(T.size, 0.015)
    sigma[_between(4.9, 5.0)] = 0.06  # untrusted, still FLYING, at 0.3 m/s
    v_r = np.zeros((T.size, 3))
    v_r[(T > 2 + 1e-9) & (T <= 3 + 1e-9), 2] = -0.1  # climb at 0.1 m/s from 2 to 3 s
    height = 1.0 + 0.1 * (np.clip(T, 2.0, 3.0) - 2.0)
    height[_between(7, 8)] += 0.15  # 0.15 m above the commanded height
    height[_between(8, 9.5)] -= 0.8  # the failsafe landing: not at height, not counted
    signal = lambda data: Signal(T, np.atleast_2d(np.asarray(data).T).T, [], "")  # noqa: E731
    return {"mode": signal(mode), "true_v_H": signal(v_true), "v_hat": signal(v_hat),
            "velocity_sigma": signal(sigma), "v_r": signal(v_r),
            "true_position": signal(np.column_stack([0 * T, 0 * T, height]))}


def test_failsafe_metrics_by_hand():
    config = load_scenario(None, ("faults=[{signal: camera.color_image, start_s: 5.0, end_s: 5.9, "
                                  "value: 128}]",))
    m = _failsafe_metrics(_signals(), config, T)
    assert (m["failsafe_holds"], m["failsafe_landings"]) == (1, 1)
    assert m["max_speed_during_estimate_loss_mps"] == pytest.approx(0.45)
    assert m["max_velocity_error_mps"] == pytest.approx(0.2)
    assert m["max_velocity_error_outside_faults_mps"] == pytest.approx(0.1)
    assert m["max_velocity_error_in_faults_mps"] == pytest.approx(0.2)
    assert m["height_error_max_m"] == pytest.approx(0.15)


def test_without_a_failsafe_threshold_only_the_failsafe_modes_count_as_untrusted():
    signals = _signals()
    for name in ("true_v_H", "v_hat"):  # slow in HOLD: the landing's 0.3 m/s is the fastest
        signals[name].data[_between(5, 6), 0] -= 0.35
    config = load_scenario(None, ("supervisor.max_velocity_sigma_mps=null",))
    m = _failsafe_metrics(signals, config, T)
    assert m["max_speed_during_estimate_loss_mps"] == pytest.approx(0.3)
    assert m["max_velocity_error_outside_faults_mps"] == pytest.approx(0.2)
    assert np.isnan(m["max_velocity_error_in_faults_mps"])  # no faults
