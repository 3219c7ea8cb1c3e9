"""The scripted arena (scenarios/arena_scripted.yaml), flown whole on the RGB-D odometry
with pan-scanning: a scripted operator's legs at the sweep's edge, a step turn of
0.4 rad/s and a slide into unseen space. Slow (a 40 s flight): ``pytest -m slow``."""

import math

import pytest

from uavdiagram.config import load_scenario
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR


@pytest.fixture(scope="module")
def scripted_arena():
    return simulate(load_scenario(SCENARIOS_DIR / "arena_scripted.yaml", ("output.recording=false",)))


@pytest.mark.slow
@pytest.mark.xdist_group("test_scripted_arena")
def test_the_scripted_flight_keeps_its_bounds_and_lands(scripted_arena):
    m = scripted_arena.metrics
    assert m["collisions"] == 0
    assert m["min_true_obstacle_distance_m"] >= 0.35
    assert m["velocity_estimate_rmse_mps"] <= 0.05
    assert m["final_mode"] == "LANDED"
    assert m["unknown_motion_limited_s"] > 2.0, "the slide to the left is refused"


@pytest.mark.slow
@pytest.mark.xdist_group("test_scripted_arena")
def test_the_compensator_locks_onto_a_scripted_operators_pan_through_a_step_turn(scripted_arena):
    """The script turns at 0.4 rad/s by a step, 12 s after the take-off: the compensator
    subtracts the turn as the yaw loop follows it (a lag), so the step's transient does
    not keep the frequency estimate out of the 2 % band (subtracted as commanded, it
    stayed 3.5-6.6 % off to the landing)."""
    m = scripted_arena.metrics
    assert math.isfinite(m["pan_convergence_s"]) and m["pan_convergence_s"] < 25.0
    omega_hat = scripted_arena.signals["pan_omega_hat"]
    late = omega_hat.data[(omega_hat.t > 28.0) & (omega_hat.t < 32.0), 0]
    omega = scripted_arena.config.reference.generator.omega
    assert abs(late / omega - 1.0).max() < 0.02
