"""The command line: a short run leaves its outputs behind; the diagram is written;
bad input gives a clear error and a non-zero exit code."""

import json

import numpy as np
import pytest

from uavdiagram.cli import main
from uavdiagram.run import load_log
from uavdiagram.world import SCENARIOS_DIR

METRIC_KEYS = {"sim_time_s", "wall_time_s", "realtime_factor", "velocity_tracking_rmse_mps",
               "velocity_estimate_rmse_mps", "attitude_estimate_rmse_deg", "collisions",
               "min_true_obstacle_distance_m", "nan_events", "odometry_failures",
               "min_estimated_obstacle_distance_m", "distance_underestimate_fraction",
               "map_azimuth_coverage_deg", "pan_convergence_s", "operator_view_residual_coverage",
               "haptic_force_max_N",
               "haptic_force_max_time_s", "flying_time_s", "final_mode", "max_rotor_command_N"}
OUTPUTS = ("velocity_H.png", "yaw_rate.png", "distances.png", "haptic.png", "haptic_force.png",
           "attitude.png", "rotor_commands.png", "snapshots.png", "snapshot_7s.png",
           "operator_view.mp4", "recording.html", "log.npz")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """The paper's arena run (scenarios/arena.yaml) shortened to 10 s: take-off at 2 s
    (after the attitude filter's ground alignment), the hand pushes the handle forward
    from 5 s, pan-scanning from the take-off; in the ideal_sensing profile, whose
    take-off is done by 5 s (with the models' mismatch the vertical integral takes
    longer; the whole realistic arena is flown by tests/test_paper_runs.py)."""
    out = tmp_path_factory.mktemp("run")
    code = main(["run", str(SCENARIOS_DIR / "arena.yaml"), "--out", str(out), "--duration", "10",
                 "--quiet", "--profile", "ideal_sensing", "--set", "visual_feedback.snapshot_times_s=[7]"])
    assert code == 0
    return out


@pytest.mark.xdist_group("test_cli.short_run")
def test_the_shortened_paper_run_writes_every_output_with_sane_metrics(short_run):
    metrics = json.loads((short_run / "metrics.json").read_text())
    assert METRIC_KEYS <= metrics.keys(), METRIC_KEYS - metrics.keys()
    assert metrics["sim_time_s"] == pytest.approx(10.0)
    assert metrics["nan_events"] == 0 and metrics["collisions"] == 0
    assert metrics["final_mode"] == "FLYING" and metrics["flying_time_s"] > 5.0
    assert metrics["velocity_estimate_rmse_mps"] < 0.05
    assert metrics["min_true_obstacle_distance_m"] > 0.35
    assert metrics["distance_underestimate_fraction"] > 0.9
    # felt with the push from 5 s (not a take-off transient), and below the omega.6's 12 N
    assert 1.0 < metrics["haptic_force_max_N"] < 12.0 and 5.0 <= metrics["haptic_force_max_time_s"] <= 10.0
    for name in OUTPUTS:
        assert (short_run / name).stat().st_size > 10_000, name
    assert (short_run / "recording.html").stat().st_size > 100_000


@pytest.mark.xdist_group("test_cli.short_run")
def test_log_has_named_signals_with_units(short_run):
    log = load_log(short_run / "log.npz")
    for name in ("v_r", "v_hat", "true_v_H", "phi_theta_hat", "true_euler", "rotor_command",
                 "a_m", "omega_m", "mode", "proximity"):
        assert name in log, name
        assert log[name].data.shape[0] == log[name].t.shape[0] > 100
        assert len(log[name].columns) == log[name].data.shape[1]
        assert log[name].unit
    assert np.all(np.isfinite(log["rotor_command"].data))


def test_diagram_command_writes_graphviz_and_draws_svg(tmp_path, capsys):
    out = tmp_path / "d.dot"
    assert main(["diagram", str(SCENARIOS_DIR / "arena.yaml"), "--out", str(out)]) == 0
    dot = out.read_text()
    for name in ("tracker", "attitude_filter", "imu", "supervisor", "rgbd_sensor", "plant"):
        assert name in dot
    svg = tmp_path / "d.svg"
    assert main(["diagram", str(SCENARIOS_DIR / "arena.yaml"), "--out", str(svg)]) == 0
    text = svg.read_text()
    assert text.lstrip().startswith("<?xml") and "<svg" in text and "tracker" in text
    assert main(["diagram", str(SCENARIOS_DIR / "arena.yaml"), "--out", str(tmp_path / "d.jpg")]) == 2
    assert "the suffix must be one of .svg, .png, .pdf, .dot" in capsys.readouterr().err


def test_bad_scenario_exits_with_a_message(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("imu:\n  gyro_rnage: 1.0\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "gyro_rnage" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
