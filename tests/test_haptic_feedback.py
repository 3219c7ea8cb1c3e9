"""Haptic feedback (paper Sec. VI-A, eqs. 15-18): hand-computed forces, the sign of eq.
17, transparency of the pan-scanning (the cue vanishes when the vehicle flies the
command), the cue opposing the handle when the vehicle lags, the failsafe cue, bad input,
rates, linearisation, and the loop with the device."""

import math
from dataclasses import replace

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize, LinearSystem, LogVectorOutput

from systems.haptic_device import HapticDevice
from systems.haptic_feedback import (
    FAULT_FAILSAFE, FAULT_HANDLE, FAULT_VELOCITY, FAULT_YAW_RATE, HapticFeedback,
    HapticFeedbackParams)
from systems.reference_generator import (
    ReferenceGenerator, ReferenceGeneratorParams, first_order_pan_factors)

K_V = K_PSI = 13.3
B, K_F, K = 5.0, 40.0, 120.0  # defaults, every axis
INPUTS = ("q", "q_dot", "v_hat", "psi_dot_hat", "alpha", "psi_bar_s_dot")


def _feedback(params=None, k_v=K_V, k_psi=K_PSI, failsafe=None, t=0.0, **inputs):
    """The system and a context at time ``t`` with the inputs fixed (``failsafe`` None:
    unconnected)."""
    system = HapticFeedback(params or HapticFeedbackParams(), k_v, k_psi)
    context = system.CreateDefaultContext()
    context.SetTime(t)
    if failsafe is not None:
        system.GetInputPort("failsafe").FixValue(context, [failsafe])
    values = dict(q=(0, 0, 0), q_dot=(0, 0, 0), v_hat=(0, 0, 0), psi_dot_hat=0.0, alpha=0.0,
                  psi_bar_s_dot=0.0)
    values.update(inputs)
    for name in INPUTS:
        system.GetInputPort(name).FixValue(context, np.atleast_1d(np.asarray(values[name], dtype=float)))
    return system, context


def _outputs(**inputs):
    system, context = _feedback(**inputs)
    return {name: system.GetOutputPort(name).Eval(context).copy()
            for name in ("tau", "q_tilde", "input_fault")}


# -- eqs. 15-18 against hand-computed values --------------------------------------------

def test_eq15_damping_and_centring_spring():
    q, q_dot = np.array([0.02, -0.01, 0.03]), np.array([0.1, -0.2, 0.05])
    # The vehicle flies exactly q's command (q_tilde = q), so only -B q_dot - K_f q remain.
    out = _outputs(q=q, q_dot=q_dot, v_hat=K_V * np.array([q[0], 0.0, q[2]]),
                   psi_dot_hat=-K_PSI * q[1])
    np.testing.assert_allclose(out["q_tilde"], q)
    np.testing.assert_allclose(out["tau"], -B * q_dot - K_F * q)


def test_eq15_with_per_axis_gains():
    params = HapticFeedbackParams(B=[1.0, 2.0, 3.0], K_f=[10.0, 20.0, 30.0], K=[100.0, 200.0, 300.0])
    system, context = _feedback(params, q=(0.01, 0.02, -0.01), q_dot=(0.1, 0.0, -0.1),
                                v_hat=(0.2, 0.0, 0.1), psi_dot_hat=0.3)
    q_tilde = np.array([0.2 / K_V, -0.3 / K_PSI, 0.1 / K_V])
    expected = [-1.0 * 0.1 - 10.0 * 0.01 - 100.0 * (0.01 - q_tilde[0]),
                -2.0 * 0.0 - 20.0 * 0.02 - 200.0 * (0.02 - q_tilde[1]),
                -3.0 * -0.1 - 30.0 * -0.01 - 300.0 * (-0.01 - q_tilde[2])]
    np.testing.assert_allclose(system.GetOutputPort("tau").Eval(context), expected)


def test_eq16_projects_the_velocity_on_alpha_and_eq18_takes_its_z():
    alpha, v_hat = 0.7, (0.3, 0.4, -0.1)
    out = _outputs(v_hat=v_hat, alpha=alpha)
    assert out["q_tilde"][0] == pytest.approx((math.cos(alpha) * 0.3 + math.sin(alpha) * 0.4) / K_V)
    assert out["q_tilde"][2] == pytest.approx(-0.1 / K_V)  # climbing at 0.1 m/s: handle up
    # Velocity perpendicular to alpha gives no x cue (no command exists there, Sec. III).
    perpendicular = (-math.sin(alpha), math.cos(alpha), 0.0)
    assert _outputs(v_hat=perpendicular, alpha=alpha)["q_tilde"][0] == pytest.approx(0.0)


def test_eq17_sign_makes_the_yaw_cue_vanish_when_the_yaw_rate_is_tracked():
    q_y = 0.02
    psi_dot = -K_PSI * q_y  # what eq. 3 commands: handle right -> nose left
    out = _outputs(q=(0.0, q_y, 0.0), psi_dot_hat=psi_dot)
    assert out["q_tilde"][1] == pytest.approx(q_y)
    assert out["tau"][1] == pytest.approx(-K_F * q_y)  # centring only, no cue
    # Eq. 17 as printed, +(psi_dot_hat - psi_bar_s_dot)/k_psi, would give -q_y: a cue of
    # -K (q_y + q_y) although the vehicle turns exactly as commanded.
    printed = (psi_dot - 0.0) / K_PSI
    assert printed == pytest.approx(-out["q_tilde"][1])
    assert -K * (q_y - printed) == pytest.approx(-2 * K * q_y)


def test_eq17_removes_the_pan_scanning_part_of_the_yaw_rate():
    out = _outputs(q=(0.0, 0.01, 0.0), psi_dot_hat=-K_PSI * 0.01 + 0.37, psi_bar_s_dot=0.37)
    assert out["q_tilde"][1] == pytest.approx(0.01)


# -- transparency and the cue -----------------------------------------------------------

def _reference(params, q, t):
    generator = ReferenceGenerator(params)
    context = generator.CreateDefaultContext()
    context.SetTime(t)
    generator.GetInputPort("q").FixValue(context, np.asarray(q, dtype=float))
    return {name: generator.GetOutputPort(name).Eval(context).copy()
            for name in ("v_d", "psi_dot_r", "alpha", "psi_bar_s_dot")}


@pytest.mark.parametrize("t", [0.0, 0.8, 2.1, 4.4])
def test_cue_is_zero_when_the_vehicle_flies_exactly_the_command_with_pan_scanning(t):
    q = np.array([0.04, -0.02, 0.015])
    # Perfect yaw loop (A' = 1, phi = 0): the vehicle flies v_d and psi_dot_r exactly.
    ref = _reference(ReferenceGeneratorParams(), q, t)
    assert abs(ref["psi_dot_r"][0] + K_PSI * q[1]) > 0.01 or t == 0.0  # the pan is on
    out = _outputs(q=q, v_hat=ref["v_d"], psi_dot_hat=ref["psi_dot_r"], alpha=ref["alpha"],
                   psi_bar_s_dot=ref["psi_bar_s_dot"])
    np.testing.assert_allclose(out["q_tilde"], q, atol=1e-15)
    np.testing.assert_allclose(out["tau"], -K_F * q, atol=1e-12)
    # A lagging first-order yaw loop: in steady state the vehicle's yaw rate is
    # -k_psi q_y + A' A sin(wt + phi) = psi_dot_d + psi_bar_s_dot; still no cue.
    A_prime, phi = first_order_pan_factors(1.0, 0.4)
    ref = _reference(ReferenceGeneratorParams(A_prime=A_prime, phi_omega=phi), q, t)
    flown = -K_PSI * q[1] + A_prime * 0.5 * math.sin(t + phi)
    out = _outputs(q=q, v_hat=ref["v_d"], psi_dot_hat=flown, alpha=ref["alpha"],
                   psi_bar_s_dot=ref["psi_bar_s_dot"])
    np.testing.assert_allclose(out["q_tilde"], q, atol=1e-15)


def test_yaw_cue_vanishes_in_a_simulated_first_order_yaw_loop_with_pan_scanning():
    tau, q = 0.4, np.array([0.0, 0.03, 0.0])
    A_prime, phi = first_order_pan_factors(1.0, tau)
    builder = DiagramBuilder()
    handle = builder.AddSystem(ConstantVectorSource(q))
    zero3 = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    generator = builder.AddSystem(ReferenceGenerator(
        ReferenceGeneratorParams(A_prime=A_prime, phi_omega=phi)))
    yaw = builder.AddSystem(LinearSystem(A=[[-1.0 / tau]], B=[[1.0 / tau]], C=[[1.0]], D=[[0.0]]))
    feedback = builder.AddSystem(HapticFeedback(HapticFeedbackParams(), K_V, K_PSI))
    builder.Connect(handle.get_output_port(), generator.GetInputPort("q"))
    builder.Connect(generator.GetOutputPort("psi_dot_r"), yaw.get_input_port())
    builder.Connect(handle.get_output_port(), feedback.GetInputPort("q"))
    builder.Connect(zero3.get_output_port(), feedback.GetInputPort("q_dot"))
    builder.Connect(zero3.get_output_port(), feedback.GetInputPort("v_hat"))
    builder.Connect(yaw.get_output_port(), feedback.GetInputPort("psi_dot_hat"))
    builder.Connect(generator.GetOutputPort("alpha"), feedback.GetInputPort("alpha"))
    builder.Connect(generator.GetOutputPort("psi_bar_s_dot"), feedback.GetInputPort("psi_bar_s_dot"))
    log = LogVectorOutput(feedback.GetOutputPort("q_tilde"), builder, 0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    simulator.AdvanceTo(12 * tau + 2 * math.pi)
    data = log.FindLog(simulator.get_context())
    late = data.sample_times() > 12 * tau
    # Without the pan correction the yaw "error" would swing by A'A/k_psi = 0.035 m.
    np.testing.assert_allclose(data.data()[1, late], q[1], atol=1e-3 * A_prime * 0.5 / K_PSI)


def test_cue_opposes_the_handle_when_the_vehicle_lags():
    q = np.array([0.03, 0.02, -0.025])
    # The vehicle has not moved yet (hovering, still pan-scanning).
    out = _outputs(q=q, psi_dot_hat=0.21, psi_bar_s_dot=0.21, alpha=0.9)
    np.testing.assert_allclose(out["q_tilde"], 0.0, atol=1e-15)
    np.testing.assert_allclose(out["tau"], -(K_F + K) * q)
    assert np.all(np.sign(out["tau"]) == -np.sign(q))
    # Half-way there: the cue is half the deflection's spring force.
    alpha = 0.9
    half = 0.5 * K_V * np.array([q[0] * math.cos(alpha), q[0] * math.sin(alpha), q[2]])
    out = _outputs(q=q, v_hat=half, psi_dot_hat=0.5 * -K_PSI * q[1], alpha=alpha)
    np.testing.assert_allclose(out["tau"] + K_F * q, -K * q / 2)
    # Overshoot (the vehicle faster than commanded): the cue pulls the handle further out.
    out = _outputs(q=q, v_hat=4 * half, psi_dot_hat=2 * -K_PSI * q[1], alpha=alpha)
    np.testing.assert_allclose(out["tau"] + K_F * q, K * q)


def test_default_gains_reach_the_device_force_at_the_workspace_edge():
    out = _outputs(q=(0.075, 0.0, 0.0))  # full deflection, vehicle not moving
    assert out["tau"][0] == pytest.approx(-12.0)


# -- the failsafe cue -------------------------------------------------------------------

A_VIB, F_VIB = 1.5, 25.0  # defaults: 1.5 N at 25 Hz, 0.25 s pulses every 1 s
LAGGING = dict(q=(0.03, 0.02, -0.025), q_dot=(0.1, -0.2, 0.05), v_hat=(0.1, -0.05, 0.2),
               psi_dot_hat=0.3, alpha=0.4, psi_bar_s_dot=0.1)  # far from what q commands


@pytest.mark.parametrize("t", [0.0, 0.113, 2.01, 7.9])
def test_no_failsafe_leaves_the_force_as_it_was(t):
    q, q_dot = np.array(LAGGING["q"]), np.array(LAGGING["q_dot"])
    v, alpha = LAGGING["v_hat"], LAGGING["alpha"]
    q_tilde = [(math.cos(alpha) * v[0] + math.sin(alpha) * v[1]) / K_V,
               -(LAGGING["psi_dot_hat"] - LAGGING["psi_bar_s_dot"]) / K_PSI, v[2] / K_V]
    expected = [-B * q_dot[i] - K_F * q[i] - K * (q[i] - q_tilde[i]) for i in range(3)]  # (15)
    for failsafe in (None, 0.0, 0.4):
        out = _outputs(failsafe=failsafe, t=t, **LAGGING)
        np.testing.assert_array_equal(out["tau"], expected)  # bit-identical, at any time
        np.testing.assert_array_equal(out["q_tilde"], q_tilde)
        assert out["input_fault"][0] == 0


@pytest.mark.parametrize("failsafe", [1.0, 2.0])
def test_failsafe_turns_the_cue_off_and_vibrates_in_pulses(failsafe):
    q, q_dot = np.array(LAGGING["q"]), np.array(LAGGING["q_dot"])
    base = -B * q_dot - K_F * q  # damping and centring only: q_tilde = q
    for t in (0.01, 0.23, 3.13):  # inside a pulse (t mod 1 s < 0.25 s)
        out = _outputs(failsafe=failsafe, t=t, **LAGGING)
        np.testing.assert_array_equal(out["q_tilde"], q)
        vibration = A_VIB * math.sin(2 * math.pi * F_VIB * t)
        assert abs(vibration) > 0.5  # the test tells the pulse apart
        np.testing.assert_allclose(out["tau"], base + [vibration, 0.0, 0.0], rtol=1e-12)
    for t in (0.25, 0.6, 3.99):  # between pulses
        out = _outputs(failsafe=failsafe, t=t, **LAGGING)
        np.testing.assert_array_equal(out["q_tilde"], q)
        np.testing.assert_allclose(out["tau"], base, rtol=1e-12)


def test_failsafe_vibration_follows_the_params():
    params = HapticFeedbackParams(failsafe_vibration_N=0.8, failsafe_vibration_hz=40.0,
                                  failsafe_pulse_on_s=0.5, failsafe_pulse_period_s=2.0)
    system, _ = _feedback(params)
    assert system.failsafe_vibration(4.3) == pytest.approx(0.8 * math.sin(2 * math.pi * 40.0 * 4.3))
    assert system.failsafe_vibration(4.6) == 0.0  # 0.6 s into the 2 s period: off


def test_failsafe_output_follows_time_in_one_context():
    """The cache entry depends on time: advancing the clock alone changes tau."""
    system, context = _feedback(failsafe=1.0, t=0.01)
    first = system.GetOutputPort("tau").Eval(context)[0]
    context.SetTime(0.03)
    second = system.GetOutputPort("tau").Eval(context)[0]
    expected = A_VIB * (math.sin(2 * math.pi * F_VIB * 0.03) - math.sin(2 * math.pi * F_VIB * 0.01))
    assert second - first == pytest.approx(expected)


def test_non_finite_failsafe_is_no_failsafe_and_is_reported():
    q = np.array([0.02, 0.0, 0.0])
    out = _outputs(failsafe=np.nan, t=0.01, q=q)
    np.testing.assert_allclose(out["tau"], -(K_F + K) * q)  # the cue as without a failsafe
    assert out["input_fault"][0] == FAULT_FAILSAFE


def test_sampled_mode_samples_the_failsafe_cue():
    params = HapticFeedbackParams(period_s=0.002)
    system, context = _feedback(params, failsafe=2.0, t=0.01, q=(0.02, 0.0, 0.0))
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).value())
    expected = -K_F * 0.02 + A_VIB * math.sin(2 * math.pi * F_VIB * 0.01)
    assert system.GetOutputPort("tau").Eval(context)[0] == pytest.approx(expected)
    np.testing.assert_allclose(system.GetOutputPort("q_tilde").Eval(context), [0.02, 0.0, 0.0])


# -- bad input, rates, parameters -------------------------------------------------------

def test_non_finite_inputs_fall_back_and_are_reported():
    out = _outputs(q=(np.nan, 0.0, 0.0), q_dot=(0.1, 0, 0))
    np.testing.assert_allclose(out["tau"], 0.0)
    assert out["input_fault"][0] == FAULT_HANDLE
    q = np.array([0.02, 0.01, 0.0])
    out = _outputs(q=q, v_hat=(np.nan, 0.0, 0.0), psi_dot_hat=-K_PSI * 0.01)
    np.testing.assert_allclose(out["q_tilde"], q)  # velocity cue off, yaw cue still valid
    assert out["input_fault"][0] == FAULT_VELOCITY
    out = _outputs(q=q, psi_dot_hat=np.inf, alpha=np.nan)
    assert out["input_fault"][0] == FAULT_VELOCITY | FAULT_YAW_RATE
    np.testing.assert_allclose(out["tau"], -K_F * q)


def test_feedthrough_mode_is_stateless_and_sampled_mode_holds():
    system, _ = _feedback()
    assert system.HasAnyDirectFeedthrough() and system.num_discrete_state_groups() == 0
    params = HapticFeedbackParams(period_s=0.001)
    system, context = _feedback(params, q=(0.02, 0.0, 0.0), q_dot=(0.1, 0.0, 0.0))
    assert not system.HasAnyDirectFeedthrough()
    np.testing.assert_allclose(system.GetOutputPort("tau").Eval(context), 0.0)  # before a sample
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).value())
    system.GetInputPort("q").FixValue(context, [0.05, 0.0, 0.0])  # moves within the period
    expected = -B * 0.1 - (K_F + K) * 0.02
    assert system.GetOutputPort("tau").Eval(context)[0] == pytest.approx(expected)  # held


def test_every_port_is_served_from_one_computation_per_input_change():
    system, context = _feedback(q=(0.02, 0.0, 0.0), q_dot=(0.1, 0.0, 0.0))
    compute, calls = system._compute, []
    system._compute = lambda c: calls.append(c.get_time()) or compute(c)
    outputs = [system.GetOutputPort(name).Eval(context).copy() for name in ("tau", "q_tilde", "input_fault")]
    assert len(calls) == 1
    assert outputs[0][0] == pytest.approx(-B * 0.1 - (K_F + K) * 0.02)
    system.GetInputPort("q").FixValue(context, [0.03, 0.0, 0.0])  # a new step's handle
    assert system.GetOutputPort("tau").Eval(context)[0] == pytest.approx(-B * 0.1 - (K_F + K) * 0.03)
    system.GetOutputPort("q_tilde").Eval(context)
    assert len(calls) == 2


@pytest.mark.parametrize("changes,field", [({"B": [1.0, 2.0]}, "B"), ({"K": [1.0, -1.0, 0.0]}, "K"),
                                           ({"K_f": [np.nan, 0.0, 0.0]}, "K_f"),
                                           ({"period_s": -0.001}, "period_s"),
                                           ({"K": [5000.0, 0.0, 0.0]}, "K"),
                                           ({"B": [31.0, 0.0, 0.0]}, "B"),
                                           ({"failsafe_vibration_N": 0.0}, "failsafe_vibration_N"),
                                           ({"failsafe_vibration_hz": np.inf}, "failsafe_vibration_hz"),
                                           ({"failsafe_pulse_on_s": -0.1}, "failsafe_pulse_on_s"),
                                           ({"failsafe_pulse_period_s": np.nan},
                                            "failsafe_pulse_period_s"),
                                           ({"failsafe_pulse_on_s": 1.5}, "failsafe_pulse_on_s")])
def test_validate_names_the_field(changes, field):
    params = replace(HapticFeedbackParams(), **changes)
    with pytest.raises(ValueError, match=rf"haptic_feedback\.{field}\b"):
        params.validate()


def test_gains_of_the_command_map_must_be_usable():
    with pytest.raises(ValueError, match="k_v"):
        HapticFeedback(HapticFeedbackParams(), 0.0, K_PSI)
    with pytest.raises(ValueError, match="k_psi"):
        HapticFeedback(HapticFeedbackParams(), K_V, 0.0)


# -- linearisation ----------------------------------------------------------------------

def _linearise(system, context, port):
    return Linearize(system, context, input_port_index=system.GetInputPort(port).get_index(),
                     output_port_index=system.GetOutputPort("tau").get_index())


def test_linearisable_feedthrough():
    alpha = 0.6
    system, context = _feedback(q=(0.01, 0.0, 0.0), alpha=alpha)
    np.testing.assert_allclose(_linearise(system, context, "q").D(), -(K_F + K) * np.eye(3))
    np.testing.assert_allclose(_linearise(system, context, "q_dot").D(), -B * np.eye(3))
    np.testing.assert_allclose(_linearise(system, context, "v_hat").D(),
                               K / K_V * np.array([[math.cos(alpha), math.sin(alpha), 0],
                                                   [0, 0, 0], [0, 0, 1]]), atol=1e-12)
    np.testing.assert_allclose(_linearise(system, context, "psi_dot_hat").D(), [[0], [-K / K_PSI], [0]])
    np.testing.assert_allclose(_linearise(system, context, "psi_bar_s_dot").D(), [[0], [K / K_PSI], [0]])


def test_linearisable_in_a_failsafe():
    # (Only about inputs tau depends on: Drake's Linearize crashes on an output with no
    # derivatives at all, e.g. about v_hat here, as it does without the failsafe.)
    system, context = _feedback(failsafe=1.0, t=0.01, q=(0.01, 0.0, 0.0), alpha=0.6)
    np.testing.assert_allclose(_linearise(system, context, "q").D(), -K_F * np.eye(3))  # no cue
    np.testing.assert_allclose(_linearise(system, context, "q_dot").D(), -B * np.eye(3))


def test_linearisable_sampled():
    system, context = _feedback(HapticFeedbackParams(period_s=0.001))
    linear = _linearise(system, context, "q")
    assert linear.time_period() == pytest.approx(0.001)
    np.testing.assert_allclose(linear.C() @ linear.B(), -(K_F + K) * np.eye(3))


# -- with the device: no algebraic loop, the expected equilibrium -------------------------

def test_device_loop_settles_where_the_springs_balance_the_hand():
    builder = DiagramBuilder()
    device = builder.AddSystem(HapticDevice())
    feedback = builder.AddSystem(HapticFeedback(HapticFeedbackParams(), K_V, K_PSI))
    hand = builder.AddSystem(ConstantVectorSource(np.array([2.0, -1.0, 0.5])))  # N
    zero3 = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    zero1 = builder.AddSystem(ConstantVectorSource(np.zeros(1)))
    alpha = builder.AddSystem(ConstantVectorSource(np.array([math.pi / 4])))
    builder.Connect(hand.get_output_port(), device.GetInputPort("f_h"))
    builder.Connect(feedback.GetOutputPort("tau"), device.GetInputPort("tau"))
    builder.Connect(device.GetOutputPort("q"), feedback.GetInputPort("q"))
    builder.Connect(device.GetOutputPort("q_dot"), feedback.GetInputPort("q_dot"))
    builder.Connect(zero3.get_output_port(), feedback.GetInputPort("v_hat"))  # vehicle at rest
    builder.Connect(zero1.get_output_port(), feedback.GetInputPort("psi_dot_hat"))
    builder.Connect(zero1.get_output_port(), feedback.GetInputPort("psi_bar_s_dot"))
    builder.Connect(alpha.get_output_port(), feedback.GetInputPort("alpha"))
    diagram = builder.Build()  # raises on an algebraic loop
    simulator = Simulator(diagram)
    simulator.AdvanceTo(3.0)
    q = device.GetOutputPort("q").Eval(device.GetMyContextFromRoot(simulator.get_context()))
    np.testing.assert_allclose(q, np.array([2.0, -1.0, 0.5]) / (K_F + K), atol=1e-5)
