"""The README's results table is written from metrics (no run here: synthetic metrics)."""

import math

from analysis.results_table import ROWS, results_table, seed_table


def _metrics(**changes) -> dict:
    m = {"seed": 1, "collisions": 0, "min_true_obstacle_distance_m": 0.4559,
         "distance_underestimate_fraction": 0.931, "distance_overestimate_max_m": 0.015,
         "distance_underestimate_fraction_map_only": 0.654, "min_estimated_obstacle_distance_m": 0.441,
         "velocity_estimate_rmse_mps": 0.0143, "velocity_estimate_rmse_airborne_mps": 0.0188,
         "velocity_tracking_rmse_mps": 0.045, "velocity_tracking_rmse_airborne_mps": 0.067,
         "attitude_estimate_rmse_deg": 0.59, "odometry_failures": 0, "nan_events": 0,
         "pan_convergence_s": 13.8, "pan_frequency_error_rel": 0.0103,
         "operator_view_residual_yaw_deg": 0.99, "operator_view_residual_p95_deg": 1.85,
         "operator_view_residual_coverage": 0.57, "map_azimuth_coverage_deg": 136.2,
         "haptic_force_max_N": 3.61, "haptic_force_max_time_s": 46.03, "final_mode": "LANDED",
         "unknown_motion_limited_s": 6.0, "wall_time_s": 120.4, "realtime_factor": 0.48}
    m.update(changes)
    return m


def test_the_table_has_one_row_per_metric_and_a_column_per_run():
    table = results_table({"arena": _metrics(), "office": _metrics(seed=3, min_true_obstacle_distance_m=0.5236),
                           "arena, ideal_sensing": _metrics(min_true_obstacle_distance_m=0.4401)}, jobs=2)
    lines = table.splitlines()
    assert lines[0].startswith("Runs: arena seed 1, office seed 3, arena, ideal_sensing seed 1;")
    assert "2 run(s) at a time" in lines[0]
    assert lines[2] == "| metric | arena | office | arena, ideal_sensing | the paper |"
    assert lines[3] == "|---|---|---|---|---|"
    rows = [line for line in lines if line.startswith("| `")]
    assert len(rows) == len(ROWS)
    assert "| `min_true_obstacle_distance_m` (d_safe 0.45) | 0.456 | 0.524 | 0.440 |" in table
    assert "| 13.8 s, 1.03 % |" in table and "3.6 N at 46.0 s" in table


def test_an_undefined_metric_is_a_dash_and_seeds_give_a_range():
    table = results_table({"arena": _metrics(pan_convergence_s=math.nan), "office": _metrics()})
    assert "| —, 1.03 % |" in table
    seeds = seed_table([_metrics(), _metrics(seed=2, min_true_obstacle_distance_m=0.432),
                        _metrics(seed=3, operator_view_residual_yaw_deg=None)])
    assert seeds.splitlines()[0] == "Arena over seeds 1, 2, 3:"
    assert "| `min_true_obstacle_distance_m` | 0.432 | 0.456 |" in seeds
    assert "| `operator_view_residual_yaw_deg` | 0.99 | 0.99 |" in seeds
