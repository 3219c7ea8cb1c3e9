"""The failsafe in the closed loop (the supervisor's HOLD and FAILSAFE_LANDING on the
odometry's health): a blinded camera in flight (no texture and no depth: nothing
left to align, by the image or by the room's shape) is held, not flown into, and the
flight resumes once the odometry is trusted again; a loss that lasts lands. A short
version of the fault table's cases (``analysis/fault_table.py``), in one flight."""

import numpy as np
import pytest

from systems.flight_supervisor import FlightMode
from uavdiagram.config import load_scenario
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR

TEXTURELESS = ("{{signal: camera.color_image, start_s: {start}, end_s: {end}, value: 128}}, "
               "{{signal: camera.depth_image, start_s: {start}, end_s: {end}, value: .nan}}")


@pytest.fixture(scope="module")
def flight():
    """The arena (haptic operator, odometry, pan on) flying north at 0.2 m/s: the camera
    blind from 9 to 11.5 s, and again from 13 s on, with a 2.5 s hold limit and a
    0.3 m/s failsafe descent."""
    config = load_scenario(SCENARIOS_DIR / "arena.yaml", (
        "duration_s=22", "output.recording=false", "supervisor.hold_timeout_s=2.5",
        "supervisor.failsafe_landing_speed_mps=0.3",
        f"faults=[{TEXTURELESS.format(start=9.0, end=11.5)}, {TEXTURELESS.format(start=13.0, end=60.0)}]"))
    return simulate(config)


def _episodes(result, mode: FlightMode) -> list[tuple[float, float]]:
    """(first, last) sample times of each episode of ``mode``."""
    signal = result.signals["mode"]
    on = np.concatenate([[False], signal.data[:, 0] == mode, [False]])
    edges = np.flatnonzero(np.diff(on.astype(int)))
    return [(signal.t[a], signal.t[b - 1]) for a, b in zip(edges[::2], edges[1::2])]


@pytest.mark.xdist_group("failsafe_flight")
def test_a_blinded_camera_is_held_the_flight_resumes_and_a_lasting_loss_lands(flight):
    m = flight.metrics
    assert (m["failsafe_holds"], m["failsafe_landings"], m["collisions"]) == (2, 1, 0)
    (hold_start, hold_end), (second_hold, _) = _episodes(flight, FlightMode.HOLD)
    assert 9.0 < hold_start < 11.5, "HOLD once the IMU alone has run too long"
    assert 11.5 < hold_end < 12.5, "FLYING again a few consistent frames after the fault"
    (landing_start, _), = _episodes(flight, FlightMode.FAILSAFE_LANDING)
    assert landing_start == pytest.approx(second_hold + 2.5, abs=0.02)
    assert m["final_mode"] == "LANDED"
    # the first loss (2.5 s) is held slowly; the second lasts 7 s on the IMU alone, whose
    # horizontal drift (README, Failsafe) the bound is not meant for
    s = flight.signals
    speed = np.linalg.norm(s["true_v_H"].data, axis=1)
    first = (s["true_v_H"].t >= 9.0) & (s["true_v_H"].t <= hold_end)
    assert speed[first].max() < 0.5
    # blind, the floor's depth no longer aids the vertical velocity either (measured:
    # 0.34 m over the 7 s on the IMU alone; 0.2 m held while a textureless view kept it)
    assert m["height_error_max_m"] < 0.45
    assert m["max_velocity_error_outside_faults_mps"] < 0.5


@pytest.mark.xdist_group("failsafe_flight")
def test_in_a_failsafe_the_reference_is_zero_and_the_operator_is_told(flight):
    s = flight.signals
    t = s["v_r"].t
    mode = s["mode"].at(t)[:, 0]
    in_hold = mode == FlightMode.HOLD
    landing = mode == FlightMode.FAILSAFE_LANDING
    assert in_hold.any() and landing.any()
    np.testing.assert_array_equal(s["v_r"].data[in_hold], 0.0)
    np.testing.assert_array_equal(s["v_r"].data[landing], [[0.0, 0.0, 0.3]] * int(landing.sum()))
    np.testing.assert_array_equal(s["psi_dot_r"].at(t)[in_hold | landing], 0.0)
    # the cue spring is off (q_tilde = q) and the failsafe output names the mode
    np.testing.assert_allclose(s["q_tilde"].at(t[in_hold])[:, [0, 2]], s["q"].at(t[in_hold])[:, [0, 2]],
                               atol=1e-12)
    np.testing.assert_array_equal(s["failsafe"].at(t[in_hold])[:, 0], 1.0)
    np.testing.assert_array_equal(s["failsafe"].at(t[landing])[:, 0], 2.0)
