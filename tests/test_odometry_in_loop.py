"""The vehicle flying on its RGB-D odometry (paper Sec. IV, Fig. 4): the estimate
tracks the truth, and degraded sensing (no depth, a textureless view) is bridged,
flagged and counted without a NaN or a crash."""

import numpy as np
import pytest

from analysis.estimator_table import ESTIMATORS
from systems.error_state_filter import HEALTH
from uavdiagram.config import PROFILES, load_scenario
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR

# The odometry in isolation, as before pan-scanning and "no data, no go" applied to a
# scripted operator: straight ahead is 45 deg off the camera's axis and was never seen
# in these first seconds, so the limit would hold the commanded flight (it is tested in
# test_free_space.py and analysis/unseen_table.py).
SHORT = ("duration_s=9", "output.recording=false", "supervisor.takeoff_time_s=1.5",
         "velocity_source=!RgbdOdometryParams {}", "reference.generator.pan_scanning=false",
         "obstacles.no_data_go=true",
         "operator.script=[{t: 0, v: [0, 0, 0]}, {t: 5, v: [0.4, 0, 0]}]")


def _fly(*overrides, profile="ideal_sensing"):
    """The short flight; the mechanisms with ideal sensing unless ``profile`` says otherwise."""
    return simulate(load_scenario(SCENARIOS_DIR / "arena_scripted.yaml", PROFILES[profile] + SHORT + overrides))


def _window(signal, t0, t1):
    keep = (signal.t >= t0) & (signal.t <= t1)
    return signal.data[keep]


@pytest.fixture(scope="module", params=list(ESTIMATORS))
def outage(request):
    """The short flight through two outages, on each velocity estimator."""
    return _fly("faults=[{signal: camera.depth_image, start_s: 6.0, end_s: 6.5, value: .nan},"
                " {signal: camera.color_image, start_s: 7.5, end_s: 7.8, value: 128}]",
                *ESTIMATORS[request.param])


def test_odometry_velocity_matches_the_truth_in_flight():
    result = _fly()
    assert result.metrics["velocity_estimate_rmse_mps"] < 0.05
    assert result.metrics["odometry_failures"] <= 3
    assert result.metrics["collisions"] == 0
    v = _window(result.signals["true_v_H"], 7.5, 9.0)
    assert np.all(np.abs(v[:, 0] - 0.4) < 0.08), "the commanded 0.4 m/s is flown on the estimate"


@pytest.mark.parametrize("estimator", list(ESTIMATORS))
def test_either_estimator_behind_the_latency_matches_the_truth_with_realistic_sensing(estimator):
    # colour noise and auto exposure, 45 ms (median) to the result with frames dropped,
    # the calibration 1.5 deg and 5 mm off (the realism section's defaults), 10 s
    result = _fly("duration_s=10", *ESTIMATORS[estimator], profile="realistic")
    assert result.metrics["velocity_estimate_rmse_airborne_mps"] < 0.05
    assert result.signals["odometry_dropped_frames"].data[-1, 0] >= 1
    assert result.metrics["nan_events"] == 0 and result.metrics["collisions"] == 0
    if estimator == "error_state":
        health = dict(zip(HEALTH, result.signals["velocity_filter_health"].data[-1]))
        # ~300 frames less the dropped ones; the results arrive 45 ms (median) after capture
        assert health["accepted"] >= 250 and health["rejected"] + health["skipped"] <= 10
        assert health["imu_held"] == health["restarts"] == 0
        assert 0.03 < health["time_since_accepted"] < 0.15


def test_outages_are_flagged_counted_and_bridged(outage):
    s, m = outage.signals, outage.metrics
    valid = s["odometry_valid"]
    assert np.all(_window(valid, 6.1, 6.45) == 0.0) and np.all(_window(valid, 7.6, 7.75) == 0.0)
    assert np.all(_window(valid, 7.0, 7.4) == 1.0)  # recovered between the two outages
    assert m["odometry_failures"] >= 15 + 9  # 0.5 s and 0.3 s of frames at 30 Hz
    v_hat, v_true = _window(s["v_hat"], 6.0, 9.0), _window(s["true_v_H"], 6.0, 9.0)
    assert np.all(np.isfinite(v_hat))
    assert np.max(np.abs(v_hat - v_true)) < 0.2, "IMU bridging keeps the estimate usable"
    assert np.all(np.isfinite(s["rotor_command"].data))
    z = _window(s["true_position"], 6.0, 9.0)[:, 2]
    assert np.all(np.abs(z - 1.0) < 0.15)
    assert m["collisions"] == 0 and m["nan_events"] == 0
