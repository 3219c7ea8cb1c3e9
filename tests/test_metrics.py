"""The distance, pan and tracking metrics (``uavdiagram/metrics.py``) on small synthetic
logs with hand-computed answers."""

import numpy as np
import pytest

from systems.flight_supervisor import FlightMode
from uavdiagram.config import load_scenario
from uavdiagram.metrics import (_episodes, _haptic_metrics, _obstacle_metrics, _pan_metrics, _tracking_metrics,
                                _view_residual_metrics, flying_mask, true_distance)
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
    signals = {"pan_omega_hat": _signal(t, omega_hat), "pan_locked": _signal(t, (t >= 8.0) * 1.0)}
    config = load_scenario(None, ("reference.generator.omega=1.0",))
    m = _pan_metrics(signals, config, t, flying)
    assert m["pan_convergence_s"] == pytest.approx(11.0)
    assert m["pan_frequency_error_rel"] == pytest.approx(0.01)
    omega_hat[t >= 39.0] = 1.05  # leaves the band before the end: never converged
    signals["pan_omega_hat"] = _signal(t, omega_hat)
    assert _pan_metrics(signals, config, t, flying)["pan_convergence_s"] == float("inf")


def test_view_residual_covers_turns_from_one_period_after_the_first_lock():
    """Flying 5-40 s (3500 samples), locked from 8 s, pan period 6.4 s (640 samples, so
    the centred mean of the pan is exactly 0). The true yaw is the pan 0.5 sin(omega t)
    plus an operator turn (a 0.2 rad/s ramp from 20 s, given as psi_operator); psi_hat_s
    misses the pan by 0.01 rad before 30 s and by 0.03 rad after. Covered: from 8 + 6.4 s
    (t = 14.40, sample 1440) to the last sample whose centred 640 samples (320 before, 319
    after) are flying (3999 - 319 = 3680, t = 36.80): 2241 samples, 1560 at 0.01 and 681
    at 0.03: RMS sqrt((1560e-4 + 681 * 9e-4) / 2241) = 0.01853 rad = 1.0615 deg, p95 0.03
    rad (30 % of the samples), coverage 2241 / 3500. Without psi_operator, the turn's
    ramp corner reads as pan displacement."""
    t = np.round(np.arange(0.0, 40.0, 0.01), 10)
    flying = t >= 5.0
    omega = 2 * np.pi / 6.4
    pan = 0.5 * np.sin(omega * t)
    turn = np.where(t > 20.0, 0.2 * (t - 20.0), 0.0)
    miss = np.where(t < 30.0, 0.01, 0.03)
    zeros = np.zeros(t.size)
    signals = {"pan_locked": _signal(t, (t >= 8.0) * 1.0), "psi_hat_s": _signal(t, pan - miss),
               "true_euler": _signal(t, np.column_stack([zeros, zeros, pan + turn]))}
    config = load_scenario(None, (f"reference.generator.omega={omega!r}",))
    m = _view_residual_metrics(signals, config, t, flying, turn)
    assert m["operator_view_residual_coverage"] == pytest.approx(2241 / 3500)
    assert m["operator_view_residual_yaw_deg"] == pytest.approx(np.degrees(np.sqrt((1560e-4 + 681 * 9e-4) / 2241)),
                                                                rel=1e-6)
    assert m["operator_view_residual_p95_deg"] == pytest.approx(np.degrees(0.03), rel=1e-6)
    ignoring_turns = _view_residual_metrics(signals, config, t, flying, zeros)
    assert ignoring_turns["operator_view_residual_p95_deg"] > 5.0
    signals["pan_locked"] = _signal(t, zeros)  # never locked: nothing compensated, nothing covered
    assert _view_residual_metrics(signals, config, t, flying, turn) == {"operator_view_residual_coverage": 0.0}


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


G, T, F, L, H = (FlightMode.ON_GROUND, FlightMode.TAKEOFF, FlightMode.FLYING, FlightMode.LANDING,
                 FlightMode.HOLD)


def test_flying_mask_and_contact_episodes_by_hand():
    """Modes at 0.5 s steps: ON_GROUND, TAKEOFF, FLYING x4, HOLD, FLYING, LANDING. FLYING
    from 1.0 s; settled from 2.0 s (samples 4, 5 and the second FLYING at 3.5 s); with no
    settling all five. Contacts 0 1 1 0 1 0 0 1 1: three episodes, and a leading one counts."""
    t = np.arange(9) * 0.5
    signals = {"mode": _signal(t, [G, T, F, F, F, F, H, F, L])}
    assert flying_mask(signals, t).tolist() == [False] * 4 + [True, True, False, True, False]
    assert flying_mask(signals, t, 0.0).tolist() == [False, False, True, True, True, True, False, True, False]
    assert _episodes([0, 1, 1, 0, 1, 0, 0, 1, 1]) == 3
    assert _episodes([1, 0, 1]) == 2 and _episodes([]) == 0


def test_true_distance_counts_the_floor_only_at_height_by_hand():
    """Obstacle 1.2 m throughout, floor 0.05 m on the ground, 0.9 m at height (FLYING,
    HOLD), 0.3 m while landing: 1.2 on the ground and while landing (the floor is not an
    obstacle then), 0.9 at height."""
    t = np.arange(5) * 0.1
    signals = {"mode": _signal(t, [G, F, H, L, G]),
               "proximity": _signal(t, np.column_stack([[1.2] * 5, [0.05, 0.9, 0.9, 0.3, 0.05],
                                                        np.zeros(5), np.zeros(5)]))}
    np.testing.assert_allclose(true_distance(signals), [1.2, 0.9, 0.9, 1.2, 1.2])


def test_haptic_force_max_is_taken_while_settled_flying_by_hand():
    """|tau| 5 N at 1.0 s (FLYING entered at 1.0 s, not yet settled) is left out; of the
    settled samples the largest is |(0, 3, 4)| = 5 N at 2.5 s, against 2 N elsewhere."""
    t = np.arange(8) * 0.5
    tau = np.zeros((8, 3))
    tau[:, 0] = 2.0
    tau[2] = [5.0, 0.0, 0.0]
    tau[5] = [0.0, 3.0, 4.0]
    signals = {"mode": _signal(t, [G, T, F, F, F, F, F, L]), "tau_applied": _signal(t, tau)}
    m = _haptic_metrics(signals)
    assert m["haptic_force_max_N"] == pytest.approx(5.0) and m["haptic_force_max_time_s"] == pytest.approx(2.5)
    tau[5] = [0.0, 0.0, 1.0]
    signals["tau_applied"] = _signal(t, tau)
    assert _haptic_metrics(signals)["haptic_force_max_N"] == pytest.approx(2.0)

