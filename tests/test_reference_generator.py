"""Reference generator (paper Sec. III, eqs. 2-6, 8; eq. 7 is the Adder where the
avoidance is wired, tested in test_obstacle_wiring.py): hand-computed values per equation,
the operator-facing signs, pan-scanning through a simulated first-order yaw loop (the
sign of eqs. 5-6), the A'_omega / phi_omega helpers, rates, bad input, linearisation."""

import math
from dataclasses import replace

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize, LinearSystem, LogVectorOutput

from systems.frames import R_QC
from systems.reference_generator import (
    FAULT_Q, ReferenceGenerator, ReferenceGeneratorParams, alpha_0_from_mounting,
    first_order_pan_factors, first_order_time_constant, pan_factors_from_response,
    phase_from_time_shift)

K_V = K_PSI = 13.3
OUTPUTS = ("v_d", "psi_dot_r", "alpha", "psi_bar_s", "psi_dot_s", "psi_bar_s_dot", "input_fault", "psi_dot_d")


def _evaluate(params, q=(0, 0, 0), t=0.0):
    system = ReferenceGenerator(params)
    context = system.CreateDefaultContext()
    context.SetTime(t)
    system.GetInputPort("q").FixValue(context, np.asarray(q, dtype=float))
    return {name: system.GetOutputPort(name).Eval(context).copy() for name in OUTPUTS}


PAN_OFF = ReferenceGeneratorParams(pan_scanning=False)


# -- eqs. 2, 3, 8: the command map and its signs -------------------------------------

def test_eq2_handle_forward_moves_along_alpha_in_H():
    out = _evaluate(PAN_OFF, q=(0.03, 0.0, 0.0))
    a = math.pi / 4  # default alpha_0: camera 45 deg to the right
    np.testing.assert_allclose(out["v_d"], [K_V * 0.03 * math.cos(a), K_V * 0.03 * math.sin(a), 0.0])
    assert out["v_d"][0] > 0 and out["v_d"][1] > 0  # forward-right in H (NED: y right)
    np.testing.assert_allclose(_evaluate(PAN_OFF, q=(-0.03, 0, 0))["v_d"], -out["v_d"])
    # No command perpendicular to alpha (Sec. III): v_d is parallel to (cos a, sin a).
    assert out["v_d"][0] * math.sin(a) - out["v_d"][1] * math.cos(a) == pytest.approx(0.0)


def test_eq2_handle_up_climbs():
    out = _evaluate(PAN_OFF, q=(0.0, 0.0, -0.02))  # up is -z in D (NED)
    np.testing.assert_allclose(out["v_d"], [0.0, 0.0, -K_V * 0.02])  # climb: v_z < 0 (NED)


def test_eq3_handle_right_turns_the_nose_left_as_printed():
    out = _evaluate(PAN_OFF, q=(0.0, 0.02, 0.0))
    # psi_dot_d = -k_psi q_y < 0: with psi > 0 = nose right (NED), the nose turns LEFT.
    assert out["psi_dot_r"][0] == pytest.approx(-K_PSI * 0.02)
    np.testing.assert_allclose(out["v_d"], 0.0)
    # A negative k_psi gives handle right -> turn right.
    flipped = ReferenceGeneratorParams(pan_scanning=False, k_psi=-K_PSI)
    assert _evaluate(flipped, q=(0.0, 0.02, 0.0))["psi_dot_r"][0] == pytest.approx(K_PSI * 0.02)


def test_full_workspace_maps_to_about_one_mps_and_one_radps():
    out = _evaluate(PAN_OFF, q=(0.075, -0.075, -0.075))
    assert np.hypot(out["v_d"][0], out["v_d"][1]) == pytest.approx(1.0, abs=0.01)
    assert out["v_d"][2] == pytest.approx(-1.0, abs=0.01)
    assert out["psi_dot_r"][0] == pytest.approx(1.0, abs=0.01)


# -- eqs. 4-6, 8 with pan-scanning ------------------------------------------------------

def test_eqs_4_to_8_hand_values_at_one_instant():
    A, w, Ap, phi, a0, t = 0.5, 1.0, 0.8, -0.2, 0.7, 1.3
    params = ReferenceGeneratorParams(A=A, omega=w, A_prime=Ap, phi_omega=phi, alpha_0=a0)
    q = (0.04, 0.01, -0.02)
    out = _evaluate(params, q=q, t=t)
    psi_dot_s = A * math.sin(w * t)                            # (4)
    psi_bar_s = -Ap * A / w * math.cos(w * t + phi)            # (5) with the derived sign
    alpha = a0 - psi_bar_s                                     # (6) with the derived sign
    assert out["psi_dot_s"][0] == pytest.approx(psi_dot_s)
    assert out["psi_bar_s"][0] == pytest.approx(psi_bar_s)
    assert out["psi_bar_s_dot"][0] == pytest.approx(Ap * A * math.sin(w * t + phi))
    assert out["alpha"][0] == pytest.approx(alpha)
    # alpha is the number the paper's literal (5)+(6) give: the two printed signs cancel.
    assert out["alpha"][0] == pytest.approx(a0 + Ap * A / w * math.cos(w * t + phi))
    v_d = K_V * np.array([q[0] * math.cos(alpha), q[0] * math.sin(alpha), q[2]])  # (2)
    np.testing.assert_allclose(out["v_d"], v_d)
    assert out["psi_dot_r"][0] == pytest.approx(-K_PSI * q[1] + psi_dot_s)         # (8)
    assert out["psi_dot_d"][0] == pytest.approx(-K_PSI * q[1])                     # (3)
    assert out["input_fault"][0] == 0


def test_psi_bar_s_dot_is_the_time_derivative_of_psi_bar_s():
    params = ReferenceGeneratorParams(A_prime=0.7, phi_omega=-0.4, omega=1.3)
    h = 1e-6
    for t in (0.0, 0.9, 2.5, 7.1):
        plus = _evaluate(params, t=t + h)["psi_bar_s"][0]
        minus = _evaluate(params, t=t - h)["psi_bar_s"][0]
        assert _evaluate(params, t=t)["psi_bar_s_dot"][0] == pytest.approx(
            (plus - minus) / (2 * h), abs=1e-7)


def test_pan_scanning_off_gives_no_carrier_and_alpha_0():
    params = ReferenceGeneratorParams(pan_scanning=False, alpha_0=0.6, A_prime=0.7, phi_omega=-0.3)
    for t in (0.0, 1.1, 4.0):
        out = _evaluate(params, q=(0.02, 0.01, 0.0), t=t)
        assert out["psi_dot_s"][0] == 0 and out["psi_bar_s"][0] == 0
        assert out["psi_bar_s_dot"][0] == 0
        assert out["alpha"][0] == pytest.approx(0.6)
        assert out["psi_dot_r"][0] == pytest.approx(-K_PSI * 0.01)


def test_alpha_0_is_the_camera_yaw_of_the_mounting():
    assert alpha_0_from_mounting(R_QC(math.pi / 4, math.pi / 6)) == pytest.approx(math.pi / 4)
    assert alpha_0_from_mounting(R_QC(-0.3, 0.5)) == pytest.approx(-0.3)


# -- pan-scanning through a closed first-order yaw loop (sign of eqs. 5-6) ----------------

def _simulate_first_order_yaw_loop(params, tau, q=(0.0, 0.0, 0.0), t_end=None):
    """Reference generator -> yaw loop psi_dot / psi_dot_r = 1 / (tau s + 1), psi = int
    psi_dot; logs (psi_dot, psi) and the generator's outputs every 10 ms."""
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.asarray(q, dtype=float)))
    generator = builder.AddSystem(ReferenceGenerator(params))
    # states (psi_dot, psi): psi_dot' = (u - psi_dot) / tau, psi' = psi_dot
    yaw = builder.AddSystem(LinearSystem(A=[[-1.0 / tau, 0.0], [1.0, 0.0]], B=[[1.0 / tau], [0.0]],
                                         C=np.eye(2), D=np.zeros((2, 1))))
    builder.Connect(source.get_output_port(), generator.GetInputPort("q"))
    builder.Connect(generator.GetOutputPort("psi_dot_r"), yaw.get_input_port())
    logs = {"yaw": LogVectorOutput(yaw.get_output_port(), builder, 0.01)}
    for name in ("alpha", "psi_bar_s", "psi_bar_s_dot", "psi_dot_s"):
        logs[name] = LogVectorOutput(generator.GetOutputPort(name), builder, 0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.get_mutable_integrator().set_target_accuracy(1e-9)
    period = 2 * math.pi / params.omega
    t_end = 12 * tau + 3 * period if t_end is None else t_end
    simulator.AdvanceTo(t_end)
    context = simulator.get_context()
    data = {name: log.FindLog(context) for name, log in logs.items()}
    t = data["yaw"].sample_times()
    keep = t >= t_end - 2 * period - 1e-9  # transient gone (e^-12), two whole periods
    out = {"t": t[keep], "psi_dot": data["yaw"].data()[0, keep], "psi": data["yaw"].data()[1, keep]}
    for name in ("alpha", "psi_bar_s", "psi_bar_s_dot", "psi_dot_s"):
        out[name] = data[name].data()[0, keep]
    return out


@pytest.mark.parametrize("tau", [0.3, 1.2236])
def test_psi_bar_s_is_the_yaw_oscillation_of_a_first_order_loop(tau):
    A_prime, phi = first_order_pan_factors(1.0, tau)
    params = ReferenceGeneratorParams(A_prime=A_prime, phi_omega=phi, alpha_0=math.pi / 4)
    run = _simulate_first_order_yaw_loop(params, tau)
    amplitude = A_prime * params.A / params.omega
    # psi = centre + oscillation: psi - psi_bar_s is constant (the centre).
    assert np.ptp(run["psi"] - run["psi_bar_s"]) < 1e-4 * amplitude
    assert np.ptp(run["psi"]) == pytest.approx(2 * amplitude, rel=1e-4)
    np.testing.assert_allclose(run["psi_dot"], run["psi_bar_s_dot"], atol=1e-4 * params.A)
    # The paper's eq. 5 as printed is the negative of the oscillation: psi + printed is
    # constant, psi - printed swings twice as much as psi.
    printed = amplitude * np.cos(params.omega * run["t"] + phi)
    assert np.ptp(run["psi"] + printed) < 1e-4 * amplitude
    assert np.ptp(run["psi"] - printed) == pytest.approx(4 * amplitude, rel=1e-4)


def test_alpha_keeps_the_direction_of_motion_at_the_centre_of_the_oscillation():
    tau = 0.5
    A_prime, phi = first_order_pan_factors(1.0, tau)
    params = ReferenceGeneratorParams(A_prime=A_prime, phi_omega=phi, alpha_0=math.pi / 4)
    run = _simulate_first_order_yaw_loop(params, tau)
    # A command along alpha in H moves along psi + alpha in the world (H yaws with psi).
    heading = run["psi"] + run["alpha"]
    wobble = A_prime * params.A / params.omega  # 0.45 rad of yaw swing
    assert np.ptp(heading) < 1e-3 * wobble
    # Pan-scanning off: the direction of motion swings with the yaw (Sec. III's problem).
    assert np.ptp(run["psi"] + math.pi / 4) == pytest.approx(2 * wobble, rel=1e-3)
    # alpha = alpha_0 + psi_bar_s (adding the oscillation) would double the swing.
    assert np.ptp(run["psi"] + math.pi / 4 + run["psi_bar_s"]) == pytest.approx(4 * wobble, rel=1e-3)


# -- the A'_omega, phi_omega helpers ----------------------------------------------------

def test_first_order_helper_matches_the_simulated_response():
    tau, omega = 0.8, 1.0
    params = ReferenceGeneratorParams(omega=omega)
    run = _simulate_first_order_yaw_loop(params, tau)
    # Least-squares fit psi_dot = a sin(wt) + b cos(wt) = A A' sin(wt + phi).
    basis = np.column_stack([np.sin(omega * run["t"]), np.cos(omega * run["t"])])
    (a, b), *_ = np.linalg.lstsq(basis, run["psi_dot"], rcond=None)
    A_prime, phi = first_order_pan_factors(omega, tau)
    assert math.hypot(a, b) / params.A == pytest.approx(A_prime, rel=1e-4)
    assert math.atan2(b, a) == pytest.approx(phi, abs=1e-4)
    assert A_prime == pytest.approx(1 / math.sqrt(1 + 0.64)) and phi == pytest.approx(-math.atan(0.8))
    assert pan_factors_from_response(1 / (1j * omega * tau + 1)) == pytest.approx((A_prime, phi))


def test_telekyb_numbers_against_first_order_loops():
    # A'_omega = 0.6328 at 1 rad/s from a unity-gain first-order loop needs tau = 1.224 s ...
    tau = first_order_time_constant(0.6328, 1.0)
    assert tau == pytest.approx(1.2236, abs=1e-4)
    assert first_order_pan_factors(1.0, tau)[1] == pytest.approx(-0.8856, abs=1e-4)  # 0.886 s lag
    # ... while the 0.13 s shift is phi = -0.13 rad, i.e. tau = 0.131 s with gain 0.992.
    phi = phase_from_time_shift(0.13, 1.0)
    assert phi == pytest.approx(-0.13)
    assert first_order_pan_factors(1.0, math.tan(0.13))[0] == pytest.approx(0.9916, abs=1e-4)
    # Both numbers fit g / (tau s + 1) with tau = tan(0.13) s and g = 0.638.
    g = 0.6328 * math.sqrt(1 + math.tan(0.13) ** 2)
    assert g == pytest.approx(0.638, abs=1e-3)
    assert first_order_pan_factors(1.0, math.tan(0.13), dc_gain=g) == pytest.approx((0.6328, -0.13))


# -- rates, feedthrough, bad input ------------------------------------------------------

def test_direct_feedthrough_only_where_the_equations_need_it():
    system = ReferenceGenerator(ReferenceGeneratorParams())
    q = system.GetInputPort("q").get_index()
    feeds = {name: system.HasDirectFeedthrough(q, system.GetOutputPort(name).get_index()) for name in OUTPUTS}
    assert feeds["v_d"] and feeds["psi_dot_r"]
    for name in ("alpha", "psi_bar_s", "psi_dot_s", "psi_bar_s_dot"):
        assert not feeds[name]
    # The time-only ports evaluate with q unconnected.
    context = system.CreateDefaultContext()
    context.SetTime(2.0)
    assert system.GetOutputPort("psi_dot_s").Eval(context)[0] == pytest.approx(0.5 * math.sin(2.0))


def test_pan_terms_are_computed_once_per_time_for_every_port():
    system = ReferenceGenerator(ReferenceGeneratorParams(A_prime=0.9, phi_omega=-0.1))
    context = system.CreateDefaultContext()
    system.GetInputPort("q").FixValue(context, [0.03, 0.01, 0.0])
    pan, calls = system.pan, []
    system.pan = lambda t, gate=1.0: calls.append(t) or pan(t, gate)
    for t in (1.0, 1.002):
        context.SetTime(t)
        values = {name: system.GetOutputPort(name).Eval(context).copy() for name in OUTPUTS}
        expected = _evaluate(ReferenceGeneratorParams(A_prime=0.9, phi_omega=-0.1),
                             q=(0.03, 0.01, 0.0), t=t)
        for name in OUTPUTS:
            np.testing.assert_allclose(values[name], expected[name])
    assert calls == [1.0, 1.002]


def test_sampled_mode_holds_the_last_sample_and_has_no_feedthrough():
    params = ReferenceGeneratorParams(period_s=0.002, A_prime=0.9, phi_omega=-0.1)
    system = ReferenceGenerator(params)
    assert not system.HasAnyDirectFeedthrough()
    context = system.CreateDefaultContext()
    system.GetInputPort("q").FixValue(context, [0.03, 0.01, 0.0])
    # Before the first update: the rest-handle values at t = 0.
    assert system.GetOutputPort("v_d").Eval(context)[0] == 0.0
    context.SetTime(1.0)
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).value())
    context.SetTime(1.0015)  # within the period: the sample of t = 1.0 is held
    expected = _evaluate(replace(params, period_s=0.0), q=(0.03, 0.01, 0.0), t=1.0)
    for name in OUTPUTS:
        np.testing.assert_allclose(system.GetOutputPort(name).Eval(context), expected[name])


def test_non_finite_inputs_fall_back_and_are_reported():
    out = _evaluate(PAN_OFF, q=(np.nan, 0.0, 0.0))
    np.testing.assert_allclose(out["v_d"], [0.0, 0.0, 0.0])  # the handle at rest
    assert out["psi_dot_r"][0] == 0.0 and out["input_fault"][0] == FAULT_Q
    assert _evaluate(PAN_OFF, q=(0.02, 0.0, 0.0))["input_fault"][0] == 0


def test_handle_is_clipped_to_the_workspace():
    out = _evaluate(PAN_OFF, q=(0.2, -0.3, 0.1))
    a = math.pi / 4
    np.testing.assert_allclose(out["v_d"], K_V * 0.075 * np.array([math.cos(a), math.sin(a), 1.0]))
    assert out["psi_dot_r"][0] == pytest.approx(K_PSI * 0.075)


@pytest.mark.parametrize("field,value", [("k_v", 0.0), ("k_psi", 0.0), ("omega", 0.0),
                                         ("A", -0.1), ("A_prime", -1.0), ("period_s", -0.002),
                                         ("phi_omega", float("nan")), ("handle_limit_m", 0.0),
                                         ("alpha_0", float("inf"))])
def test_validate_names_the_field(field, value):
    params = ReferenceGeneratorParams(**{field: value})
    with pytest.raises(ValueError, match=field):
        params.validate()
    with pytest.raises(ValueError, match=field):
        ReferenceGenerator(params)


# -- linearisation ----------------------------------------------------------------------

@pytest.mark.parametrize("pan_scanning", [False, True])
def test_linearisable_at_a_fixed_time(pan_scanning):
    params = ReferenceGeneratorParams(pan_scanning=pan_scanning, A_prime=0.9, phi_omega=-0.2)
    system = ReferenceGenerator(params)
    context = system.CreateDefaultContext()
    context.SetTime(1.7)
    system.GetInputPort("q").FixValue(context, [0.02, 0.01, -0.01])
    alpha = system.GetOutputPort("alpha").Eval(context)[0]
    q_index = system.GetInputPort("q").get_index()
    linear = Linearize(system, context, input_port_index=q_index,
                       output_port_index=system.GetOutputPort("v_d").get_index())
    assert linear.num_states() == 0
    np.testing.assert_allclose(linear.D(), K_V * np.array([[math.cos(alpha), 0, 0],
                                                           [math.sin(alpha), 0, 0], [0, 0, 1]]))
    linear = Linearize(system, context, input_port_index=q_index,
                       output_port_index=system.GetOutputPort("psi_dot_r").get_index())
    np.testing.assert_allclose(linear.D(), [[0.0, -K_PSI, 0.0]])


def test_sampled_mode_is_linearisable():
    system = ReferenceGenerator(ReferenceGeneratorParams(period_s=0.002, pan_scanning=False))
    context = system.CreateDefaultContext()
    system.GetInputPort("q").FixValue(context, [0.0, 0.0, 0.0])
    linear = Linearize(system, context, input_port_index=system.GetInputPort("q").get_index(),
                       output_port_index=system.GetOutputPort("psi_dot_r").get_index())
    assert linear.time_period() == pytest.approx(0.002)
    np.testing.assert_allclose(linear.A(), 0.0)
    np.testing.assert_allclose(linear.C() @ linear.B(), [[0.0, -K_PSI, 0.0]])  # one-step delay


def test_pan_gate_switches_the_pan_terms_off_and_on():
    """On the ground (gate 0) there is no pan-scanning; flying (gate 1) it is eqs. 4-6."""
    system = ReferenceGenerator(ReferenceGeneratorParams(A=0.5, omega=1.0, alpha_0=0.7))
    context = system.CreateDefaultContext()
    system.GetInputPort("q").FixValue(context, np.zeros(3))
    context.SetTime(1.0)
    system.GetInputPort("pan_gate").FixValue(context, [0.0])
    assert system.GetOutputPort("psi_dot_r").Eval(context)[0] == 0.0
    assert system.GetOutputPort("alpha").Eval(context)[0] == pytest.approx(0.7)
    system.GetInputPort("pan_gate").FixValue(context, [1.0])
    assert system.GetOutputPort("psi_dot_r").Eval(context)[0] == pytest.approx(0.5 * np.sin(1.0))
    assert system.GetOutputPort("alpha").Eval(context)[0] == pytest.approx(0.7 + 0.5 * np.cos(1.0))
