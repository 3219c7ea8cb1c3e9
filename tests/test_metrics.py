"""The distance, pan and tracking metrics (``uavdiagram/metrics.py``) on small synthetic
logs with hand-computed answers."""

import numpy as np
import pytest

from systems.flight_supervisor import FlightMode
from uavdiagram.config import load_scenario
from uavdiagram.metrics import _obstacle_metrics, _pan_metrics, _tracking_metrics
from uavdiagram.signals import Signal


def _signal(t, data):
    return Signal(t, np.atleast_2d(np.asarray(data, dtype=float).T).T, [], "")


def test_distance_metrics_are_strict_by_hand():
    """Five flying samples, true distance 1.0: estimates 0.95, 1.00, 1.01, 1.05 and 0.90;
    the map alone 0.97, NaN (empty), 1.2, 0.99, 0.80."""
    t = np.arange(6) * 0.1
    flying = np.array([False, True, True, True, True, True])
    est = [0.5, 0.95, 1.00, 1.01, 1.05, 0.90]  # the first sample is not flying
    map_distance = [0.5, 0.97, np.nan, 1.2, 0.99, 0.80]
    signals = {"estimated_distance": _signal(t, est), "map_coverage": _signal(t, [90.0] * 6),
               "map_closest": _signal(t, np.column_stack([np.zeros((6, 3)), map_distance]))}
    m = _obstacle_metrics(signals, t, np.ones(6), flying)
    assert m["distance_underestimate_fraction"] == pytest.approx(3 / 5)  # 0.95, 1.00, 0.90
    assert m["distance_overestimate_max_m"] == pytest.approx(0.05)
    assert m["distance_underestimate_fraction_map_only"] == pytest.approx(3 / 5)  # 0.97, 0.99, 0.80
    assert m["min_estimated_obstacle_distance_m"] == pytest.approx(0.90)
    signals["estimated_distance"] = _signal(t, [0.5] * 6)
    assert _obstacle_metrics(signals, t, np.ones(6), flying)["distance_overestimate_max_m"] == 0.0


def test_pan_convergence_is_when_the_estimate_enters_the_band_and_stays():
    """Flying from 5 s; omega_hat within 2 % of omega = 1 from 10 s, out (1.05) over
    15-16 s, back within the band (1.01) from 16 s: converged at 16 s, 11 s after the
    pan starts (the first entry, 10 s, does not count). The frequency error is the mean
    over the samples one period after it: 0.01."""
    t = np.round(np.arange(0.0, 40.0, 0.01), 10)
    flying = t >= 5.0
    omega_hat = np.where(t < 10.0, 1.2, 1.01)
    omega_hat[(t >= 15.0) & (t < 16.0)] = 1.05
    zeros = np.zeros(t.size)
    signals = {"pan_omega_hat": _signal(t, omega_hat), "pan_locked": _signal(t, (t >= 8.0) * 1.0),
               "psi_hat_s": _signal(t, zeros), "psi_dot_d": _signal(t, zeros),
               "true_euler": _signal(t, np.column_stack([zeros, zeros, zeros]))}
    config = load_scenario(None, ("reference.generator.omega=1.0",))
    m = _pan_metrics(signals, config, t, flying)
    assert m["pan_convergence_s"] == pytest.approx(11.0)
    assert m["pan_frequency_error_rel"] == pytest.approx(0.01)
    omega_hat[t >= 39.0] = 1.05  # leaves the band before the end: never converged
    signals["pan_omega_hat"] = _signal(t, omega_hat)
    assert _pan_metrics(signals, config, t, flying)["pan_convergence_s"] == float("inf")


def test_airborne_rmse_includes_take_off_and_landing_by_hand():
    """Ten samples: ON_GROUND, TAKEOFF x2, FLYING x5, LANDING, LANDED. The velocity error
    is 0.1 m/s while flying and 0.4 m/s in take-off and landing; the tracking error is
    0 while flying and 0.2 m/s airborne outside it."""
    t = np.arange(10) * 0.1
    modes = [FlightMode.ON_GROUND, FlightMode.TAKEOFF, FlightMode.TAKEOFF] + [FlightMode.FLYING] * 5 \
        + [FlightMode.LANDING, FlightMode.LANDED]
    flying = np.array([m == FlightMode.FLYING for m in modes])
    v_true = np.zeros((10, 3))
    v_hat = v_true.copy()
    v_hat[flying, 0] = 0.1
    v_hat[[1, 2, 8], 0] = 0.4
    v_r = v_true.copy()
    v_r[[1, 2, 8], 2] = 0.2
    euler = np.zeros((10, 3))
    signals = {"mode": _signal(t, [float(m) for m in modes]), "true_v_H": _signal(t, v_true),
               "v_hat": _signal(t, v_hat), "v_r": _signal(t, v_r),
               "phi_theta_hat": _signal(t, np.zeros((10, 2))), "true_euler": _signal(t, euler)}
    m = _tracking_metrics(signals, t, flying)
    assert m["velocity_estimate_rmse_mps"] == pytest.approx(0.1)
    assert m["velocity_tracking_rmse_mps"] == pytest.approx(0.0)
    # airborne: 8 samples (take-off, flying, landing); errors 0.4 x 3 and 0.1 x 5
    assert m["velocity_estimate_rmse_airborne_mps"] == pytest.approx(np.sqrt((3 * 0.16 + 5 * 0.01) / 8))
    assert m["velocity_tracking_rmse_airborne_mps"] == pytest.approx(np.sqrt(3 * 0.04 / 8))
