"""The two experiments whole (slow; run by ``.ci/run``): the paper's arena run
(Sec. VII, Figs. 6-8) and the office, each on the RGB-D odometry with pan-scanning and
the haptic operator, seed and everything else as in the scenario file, in both sensing
profiles. The bounds are the README's results with a margin for a change of a few
percent, not the measured values themselves; with realistic sensing (colour noise,
latency and frame drops, model mismatch) the issue's bounds (collisions 0, min true
distance >= 0.35 m, velocity estimate RMSE <= 0.05 m/s) and, for the rest, the measured
values with a margin."""

import math

import pytest

from uavdiagram.config import PROFILES, load_scenario
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR

pytestmark = pytest.mark.slow

#: metric: (lowest, highest) allowed with ideal sensing; None leaves that side open
BOUNDS = {
    "collisions": (0, 0),
    "nan_events": (0, 0),
    "min_true_obstacle_distance_m": (0.40, None),  # d_safe 0.45 m (the paper's Fig. 8)
    "velocity_estimate_rmse_mps": (None, 0.03),
    "velocity_estimate_rmse_airborne_mps": (None, 0.04),
    "velocity_tracking_rmse_mps": (None, 0.07),
    "velocity_tracking_rmse_airborne_mps": (None, 0.09),
    "attitude_estimate_rmse_deg": (None, 1.0),
    "distance_underestimate_fraction": (0.70, None),
    "distance_overestimate_max_m": (None, 0.05),
    "pan_convergence_s": (None, 25.0),
    "pan_frequency_error_rel": (None, 0.02),
    "operator_view_residual_yaw_deg": (None, 1.5),
    "operator_view_residual_p95_deg": (None, 3.0),
    "operator_view_residual_coverage": (0.45, None),
    "haptic_force_max_N": (1.0, 6.0),
}


#: the same with realistic sensing (README: both profiles side by side)
REALISTIC_BOUNDS = {**BOUNDS,
                    "min_true_obstacle_distance_m": (0.35, None),
                    "velocity_estimate_rmse_mps": (None, 0.05),
                    "velocity_estimate_rmse_airborne_mps": (None, 0.05),
                    "distance_underestimate_fraction": (0.65, None),
                    "distance_overestimate_max_m": (None, 0.15),  # 1.5 deg of calibration at 2-4 m
                    "pan_convergence_s": (None, 30.0),
                    "operator_view_residual_yaw_deg": (None, 2.5),
                    "operator_view_residual_p95_deg": (None, 5.0)}


@pytest.fixture(scope="module", params=[("arena", "realistic"), ("office", "realistic"),
                                        ("arena", "ideal_sensing"), ("office", "ideal_sensing")])
def paper_run(request):
    scenario, profile = request.param
    config = load_scenario(SCENARIOS_DIR / f"{scenario}.yaml",
                           (*PROFILES[profile], "output.recording=false", "output.plots=false",
                            "output.operator_video=false"))
    return f"{scenario} ({profile})", profile, simulate(config)


def test_the_whole_flight_stays_within_the_results_bounds(paper_run):
    name, profile, run = paper_run
    m = run.metrics
    bounds = REALISTIC_BOUNDS if profile == "realistic" else BOUNDS
    outside = {key: m.get(key) for key, (low, high) in bounds.items()
               if not (isinstance(m.get(key), (int, float)) and math.isfinite(m[key])
                       and (low is None or m[key] >= low) and (high is None or m[key] <= high))}
    assert not outside, f"{name}: outside the bounds: {outside}"
    assert m["final_mode"] == "LANDED", "flew the whole programme and landed"
