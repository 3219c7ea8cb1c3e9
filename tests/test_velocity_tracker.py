"""Velocity tracker (paper Sec. III): mixer, gravity compensation, signs, limits,
bad input and linearisability, against hand-computed values."""

import numpy as np
import pytest
from pydrake.systems.primitives import Linearize

from systems.velocity_tracker import VehicleNominal, VelocityTracker, VelocityTrackerParams, mix

G = 9.81
VEHICLE = VehicleNominal(mass_kg=1.0, inertia_diag_kgm2=(0.012, 0.012, 0.021), arm_length_m=0.22,
                         moment_ratio_m=0.016, max_thrust_per_rotor_N=4.5)


def test_mixer_hand_values():
    # Pure thrust: equal share.
    np.testing.assert_allclose(mix(8.0, (0, 0, 0), VEHICLE), [2.0] * 4)
    # Roll torque about x_Q (right wing down): left rotor up, right rotor down by tau/(2l).
    u = mix(8.0, (0.044, 0, 0), VEHICLE)
    np.testing.assert_allclose(u, [2.0, 2.1, 2.0, 1.9])
    # Pitch torque about y_Q (nose up): front up, back down.
    np.testing.assert_allclose(mix(8.0, (0, 0.044, 0), VEHICLE), [2.1, 2.0, 1.9, 2.0])
    # Yaw torque about z_Q (nose right, i.e. -z_B): left/right rotors (moment -c u about z_B) up.
    np.testing.assert_allclose(mix(8.0, (0, 0, 0.0064), VEHICLE), [1.9, 2.1, 1.9, 2.1])


def test_mixer_saturates_and_gives_up_yaw_first():
    u = mix(17.0, (0, 0, 0.05), VEHICLE)  # near full thrust, large yaw demand
    assert max(u) <= 4.5 and min(u) >= 0.0
    assert sum(u) == pytest.approx(17.0)  # thrust kept, yaw reduced
    assert u[1] > u[0]  # yaw still acts in the right direction, as far as it can
    np.testing.assert_allclose(mix(40.0, (0, 0, 0), VEHICLE), [4.5] * 4)


def _tracker_context(tracker, v_r=(0, 0, 0), psi_dot_r=0.0, v_hat=(0, 0, 0), att=(0, 0),
                     omega=(0, 0, 0), enable=1.0):
    context = tracker.CreateDefaultContext()
    for name, value in (("v_r", v_r), ("psi_dot_r", [psi_dot_r]), ("v_hat", v_hat),
                        ("phi_theta_hat", att), ("omega_hat", omega), ("enable", [enable])):
        tracker.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    return context


def _step(tracker, context, n=1):
    for _ in range(n):
        update = tracker.EvalUniquePeriodicDiscreteUpdate(context)
        context.SetDiscreteState(update)
    return {name: tracker.GetOutputPort(name).Eval(context) for name in
            ("rotor_command", "attitude_reference", "nan_events")}


def test_hover_is_gravity_compensated():
    tracker = VelocityTracker(VelocityTrackerParams(), VEHICLE)
    out = _step(tracker, _tracker_context(tracker))
    np.testing.assert_allclose(out["rotor_command"], [G / 4] * 4, rtol=1e-9)
    np.testing.assert_allclose(out["attitude_reference"], [0, 0], atol=1e-12)


def test_forward_velocity_error_pitches_nose_down_and_right_rolls_right():
    params = VelocityTrackerParams(k_d=[0.0, 0.0, 0.0])
    tracker = VelocityTracker(params, VEHICLE)
    phi_d, theta_d = _step(tracker, _tracker_context(tracker, v_r=(0.5, 0.2, 0)))["attitude_reference"]
    # First step (integral still 0): f = m (k_p b v_r - g e_z) with b = 0.8;
    # theta_d = atan2(-f_x, -f_z), phi_d = asin(f_y / |f|).
    gain = 2.5 * 0.8
    f = np.array([gain * 0.5, gain * 0.2, -G])
    assert theta_d == pytest.approx(np.arctan2(-f[0], -f[2]))
    assert phi_d == pytest.approx(np.arcsin(f[1] / np.linalg.norm(f)))
    assert theta_d < 0 < phi_d


def test_climb_command_raises_thrust_and_tilt_is_limited():
    params = VelocityTrackerParams(k_d=[0.0, 0.0, 0.0], max_tilt_deg=20.0)
    tracker = VelocityTracker(params, VEHICLE)
    out = _step(tracker, _tracker_context(tracker, v_r=(0, 0, -0.4)))  # up is -z (NED)
    assert sum(out["rotor_command"]) == pytest.approx(1.0 * (G + 3.0 * 0.4))
    out = _step(tracker, _tracker_context(tracker, v_r=(50.0, 0, 0)))
    assert -out["attitude_reference"][1] == pytest.approx(np.radians(20.0))


def test_yaw_rate_error_makes_yaw_torque():
    tracker = VelocityTracker(VelocityTrackerParams(), VEHICLE)
    u = _step(tracker, _tracker_context(tracker, psi_dot_r=0.5))["rotor_command"]
    assert u[1] > u[0] and u[3] > u[2]  # left/right rotors speed up: nose turns right


def test_disabled_tracker_commands_nothing_and_resets_integrators():
    tracker = VelocityTracker(VelocityTrackerParams(), VEHICLE)
    context = _tracker_context(tracker, v_r=(0.3, 0, 0), enable=0.0)
    out = _step(tracker, context, 50)
    np.testing.assert_allclose(out["rotor_command"], 0.0)
    assert np.all(context.get_discrete_state(0).value() == 0.0)


@pytest.mark.parametrize("port", ["v_hat", "phi_theta_hat", "omega_hat", "v_r"])
def test_non_finite_input_never_reaches_the_rotors(port):
    tracker = VelocityTracker(VelocityTrackerParams(), VEHICLE)
    context = _tracker_context(tracker)
    bad = np.full(tracker.GetInputPort(port).size(), np.nan)
    bad[0] = np.inf
    tracker.GetInputPort(port).FixValue(context, bad)
    out = _step(tracker, context, 10)
    assert np.all(np.isfinite(out["rotor_command"]))
    np.testing.assert_allclose(out["rotor_command"], [G / 4] * 4, rtol=1e-6)
    assert out["nan_events"][0] == 10


def test_tracker_is_linearisable():
    tracker = VelocityTracker(VelocityTrackerParams(), VEHICLE)
    context = _tracker_context(tracker)
    _step(tracker, context)  # the hover equilibrium: u = m g / 4
    linear = Linearize(tracker, context,
                       input_port_index=tracker.GetInputPort("psi_dot_r").get_index(),
                       output_port_index=tracker.GetOutputPort("rotor_command").get_index())
    assert linear.time_period() == pytest.approx(0.002)
    # d(rotor command)/d(psi_dot_r) after one step: +/- J_z (k_psi_dot + k_psi_dot_i dt) / (4c).
    expected = 0.021 * (6.0 + 2.0 * 0.002) / (4 * 0.016)
    np.testing.assert_allclose(linear.B()[10:14, 0], [-expected, expected, -expected, expected])
    np.testing.assert_allclose(linear.C()[:, 10:14], np.eye(4))


def test_failsafe_hold_freezes_the_velocity_integrators_and_level_zeroes_the_tilt():
    """FAILSAFE_HOLD: the integral of the velocity error stops (the command of a step
    stays the first step's); FAILSAFE_LEVEL: no tilt whatever the velocity error, the
    vertical loop still acting (thrust m (g + k_p e_z))."""
    from systems.velocity_tracker import FAILSAFE_HOLD, FAILSAFE_LEVEL, FAILSAFE_NONE

    params = VelocityTrackerParams(k_d=[0.0, 0.0, 0.0])
    tracker = VelocityTracker(params, VEHICLE)
    outs = {}
    for failsafe in (FAILSAFE_NONE, FAILSAFE_HOLD):
        context = _tracker_context(tracker, v_r=(0.3, 0, 0))
        tracker.GetInputPort("failsafe").FixValue(context, [failsafe])
        outs[failsafe] = [_step(tracker, context)["attitude_reference"][1] for _ in range(50)]
    assert outs[FAILSAFE_HOLD] == [outs[FAILSAFE_HOLD][0]] * 50
    assert outs[FAILSAFE_NONE][-1] < outs[FAILSAFE_NONE][0] < 0  # the integral pitches further
    context = _tracker_context(tracker, v_r=(0.3, -0.2, -0.1))
    tracker.GetInputPort("failsafe").FixValue(context, [FAILSAFE_LEVEL])
    out = _step(tracker, context, 20)
    np.testing.assert_array_equal(out["attitude_reference"], [0.0, 0.0])
    assert sum(out["rotor_command"]) == pytest.approx(1.0 * (G + 3.0 * 0.1))


def test_the_vertical_integral_holds_a_larger_thrust_error_than_the_horizontal():
    # a steady 0.3 m/s error for 6 s (1.8 m integrated): the horizontal bound stops at
    # 0.5 m, the vertical one at 1.5 m (15 % of the weight at k_i,z = 1)
    tracker = VelocityTracker(VelocityTrackerParams(), VEHICLE)
    context = _tracker_context(tracker, v_r=(0.3, 0.0, 0.3))
    _step(tracker, context, 3000)
    integral = context.get_discrete_state(0).value()[:3]
    assert integral[0] == pytest.approx(0.5) and integral[2] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="vertical_integral_limit_m"):
        VelocityTrackerParams(vertical_integral_limit_m=0.0).validate()
