"""The simulation benchmark (analysis/bench_sim.py): the stage table's bookkeeping with
stand-in stage runs of known cost, and one real, very short stage and profile."""

import json

import pytest

from analysis import bench_sim


def _fake_stage(costs):
    """run_stage stand-in: the stage's wall seconds per simulated second from ``costs``."""
    def run(scenario, duration, overrides, extra=()):
        cost = costs[len(run.calls)]
        run.calls.append(overrides + extra)
        return {"sim_s": duration, "wall_s": cost * duration, "realtime_factor": round(1 / cost, 2),
                "wall_per_sim_s": cost}
    run.calls = []
    return run


def test_stages_run_in_order_and_report_what_each_adds(monkeypatch):
    fake = _fake_stage([0.25, 0.75, 1.0, 1.25, 1.5, 1.625])
    monkeypatch.setattr(bench_sim, "run_stage", fake)
    report = bench_sim.bench("any.yaml", 10.0)
    names = [s["stage"] for s in report["stages"]]
    assert names == ["core", "render", "obstacles", "visual_feedback", "odometry", "velocity_source"]
    assert [s["added_wall_per_sim_s"] for s in report["stages"]] == [0.25, 0.5, 0.25, 0.25, 0.25, 0.125]
    assert report["no_camera"]["stage"] == "core"
    assert report["rgbd"]["stage"] == "visual_feedback"
    assert report["full_loop"]["stage"] == "velocity_source"
    assert report["full_loop_rtf"] == pytest.approx(1 / 1.625, abs=0.01)
    # each stage switches on exactly one more part of the loop
    assert "camera.enabled=false" in fake.calls[0]
    assert not any(o.startswith("velocity_source") for o in fake.calls[-1])  # the scenario's own
    assert "velocity_source=!RgbdOdometryParams {error_state_filter: null}" in fake.calls[-2]
    assert all("velocity_source=!IdealVelocityParams {}" in c for c in fake.calls[:-2])


def test_main_prints_json_with_the_stage_table(monkeypatch, capsys):
    fake = _fake_stage([0.5] * 6)
    monkeypatch.setattr(bench_sim, "run_stage", fake)
    assert bench_sim.main(["--json", "--duration", "1", "--set", "library_threads=null"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["duration_s"] == 1.0 and len(report["stages"]) == 6
    assert report["overrides"] == ["library_threads=null"]
    assert all(call[-1] == "library_threads=null" for call in fake.calls)  # every stage
    assert {"no_camera", "rgbd", "full_loop", "full_loop_rtf", "machine"} <= set(report)


def test_a_real_stage_measures_a_short_flight():
    result = bench_sim.run_stage(str(bench_sim.SCENARIOS_DIR / "arena_scripted.yaml"), 0.2,
                                 bench_sim.STAGES[0][2], ("library_threads=null",))
    assert result["sim_s"] == pytest.approx(0.2)
    assert result["wall_s"] > 0 and result["wall_per_sim_s"] > 0


def test_profile_lists_the_top_functions_of_the_full_loop():
    text = bench_sim.profile(str(bench_sim.SCENARIOS_DIR / "arena_scripted.yaml"), 0.1, top=5)
    assert "== top 5 by tottime ==" in text and "== top 5 by cumulative ==" in text
    assert "AdvanceTo" in text
