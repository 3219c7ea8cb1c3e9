"""AttitudeFilter (paper Sec. IV; Mahony et al. 2008): convergence, bias, signs, bad input.

Expected attitudes are computed by hand or from the kinematics in ``systems.frames``
(R_Q^W = R_x(pi) R_z(psi) R_y(theta) R_x(phi)); the ideal accelerometer reads
a = R_Q^W^T (0, 0, g) (specific force, W is NWU) and the gyro ^Q omega_Q.
"""

import math

import numpy as np
import pytest

from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator

from systems.attitude_filter import AttitudeFilter, AttitudeFilterParams, ground_alignment_remaining
from systems.frames import R_WQ, R_z, euler_from_R_WQ

G = 9.81
DT = 0.002
DEG = math.pi / 180.0


def specific_force(R):
    return R.T @ np.array([0.0, 0.0, G])


class Harness:
    """Steps one AttitudeFilter with inputs set before each update."""

    def __init__(self, params=None, armed=0.0):
        self.filter = AttitudeFilter(params)
        self.context = self.filter.CreateDefaultContext()
        self.filter.GetInputPort("armed").FixValue(self.context, [armed])
        self.outputs = {
            name: self.filter.GetOutputPort(name)
            for name in ("phi_theta", "omega_hat", "quaternion", "nan_events")
        }

    def step(self, a_m, omega_m):
        self.filter.GetInputPort("a_m").FixValue(self.context, a_m)
        self.filter.GetInputPort("omega_m").FixValue(self.context, omega_m)
        self.context.SetDiscreteState(self.filter.EvalUniquePeriodicDiscreteUpdate(self.context))

    def out(self, name):
        return self.filter.GetOutputPort(name).Eval(self.context)


def simulated(filt, armed=0.0):
    """A Simulator of ``filt`` with its ``armed`` input fixed (0: resting on the ground)."""
    simulator = Simulator(filt)
    filt.GetInputPort("armed").FixValue(simulator.get_mutable_context(), [armed])
    return simulator


def simulate_constant(a_m, omega_m, duration, params=None):
    """Run through a Simulator with constant inputs, at rest; returns (filter, its context)."""
    filt = AttitudeFilter(params)
    simulator = simulated(filt)
    context = simulator.get_mutable_context()
    filt.GetInputPort("a_m").FixValue(context, a_m)
    filt.GetInputPort("omega_m").FixValue(context, omega_m)
    simulator.AdvanceTo(duration)
    return filt, context


def test_stationary_level():
    filt, context = simulate_constant([0.0, 0.0, -G], [0.0, 0.0, 0.0], 2.0)
    np.testing.assert_allclose(filt.GetOutputPort("phi_theta").Eval(context), [0.0, 0.0], atol=0.1 * DEG)
    np.testing.assert_allclose(filt.GetOutputPort("omega_hat").Eval(context), [0.0] * 3, atol=1e-12)
    np.testing.assert_allclose(filt.GetOutputPort("quaternion").Eval(context), [0, 1, 0, 0], atol=1e-9)


def test_paper_sign_convention():
    s, c = math.sin(10 * DEG), math.cos(10 * DEG)
    # Right wing down: gravity gets a +y_Q (right) component, the specific force -y_Q.
    h = Harness()
    h.step([0.0, -G * s, -G * c], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(h.out("phi_theta"), [10 * DEG, 0.0], atol=1e-9)
    # Nose up: gravity gets a -x_Q component, the specific force +x_Q.
    h = Harness()
    h.step([G * s, 0.0, -G * c], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(h.out("phi_theta"), [0.0, 10 * DEG], atol=1e-9)


def test_static_tilt_alignment_and_quaternion():
    phi, theta = 10 * DEG, -5 * DEG
    R = R_WQ(phi, theta, 0.0)
    filt, context = simulate_constant(specific_force(R), [0.0, 0.0, 0.0], 2.0)
    np.testing.assert_allclose(filt.GetOutputPort("phi_theta").Eval(context), [phi, theta], atol=0.2 * DEG)
    q = filt.GetOutputPort("quaternion").Eval(context)
    assert q[0] >= 0.0
    R_hat = RotationMatrix(Quaternion(q)).matrix()  # yaw is 0 after alignment
    np.testing.assert_allclose(R_hat, R, atol=1e-6)


def test_static_tilt_converges_from_a_wrong_estimate():
    # The first sample aligns level; then the vehicle is tilted without any gyro
    # signal (as if the rotation had been missed): only the correction can fix it.
    phi, theta = 10 * DEG, -5 * DEG
    filt = AttitudeFilter()
    simulator = simulated(filt)
    context = simulator.get_mutable_context()
    filt.GetInputPort("omega_m").FixValue(context, [0.0, 0.0, 0.0])
    filt.GetInputPort("a_m").FixValue(context, [0.0, 0.0, -G])
    simulator.AdvanceTo(0.001)  # the t = 0 update only
    np.testing.assert_allclose(filt.GetOutputPort("phi_theta").Eval(context), [0.0, 0.0], atol=1e-12)
    filt.GetInputPort("a_m").FixValue(context, specific_force(R_WQ(phi, theta, 0.0)))
    simulator.AdvanceTo(1.0)
    assert abs(filt.GetOutputPort("phi_theta").Eval(context)[0]) > 2 * DEG  # still converging
    simulator.AdvanceTo(25.0)
    np.testing.assert_allclose(filt.GetOutputPort("phi_theta").Eval(context), [phi, theta], atol=0.2 * DEG)


def test_gyro_bias_is_estimated():
    bias = np.array([0.5, -0.3, 0.4]) * DEG
    filt, context = simulate_constant([0.0, 0.0, -G], bias, 40.0)
    omega_hat = filt.GetOutputPort("omega_hat").Eval(context)
    # Bias perpendicular to gravity is observable and removed; about the vertical it
    # is not (one vector measurement), so the z rate keeps its bias.
    np.testing.assert_allclose(omega_hat[:2], [0.0, 0.0], atol=0.05 * abs(bias[:2]).max())
    assert omega_hat[2] == pytest.approx(bias[2], rel=1e-6)
    np.testing.assert_allclose(filt.GetOutputPort("phi_theta").Eval(context), [0.0, 0.0], atol=0.02 * DEG)


@pytest.mark.parametrize("phi, theta", [(0.0, 0.0), (10 * DEG, -5 * DEG)])
def test_vision_yaw_rate_bias_removes_the_vertical_gyro_bias(phi, theta):
    """The z bias the accelerometer cannot see (test above) is removed by the vision's
    psi_dot_bias along the vertical: psi_dot_hat goes to 0, roll/pitch stay."""
    R = R_WQ(phi, theta, 0.0)
    b_psi = 0.05
    omega_m = -b_psi * (R.T @ np.array([0.0, 0.0, 1.0]))  # the body rate of a yaw rate b_psi
    filt = AttitudeFilter()
    simulator = simulated(filt)
    context = simulator.get_mutable_context()
    filt.GetInputPort("a_m").FixValue(context, specific_force(R))
    filt.GetInputPort("omega_m").FixValue(context, omega_m)
    simulator.AdvanceTo(2.0)
    assert filt.GetOutputPort("psi_dot_hat").Eval(context)[0] == pytest.approx(b_psi, abs=1e-3)
    filt.GetInputPort("psi_dot_bias").FixValue(context, [b_psi])
    simulator.AdvanceTo(3.0)
    assert filt.GetOutputPort("psi_dot_hat").Eval(context)[0] == pytest.approx(0.0, abs=1e-4)
    np.testing.assert_allclose(filt.GetOutputPort("phi_theta").Eval(context), [phi, theta], atol=0.05 * DEG)
    filt.GetInputPort("psi_dot_bias").FixValue(context, [float("nan")])  # ignored, as unconnected
    simulator.AdvanceTo(3.5)
    assert filt.GetOutputPort("psi_dot_hat").Eval(context)[0] == pytest.approx(b_psi, abs=1e-3)


def truth_R(axis, t, rate):
    """Tilted (phi 10 deg, theta -5 deg) vehicle turning at ``rate`` about z_Q or the vertical."""
    if axis == "body_z":
        return R_WQ(10 * DEG, -5 * DEG, 0.0) @ R_z(rate * t)
    return R_WQ(10 * DEG, -5 * DEG, rate * t)


@pytest.mark.parametrize("axis", ["body_z", "vertical"])
def test_rotation_while_tilted_keeps_roll_pitch(axis):
    rate = 1.0  # rad/s
    h = Harness()
    worst = 0.0
    quarter_turn = round(0.5 * math.pi / rate / DT)
    for k in range(2500):  # 5 s
        R = truth_R(axis, k * DT, rate)
        # About z_Q the rate is (0, 0, rate); psi turns about z_N = -z_W.
        omega = [0.0, 0.0, rate] if axis == "body_z" else R.T @ np.array([0.0, 0.0, -rate])
        h.step(specific_force(R), omega)
        truth = euler_from_R_WQ(truth_R(axis, (k + 1) * DT, rate))[:2]
        worst = max(worst, float(np.abs(h.out("phi_theta") - truth).max()))
        if axis == "body_z" and k + 1 == quarter_turn:
            # Quarter turn about z_Q: the new nose is the old right wing (down by
            # sin(phi) cos(theta)), the new right wing the old tail (up by sin(-theta)).
            theta_q = -math.asin(math.cos(5 * DEG) * math.sin(10 * DEG))
            phi_q = math.asin(-math.sin(5 * DEG) / math.cos(theta_q))
            np.testing.assert_allclose(h.out("phi_theta"), [phi_q, theta_q], atol=0.1 * DEG)
    assert worst < 0.1 * DEG


def test_accelerometer_gate_rejects_non_gravity():
    h = Harness()
    h.step([0.0, 0.0, -G], [0.0, 0.0, 0.0])
    for _ in range(1000):  # 2 s of a 5 m/s^2 horizontal reading: |a| = 11.0 m/s^2
        h.step([5.0, 0.0, -G], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(h.out("phi_theta"), [0.0, 0.0], atol=1e-12)


def test_first_sample_outside_the_gate_does_not_align():
    h = Harness()
    h.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # the IMU's zero reading before its first sample
    s, c = math.sin(20 * DEG), math.cos(20 * DEG)
    h.step([0.0, -G * s, -G * c], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(h.out("phi_theta"), [20 * DEG, 0.0], atol=1e-9)


def test_nan_and_inf_inputs_keep_outputs_finite_and_are_counted():
    rate = 0.5  # rad/s about z_Q while tilted: the gyro is needed to follow roll/pitch
    h = Harness()
    bad = 0
    for k in range(1500):
        R = truth_R("body_z", k * DT, rate)
        a_m, omega_m = specific_force(R), np.array([0.0, 0.0, rate])
        if 200 <= k < 300:
            a_m[1] = math.nan
        elif 300 <= k < 400:
            omega_m[2] = math.inf
        elif 400 <= k < 500:
            a_m[:] = -math.inf
            omega_m[0] = math.nan
        bad += 200 <= k < 500
        h.step(a_m, omega_m)
        for name in ("phi_theta", "omega_hat", "quaternion", "nan_events"):
            assert np.all(np.isfinite(h.out(name))), (k, name)
        assert h.out("nan_events")[0] == bad
        # A bad gyro sample is replaced by the last valid one (here exact).
        truth = euler_from_R_WQ(truth_R("body_z", (k + 1) * DT, rate))[:2]
        np.testing.assert_allclose(h.out("phi_theta"), truth, atol=0.1 * DEG)
    assert bad == 300
    np.testing.assert_allclose(h.out("omega_hat"), [0.0, 0.0, rate], atol=1e-4)


def test_nan_before_alignment():
    h = Harness()
    h.step([math.nan] * 3, [math.nan] * 3)
    assert h.out("nan_events")[0] == 1
    np.testing.assert_allclose(h.out("phi_theta"), [0.0, 0.0])
    for name in ("omega_hat", "quaternion"):
        assert np.all(np.isfinite(h.out(name)))


def planar_manoeuvre(k_d=0.25, m=1.0, v_max=0.5, ramp_s=1.0):
    """Forward 0.5 m/s and back to hover, pitch only, with rotor drag (Martin & Salauen).

    NED force balance with thrust T along -z_Q and drag -k_d (v . x_Q) x_Q:
      m a = -T sin(theta) - k_d v cos^2(theta),  0 = m g - T cos(theta) + k_d v cos(theta) sin(theta).
    """
    t = np.arange(0.0, 12.0, DT)
    s = lambda t0: 0.5 * (1.0 - np.cos(np.pi * np.clip((t - t0) / ramp_s, 0.0, 1.0)))  # noqa: E731
    v = v_max * (s(1.0) - s(6.0))
    a = np.gradient(v, DT)
    theta = np.zeros_like(t)
    for _ in range(6):
        c, sn = np.cos(theta), np.sin(theta)
        thrust = (m * G + k_d * v * c * sn) / c
        theta = np.arcsin(-(m * a + k_d * v * c**2) / thrust)
    R = [R_WQ(0.0, th, 0.0) for th in theta]
    f_Q = np.array([Ri.T @ np.array([ai, 0.0, G]) for Ri, ai in zip(R, a)])  # a - g, W is NWU
    omega = np.zeros_like(f_Q)
    omega[:-1, 1] = np.diff(theta) / DT  # pitch about y_Q
    return t, theta, f_Q, omega


def test_drag_manoeuvre_error_budget():
    t, theta, f_Q, omega = planar_manoeuvre()
    # Cruising, the accelerometer sees only the drag -k_d v / m = -0.125 m/s^2 along x_Q.
    cruise = np.argmin(np.abs(t - 4.0))
    assert f_Q[cruise, 0] == pytest.approx(-0.25 * 0.5 / 1.0, rel=1e-3)
    h = Harness(armed=1.0)  # already flying at t = 0
    err = np.zeros_like(t)
    for k in range(len(t) - 1):
        h.step(f_Q[k], omega[k])
        err[k + 1] = h.out("phi_theta")[1] - theta[k + 1]
    rms = math.sqrt(np.mean(err**2))
    assert rms < 1.0 * DEG  # requirement: < ~3 deg RMS
    assert np.abs(err).max() < 3.0 * DEG
    assert abs(err[-1]) < 0.3 * DEG  # back in hover the error decays


def _xy_bias_error_after(armed_at: list[tuple[float, float]], bias, duration: float) -> float:
    """|omega_hat_xy| [rad/s] at rest with a constant x/y gyro bias, the ``armed`` input
    switched at the given (time, value) pairs: what the bias estimate has not yet removed."""
    filt = AttitudeFilter()
    simulator = simulated(filt)
    context = simulator.get_mutable_context()
    filt.GetInputPort("a_m").FixValue(context, [0.0, 0.0, -G])
    filt.GetInputPort("omega_m").FixValue(context, bias)
    for t, armed in armed_at:
        simulator.AdvanceTo(t)
        filt.GetInputPort("armed").FixValue(context, [armed])
    simulator.AdvanceTo(duration)
    return float(np.linalg.norm(filt.GetOutputPort("omega_hat").Eval(context)[:2]))


def test_fast_alignment_lasts_while_resting_before_the_first_take_off():
    """The ground alignment is keyed to the supervisor's arming, not to the clock: resting
    3 s (past the old 1.5 s) the fast gains (double pole at -2/s) remove a 1 deg/s bias;
    armed at 0.5 s (an early take-off) the flight gains (double pole at -0.25/s) remove
    little of it by 3 s; disarmed again (landed) the fast gains do not come back."""
    bias = np.array([1.0, -1.0, 0.0]) * DEG / np.sqrt(2.0)
    resting = _xy_bias_error_after([], bias, 3.0)
    early_take_off = _xy_bias_error_after([(0.5, 1.0)], bias, 3.0)
    landed_again = _xy_bias_error_after([(0.5, 1.0), (1.0, 0.0)], bias, 3.0)
    # hand-computed: (1 + 2t) e^{-2t} of 1 deg/s at t = 3 s is 0.017 deg/s
    assert resting < 0.03 * DEG
    # at the flight gains, ~0.6 deg/s are left (0.5 s of alignment, then 2.5 s at -0.25/s)
    assert early_take_off > 0.3 * DEG
    assert landed_again == pytest.approx(early_take_off, rel=0.05)


def test_ground_alignment_remaining_by_hand():
    """Double root -2 at the default fast gains: (1 + 2t) e^{-2t}; distinct roots -1, -3
    (k_I = 3): (3 e^{-t} - e^{-3t}) / 2; and the simulated filter agrees (the x/y bias
    error left after 1.5 s at rest, from the test above's harness)."""
    params = AttitudeFilterParams()
    assert ground_alignment_remaining(params, 1.5) == pytest.approx(4 * math.exp(-3), rel=1e-9)
    assert ground_alignment_remaining(params, 0.0) == pytest.approx(1.0)
    distinct = AttitudeFilterParams(k_I_alignment=3.0)
    assert ground_alignment_remaining(distinct, 1.5) == pytest.approx((3 * math.exp(-1.5) - math.exp(-4.5)) / 2,
                                                                        rel=1e-9)
    bias = np.array([1.0, 0.0, 0.0]) * DEG
    simulated_left = _xy_bias_error_after([], bias, 1.5) / (1.0 * DEG)
    assert simulated_left == pytest.approx(ground_alignment_remaining(params, 1.5), abs=0.02)


def test_no_direct_feedthrough_and_port_layout():
    filt = AttitudeFilter()
    assert not filt.HasAnyDirectFeedthrough()
    assert [filt.get_input_port(i).get_name() for i in range(4)] == ["a_m", "omega_m", "psi_dot_bias", "armed"]
    names = [filt.get_output_port(i).get_name() for i in range(4)]
    assert names == ["phi_theta", "omega_hat", "quaternion", "nan_events"]
    assert [filt.get_output_port(i).size() for i in range(4)] == [2, 3, 4, 1]


@pytest.mark.parametrize(
    "field, value",
    [("period_s", 0.0), ("k_P", -1.0), ("k_I", -0.1), ("gyro_cutoff_hz", 0.0), ("accel_gate", -1.0)],
)
def test_invalid_params_name_the_field(field, value):
    params = AttitudeFilterParams()
    setattr(params, field, value)
    with pytest.raises(ValueError, match=field):
        AttitudeFilter(params)
