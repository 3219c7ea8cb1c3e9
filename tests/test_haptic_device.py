"""omega.6 translational dynamics (paper eq. 1) stepped at 500 Hz by symplectic Euler:
the step against hand-computed values, the free handle under the eq. 15 spring-damper,
the workspace wall, force saturation, discrete-time linearisation and bad input."""

import math

import numpy as np
import pytest
from haptic_rig import connect_device_force
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Linearize, LogVectorOutput

from systems.haptic_device import (FAULT_F_H, FAULT_M_HAND, FAULT_TAU, HapticDevice,
                                   HapticDeviceParams, wall_step_index)

NAN = float("nan")
T = 0.002  # default step [s]


def _context(device, q=(0, 0, 0), q_dot=(0, 0, 0), tau=(0, 0, 0), f_h=(0, 0, 0), m_hand=None):
    context = device.CreateDefaultContext()
    device.set_handle_state(context, q, q_dot)
    device.GetInputPort("tau").FixValue(context, np.asarray(tau, dtype=float))
    device.GetInputPort("f_h").FixValue(context, np.asarray(f_h, dtype=float))
    if m_hand is not None:
        device.GetInputPort("m_hand").FixValue(context, np.asarray(m_hand, dtype=float))
    return context


def _next(device, context):
    """(q, q_dot) after one step from ``context``."""
    x = device.EvalUniquePeriodicDiscreteUpdate(context).value()
    return x[:3], x[3:]


def _q_ddot(device, context):
    """The acceleration the step applies: (q_dot_{k+1} - q_dot_k) / T."""
    q_dot = device.GetOutputPort("q_dot").Eval(context)
    return (_next(device, context)[1] - q_dot) / device.params.period_s


def _simulate(params, t_end, q0=(0, 0, 0), f_h=(0, 0, 0), K_f=0.0, B=0.0, tau=None,
              period=T):
    """Device with tau = -K_f q - B q_dot (a MatrixGain on (q, q_dot), eq. 15 without the
    haptic cue) or a constant tau; returns (times, q, tau_applied) logs (period T: one
    sample per step, log k = state k)."""
    builder = DiagramBuilder()
    device = builder.AddSystem(HapticDevice(params))
    connect_device_force(builder, device, tau, K_f, B)
    push = builder.AddSystem(ConstantVectorSource(np.asarray(f_h, dtype=float)))
    builder.Connect(push.get_output_port(), device.GetInputPort("f_h"))
    q_log = LogVectorOutput(device.GetOutputPort("q"), builder, period)
    tau_log = LogVectorOutput(device.GetOutputPort("tau_applied"), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    device.set_handle_state(device.GetMyMutableContextFromRoot(context), q0)
    simulator.AdvanceTo(t_end)
    q = q_log.FindLog(context)
    tau_applied = tau_log.FindLog(context)
    return q.sample_times(), q.data().T, tau_applied.data().T


# -- parameters ------------------------------------------------------------------------

@pytest.mark.parametrize("change, field", [
    (dict(mass_kg=[0.3, 0.3]), "mass_kg"),
    (dict(mass_kg=[0.3, 0.0, 0.3]), "mass_kg"),
    (dict(friction_Ns_per_m=-0.1), "friction_Ns_per_m"),
    (dict(workspace_radius_m=0.0), "workspace_radius_m"),
    (dict(wall_stiffness_N_per_m=NAN), "wall_stiffness_N_per_m"),
    (dict(wall_damping_Ns_per_m=-1.0), "wall_damping_Ns_per_m"),
    (dict(tau_max_N=0.0), "tau_max_N"),
    (dict(period_s=0.0), "period_s"),
    (dict(period_s=0.01), "period_s"),  # T^2 k_w / M + 2 T (c_w + b) / M = 10.0 > 4
    (dict(wall_stiffness_N_per_m=4.0e5), "period_s"),  # 5.33 + 0.67 > 4 at 2 ms
])
def test_invalid_params_name_the_field(change, field):
    with pytest.raises(ValueError, match=f"haptic_device.{field}"):
        HapticDevice(HapticDeviceParams(**change))


def test_wall_step_index_of_the_defaults():
    # T^2 k_w / M + 2 T (c_w + b) / M = 4e-6 * 2e4 / 0.3 + 0.004 * 50.5 / 0.3
    assert wall_step_index(HapticDeviceParams()) == pytest.approx(0.26667 + 0.67333, abs=1e-5)


def test_discrete_at_the_haptic_clock_with_state_outputs():
    device = HapticDevice()
    assert device.num_continuous_states() == 0 and device.num_discrete_state_groups() == 1
    assert device.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == T
    slow = HapticDevice(HapticDeviceParams(period_s=0.001))
    assert slow.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == 0.001


def test_outputs_q_and_q_dot_have_no_direct_feedthrough():
    device = HapticDevice()
    for port in ("tau", "f_h", "m_hand"):
        for out in ("q", "q_dot", "wall_force"):
            assert not device.HasDirectFeedthrough(device.GetInputPort(port).get_index(),
                                                   device.GetOutputPort(out).get_index())
    context = _context(device, q=(0.01, -0.02, 0.03), q_dot=(0.1, 0.2, -0.3))
    np.testing.assert_allclose(device.GetOutputPort("q").Eval(context), [0.01, -0.02, 0.03])
    np.testing.assert_allclose(device.GetOutputPort("q_dot").Eval(context), [0.1, 0.2, -0.3])


# -- eq. 1 inside the workspace ----------------------------------------------------------

def test_step_inside_workspace_is_symplectic_euler_of_M_inverse_of_forces():
    params = HapticDeviceParams(mass_kg=[0.2, 0.25, 0.5], friction_Ns_per_m=0.5)
    device = HapticDevice(params)
    context = _context(device, q=(0.01, 0.02, -0.01), q_dot=(0.1, 0.0, -0.2),
                       tau=(1.0, -2.0, 3.0), f_h=(0.5, 0.5, 0.5))
    # q_ddot_i = (tau_i + f_i - b q_dot_i) / M_i
    expected = [(1.0 + 0.5 - 0.05) / 0.2, (-2.0 + 0.5) / 0.25, (3.0 + 0.5 + 0.1) / 0.5]
    np.testing.assert_allclose(_q_ddot(device, context), [7.25, -6.0, 7.2])
    np.testing.assert_allclose(_q_ddot(device, context), expected)
    # q_dot_{k+1} = q_dot_k + T q_ddot, then q_{k+1} = q_k + T q_dot_{k+1} (new velocity)
    q_next, q_dot_next = _next(device, context)
    np.testing.assert_allclose(q_dot_next, [0.1145, -0.012, -0.1856])
    np.testing.assert_allclose(q_next, [0.010229, 0.019976, -0.0103712])
    # the hand mass adds to M: (M + m_hand) q_ddot = ...
    context = _context(device, q_dot=(0.1, 0.0, -0.2), tau=(1.0, -2.0, 3.0),
                       f_h=(0.5, 0.5, 0.5), m_hand=(0.8, 0.75, 0.5))
    np.testing.assert_allclose(_q_ddot(device, context), [1.45, -1.5, 3.6])


# -- workspace wall ----------------------------------------------------------------------

def test_wall_force_beyond_the_radius():
    params = HapticDeviceParams()  # R = 0.075 m, k_w = 2e4 N/m, c_w = 50 N s/m
    device = HapticDevice(params)
    wall = device.GetOutputPort("wall_force")
    # inside (and exactly on) the sphere: no wall
    np.testing.assert_allclose(wall.Eval(_context(device, q=(0.07, 0.0, 0.0))), [0, 0, 0])
    np.testing.assert_allclose(wall.Eval(_context(device, q=(0.0, 0.075, 0.0))), [0, 0, 0])
    # 5 mm beyond along x, at rest: k_w d = 100 N inward
    np.testing.assert_allclose(wall.Eval(_context(device, q=(0.08, 0, 0))), [-100, 0, 0])
    # moving outward at 0.1 m/s adds c_w * 0.1 = 5 N
    np.testing.assert_allclose(wall.Eval(_context(device, q=(0.08, 0, 0), q_dot=(0.1, 0, 0))),
                               [-105, 0, 0])
    # leaving fast (-3 m/s): 100 - 150 < 0 -> the wall does not pull (one-sided)
    np.testing.assert_allclose(wall.Eval(_context(device, q=(0.08, 0, 0), q_dot=(-3, 0, 0))),
                               [0, 0, 0])
    # along a diagonal the force is radial: |q| = 0.085 -> 200 N along -q/|q|
    q = 0.085 * np.array([0.0, 0.6, -0.8])
    np.testing.assert_allclose(wall.Eval(_context(device, q=q)), [0, -120, 160], atol=1e-9)
    # and it enters eq. 1: (0 + 0 - 100) / 0.3
    np.testing.assert_allclose(_q_ddot(device, _context(device, q=(0.08, 0, 0)))[0], -100 / 0.3)


def test_wall_holds_a_20N_outward_push():
    params = HapticDeviceParams()
    F, R, k = 20.0, params.workspace_radius_m, params.wall_stiffness_N_per_m
    times, q, _ = _simulate(params, 1.5, f_h=(F, 0, 0), tau=(0, 0, 0))
    r = np.linalg.norm(q, axis=1)
    # Energy bound (friction and wall damping only dissipate): the push does F (R + d)
    # of work from rest at O_D, the wall stores k d^2 / 2 -> d <= (F + sqrt(F^2 + 2 k F R)) / k
    d_max = (F + math.sqrt(F * F + 2 * k * F * R)) / k
    assert d_max == pytest.approx(0.0133, abs=1e-4)
    assert r.max() <= R + d_max
    assert r.max() > R  # it did hit the wall
    # at rest against the wall: k d = F -> 1 mm of penetration (a fixed point of the step)
    np.testing.assert_allclose(q[-1], [R + F / k, 0, 0], atol=2e-5)


# -- actuator limit ----------------------------------------------------------------------

def test_tau_is_saturated_by_norm_at_12N():
    device = HapticDevice()
    tau_applied = device.GetOutputPort("tau_applied")
    np.testing.assert_allclose(tau_applied.Eval(_context(device, tau=(6, 8, 0))), [6, 8, 0])
    np.testing.assert_allclose(tau_applied.Eval(_context(device, tau=(20, 0, 0))), [12, 0, 0])
    np.testing.assert_allclose(tau_applied.Eval(_context(device, tau=(30, -40, 0))),
                               [7.2, -9.6, 0])  # |(30, -40)| = 50 -> x 12/50
    # the saturated force is what accelerates the handle (b q_dot = 0 at rest)
    np.testing.assert_allclose(_q_ddot(device, _context(device, tau=(30, -40, 0))),
                               [7.2 / 0.3, -9.6 / 0.3, 0])


def test_tau_never_exceeds_the_limit_in_closed_loop():
    params = HapticDeviceParams()
    # K_f = 1000 N/m at q = 0.05 m asks for 50 N: saturated at first
    _, q, tau_applied = _simulate(params, 1.0, q0=(0.05, -0.02, 0.01), K_f=1000.0, B=5.0)
    norms = np.linalg.norm(tau_applied, axis=1)
    assert norms.max() <= params.tau_max_N + 1e-9
    assert norms.max() == pytest.approx(params.tau_max_N)  # the limit was reached
    assert np.linalg.norm(q[-1]) < 1e-4  # and the handle still came back to rest


# -- the released handle under tau = -B q_dot - K_f q -------------------------------------

def test_released_handle_returns_to_rest_with_the_predicted_damping_and_frequency():
    params = HapticDeviceParams()  # M = 0.3 kg, b = 0.5 N s/m, T = 2 ms
    K_f, B = 100.0, 2.0
    M, b = params.mass_kg[0], params.friction_Ns_per_m
    # continuous eq. 1, hand-computed: omega_n = sqrt(K_f / M) = 18.257 rad/s,
    # zeta = (B + b) / (2 sqrt(K_f M)) = 2.5 / 10.954 = 0.2282
    omega_n = math.sqrt(K_f / M)
    zeta = (B + b) / (2 * math.sqrt(K_f * M))
    assert omega_n == pytest.approx(18.257, abs=1e-3)
    assert zeta == pytest.approx(0.2282, abs=1e-4)
    omega_d = omega_n * math.sqrt(1 - zeta * zeta)
    # The step on (q_x, q_dot_x) is x_{k+1} = Phi x_k, with c = (B + b) / M:
    # Phi = [[1 - T^2 K_f / M, T (1 - T c)], [-T K_f / M, 1 - T c]]
    Phi = np.array([[1 - T * T * K_f / M, T * (1 - T * (B + b) / M)],
                    [-T * K_f / M, 1 - T * (B + b) / M]])
    np.testing.assert_allclose(Phi, [[0.99866667, 0.00196667], [-0.66666667, 0.98333333]],
                               atol=1e-8)
    # its eigenvalues r exp(+-j theta): r^2 = det Phi = 1 - T c, 2 r cos(theta) = trace Phi
    r = math.sqrt(np.linalg.det(Phi))
    theta = math.acos(np.trace(Phi) / (2 * r))
    assert r == pytest.approx(0.991632, abs=1e-6)
    assert theta == pytest.approx(0.035695, abs=1e-6)
    # as a continuous mode: zeta_T = 0.2292, omega_T = theta / T = 17.847 rad/s, within
    # 0.5 % of the continuous zeta and omega_d (module docstring: within 1 %)
    zeta_T = -math.log(r) / math.hypot(math.log(r), theta)
    omega_T = theta / T
    assert zeta_T == pytest.approx(0.2292, abs=1e-4) and omega_T == pytest.approx(17.847, abs=1e-3)
    assert zeta_T == pytest.approx(zeta, rel=5e-3) and omega_T == pytest.approx(omega_d, rel=5e-3)
    times, q, _ = _simulate(params, 2.0, q0=(0.03, 0, 0), K_f=K_f, B=B)
    np.testing.assert_allclose(times, T * np.arange(len(times)), atol=1e-12)
    # the simulated handle is that step, sample by sample
    expected = [(np.linalg.matrix_power(Phi, k) @ [0.03, 0.0])[0] for k in range(len(times))]
    np.testing.assert_allclose(q[:, 0], expected, atol=1e-12)
    x = q[:, 0]
    peaks = [i for i in range(1, len(x) - 1) if x[i] > x[i - 1] and x[i] >= x[i + 1]
             and x[i] > 1e-5]
    assert len(peaks) >= 4
    # logarithmic decrement of successive maxima: delta = 2 pi zeta / sqrt(1 - zeta^2)
    delta = np.log(x[peaks[0]] / x[peaks[3]]) / 3
    zeta_measured = delta / math.sqrt(4 * math.pi ** 2 + delta ** 2)
    assert zeta_measured == pytest.approx(zeta_T, rel=2e-3)
    period = (times[peaks[3]] - times[peaks[0]]) / 3  # peaks on the 2 ms grid
    assert period == pytest.approx(2 * math.pi / omega_T, rel=5e-3)
    # settled: the envelope 0.03 r^k is 6e-6 m at 2 s (k = 1000)
    assert np.abs(q[-1]).max() < 1e-5
    assert np.abs(q[:, 1:]).max() == 0.0  # the other axes stay at rest


# -- linearisation -----------------------------------------------------------------------

def test_linearisation_at_rest_gives_the_expected_discrete_A_and_B():
    params = HapticDeviceParams(mass_kg=[0.3, 0.4, 0.5], friction_Ns_per_m=0.6)
    device = HapticDevice(params)
    M_inv = np.linalg.inv(np.diag(params.mass_kg))
    # x = (q, q_dot): q_dot+ = (I - T b M^-1) q_dot + T M^-1 u, q+ = q + T q_dot+
    damped = np.eye(3) - T * params.friction_Ns_per_m * M_inv
    A_expected = np.block([[np.eye(3), T * damped], [np.zeros((3, 3)), damped]])
    B_expected = np.vstack([T * T * M_inv, T * M_inv])
    context = _context(device)
    for port in ("tau", "f_h"):
        linear = Linearize(device, context,
                           input_port_index=device.GetInputPort(port).get_index(),
                           output_port_index=device.GetOutputPort("q").get_index())
        assert linear.time_period() == T
        np.testing.assert_allclose(linear.A(), A_expected, atol=1e-12)
        np.testing.assert_allclose(linear.B(), B_expected, atol=1e-12)
        np.testing.assert_allclose(linear.C(), np.hstack([np.eye(3), np.zeros((3, 3))]))
        np.testing.assert_allclose(linear.D(), np.zeros((3, 3)))
    np.testing.assert_allclose(np.diag(linear.A()[3:, 3:]), [0.996, 0.997, 0.9976])
    # with a hand mass on the handle the inertia is M + m_hand = 1 kg per axis
    context = _context(device, m_hand=(0.7, 0.6, 0.5))
    linear = Linearize(device, context, input_port_index=device.GetInputPort("tau").get_index(),
                       output_port_index=device.GetOutputPort("q").get_index())
    np.testing.assert_allclose(linear.B()[3:], T * np.eye(3), atol=1e-12)
    np.testing.assert_allclose(linear.A()[3:, 3:], (1 - T * 0.6) * np.eye(3), atol=1e-12)


# -- bad input ---------------------------------------------------------------------------

def test_non_finite_inputs_are_replaced_by_zero_and_flagged():
    device = HapticDevice()
    fault = device.GetOutputPort("input_fault")
    context = _context(device, tau=(NAN, 0, 0), f_h=(0.3, 0, 0))
    assert fault.Eval(context)[0] == FAULT_TAU
    np.testing.assert_allclose(_q_ddot(device, context), [1.0, 0, 0])  # 0.3 N / 0.3 kg
    np.testing.assert_allclose(device.GetOutputPort("tau_applied").Eval(context), [0, 0, 0])
    context = _context(device, tau=(0.3, 0, 0), f_h=(0, math.inf, 0))
    assert fault.Eval(context)[0] == FAULT_F_H
    np.testing.assert_allclose(_q_ddot(device, context), [1.0, 0, 0])
    context = _context(device, tau=(NAN,) * 3, f_h=(NAN,) * 3, m_hand=(-1, 0, 0))
    assert fault.Eval(context)[0] == FAULT_TAU + FAULT_F_H + FAULT_M_HAND
    np.testing.assert_allclose(_q_ddot(device, context), [0, 0, 0])
    assert fault.Eval(_context(device))[0] == 0


def test_nan_inputs_never_make_the_state_nan():
    params = HapticDeviceParams()
    builder = DiagramBuilder()
    device = builder.AddSystem(HapticDevice(params))
    bad = builder.AddSystem(ConstantVectorSource(np.array([NAN, 1.0, 2.0])))
    builder.Connect(bad.get_output_port(), device.GetInputPort("tau"))
    builder.Connect(bad.get_output_port(), device.GetInputPort("f_h"))
    fault_log = LogVectorOutput(device.GetOutputPort("input_fault"), builder, 0.01)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    device.set_handle_state(device.GetMyMutableContextFromRoot(context), (0.02, 0, 0),
                            (0.1, 0, 0))
    simulator.AdvanceTo(0.5)
    state = device.GetMyContextFromRoot(context).get_discrete_state_vector().CopyToVector()
    assert np.all(np.isfinite(state))
    # with both inputs zeroed only friction acts: 250 steps of q_dot *= 1 - T b / M
    # (0.1 * 0.9966667^250 = 0.043399; the continuous exp(-b t / M) gives 0.043460)
    assert state[3] == pytest.approx(0.043399, rel=1e-4)
    assert np.all(fault_log.FindLog(context).data() == FAULT_TAU + FAULT_F_H)
