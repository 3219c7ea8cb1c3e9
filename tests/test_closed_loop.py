"""Closed-loop flights of the full diagram on the labelled ideal velocity source (camera
off for speed): hover, velocity step, take-off and landing, bad input. Paper Sec. III-IV.
The same loop on the RGB-D odometry is tested in test_odometry_in_loop.py."""

import numpy as np
import pytest

from systems.flight_supervisor import FlightMode
from uavdiagram.config import NO_CAMERA, PROFILES, load_scenario
from uavdiagram.run import simulate

# the loop's mechanisms with the plant's exact models (ideal_sensing); the realistic
# profile's take-off and hover: test_take_off_and_hover_with_the_models_mismatched
FAST = NO_CAMERA + PROFILES["ideal_sensing"] + ("output.recording=false",
        "supervisor.takeoff_time_s=0.5")


def _fly(*overrides):
    return simulate(load_scenario(None, FAST + overrides))


def _window(signal, t0, t1):
    keep = (signal.t >= t0) & (signal.t <= t1)
    return signal.t[keep], signal.data[keep]


def _flying_since(result) -> float:
    mode = result.signals["mode"]
    return float(mode.t[np.argmax(mode.data[:, 0] == FlightMode.FLYING)])


@pytest.fixture(scope="module")
def hover():
    return _fly("duration_s=15", "operator.script=[{t: 0, v: [0, 0, 0]}]")


STEP = "operator.script=[{t: 0, v: [0, 0, 0]}, {t: 5, v: [0.5, 0, 0]}]"


@pytest.fixture(scope="module")
def step():
    """The tracker's step response: pan-scanning off, so that H does not swing."""
    return _fly("duration_s=13", STEP, "reference.generator.pan_scanning=false")


@pytest.fixture(scope="module")
def panning_step():
    """The same step with the default pan-scanning (eqs. 4-6, 8 for a scripted operator)."""
    return _fly("duration_s=13", STEP)


def test_hover_holds_altitude_and_position(hover):
    t_fly = _flying_since(hover)
    assert t_fly < 4.5
    _, p = _window(hover.signals["true_position"], t_fly + 1.0, t_fly + 11.0)
    assert np.all(np.abs(p[:, 2] - 1.0) < 0.05), f"altitude {p[:, 2].min():.3f}..{p[:, 2].max():.3f}"
    drift = np.linalg.norm(p[-1, :2] - p[0, :2])
    assert drift < 0.10, f"horizontal drift {drift:.3f} m over 10 s"


def test_attitude_estimate_in_hover(hover):
    t_fly = _flying_since(hover)
    _, hat = _window(hover.signals["phi_theta_hat"], t_fly + 1.0, 15.0)
    _, true = _window(hover.signals["true_euler"], t_fly + 1.0, 15.0)
    rms = np.degrees(np.sqrt(np.mean(np.sum((hat - true[:, :2]) ** 2, axis=1))))
    assert rms < 1.0, f"attitude estimate RMS error {rms:.2f} deg in hover"


def test_velocity_step_is_tracked(step):
    t, v = _window(step.signals["true_v_H"], 5.0, 13.0)
    peak = v[:, 0].max()
    assert peak < 0.5 * 1.2, f"overshoot {100 * (peak / 0.5 - 1):.0f} %"
    steady = v[t > 10.0, 0]
    assert np.all(np.abs(steady - 0.5) < 0.05), f"steady error up to {np.abs(steady - 0.5).max():.3f}"
    assert np.all(np.abs(v[t > 10.0, 1:]) < 0.05)  # no cross-coupling into y or z


def test_scripted_operator_pans_and_keeps_its_direction_of_motion(panning_step):
    """With the pan on, the yaw swings +-A'_omega A / omega about its centre, while the
    scripted velocity (in the frame of the centre) keeps the world direction of motion:
    the swing is removed from the command (eq. 6 as a rotation). Uncorrected, the
    heading of the motion would swing with the nose (2 x swing peak to peak); what is
    left is the velocity loop's lag behind the rotating command (about 10 deg)."""
    config = panning_step.config.reference.generator
    t, euler = _window(panning_step.signals["true_euler"], 10.0, 13.0)
    yaw = np.unwrap(euler[:, 2])
    swing = 0.5 * (yaw.max() - yaw.min())
    assert 0.6 * config.A / config.omega < swing < 1.3 * config.A / config.omega, f"swing {swing:.3f} rad"
    t, p = _window(panning_step.signals["true_position"], 10.0, 13.0)
    v_W = np.diff(p[:, :2], axis=0) / np.diff(t)[:, None]
    heading = np.degrees(np.arctan2(v_W[:, 1], v_W[:, 0]))
    speed = np.linalg.norm(v_W, axis=1)
    assert np.all(np.abs(speed - 0.5) < 0.06), f"speed {speed.min():.3f}..{speed.max():.3f} m/s"
    assert np.ptp(heading) < 0.35 * np.degrees(2 * swing), (
        f"heading of the motion swings {np.ptp(heading):.1f} deg, the nose {np.degrees(2 * swing):.1f}")


def test_attitude_estimate_during_manoeuvre(step):
    _, hat = _window(step.signals["phi_theta_hat"], 5.0, 13.0)
    _, true = _window(step.signals["true_euler"], 5.0, 13.0)
    rms = np.degrees(np.sqrt(np.mean(np.sum((hat - true[:, :2]) ** 2, axis=1))))
    assert rms < 3.0, f"attitude estimate RMS error {rms:.2f} deg during the step"


def test_take_off_and_landing_complete_and_vehicle_rests_on_floor():
    result = _fly("duration_s=12", "supervisor.landing_time_s=6.0",
                  "operator.script=[{t: 0, v: [0, 0, 0]}]")
    s = result.signals
    mode = s["mode"]
    seen = [FlightMode(int(m)) for m in np.unique(mode.data[:, 0])]
    assert seen == [FlightMode.ON_GROUND, FlightMode.TAKEOFF, FlightMode.FLYING, FlightMode.LANDING,
                    FlightMode.LANDED], "the nominal sequence, no failsafe"
    z = s["true_position"]
    _, z_ground = _window(z, 0.0, 0.5)
    assert np.all(np.abs(z_ground[:, 2] - 0.12) < 2e-3), "vehicle sinks or drifts before take-off"
    t_landed = float(mode.t[np.argmax(mode.data[:, 0] == FlightMode.LANDED)])
    _, z_after = _window(z, t_landed, 12.0)
    assert np.all(np.abs(z_after[:, 2] - 0.12) < 0.01)
    _, u_after = _window(s["rotor_command"], t_landed + 0.1, 12.0)
    np.testing.assert_allclose(u_after, 0.0)
    assert result.metrics["collisions"] == 0


def test_nan_from_imu_and_velocity_never_reaches_the_rotors():
    result = _fly("duration_s=8", "operator.script=[{t: 0, v: [0, 0, 0]}]",
                  "faults=[{signal: imu.omega_m, start_s: 4.5, end_s: 4.7, value: .nan},"
                  " {signal: imu.a_m, start_s: 5.0, end_s: 5.1, value: .inf},"
                  " {signal: velocity_source.v_hat, start_s: 5.5, end_s: 5.8, value: .nan}]")
    u = result.signals["rotor_command"].data
    assert np.all(np.isfinite(u))
    assert result.metrics["nan_events"] >= 100  # 0.2 s + 0.1 s of IMU, 0.3 s of velocity at 500 Hz
    _, p = _window(result.signals["true_position"], 4.5, 8.0)
    assert np.all(np.abs(p[:, 2] - 1.0) < 0.15), "the fallback keeps the vehicle flying"


def test_take_off_and_hover_with_the_models_mismatched():
    # the scenario's default realism: the tracker's mass 3 % and the rotors' thrust
    # constant 4 % off the plant's (seed 0: +3 % and +4 %, the thrust 7 % above what the
    # tracker means; with the old 0.5 m integral bound the take-off never reached FLYING)
    result = simulate(load_scenario(None, NO_CAMERA + ("output.recording=false", "supervisor.takeoff_time_s=0.5",
                                                       "duration_s=12")))
    mode, z = result.signals["mode"], result.signals["body_state"]
    assert (mode.data[:, 0] == 2).any(), "the take-off reaches FLYING"
    assert result.metrics["nan_events"] == 0
    # the velocity loop's integral takes up the thrust error, moving the vehicle by the
    # integrated velocity error (measured: 1.41 m at 12 s, creeping up 0.01 m/s): no
    # height is held without a position reference
    hover = z.data[z.t > 4.0, 6]
    assert np.all(np.abs(hover - 1.0) < 0.5)
    assert np.all(np.abs(np.diff(hover)) / np.diff(z.t[z.t > 4.0]) < 0.15)
