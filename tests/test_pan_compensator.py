"""PanCompensator (paper Sec. VI-B, Fig. 5): band-pass design, frequency lock, tracking of
the pan displacement, loss of the oscillation, bad gyro samples, k_px, parameters.

The block runs in a small Drake diagram fed by a recorded gyro stream: omega_m =
(0, 0, psi_dot) at phi = theta = 0, so the measured yaw rate is psi_dot =
operator rate + A sin(w t + phase) + bias + white noise (seeded). The true pan
displacement is the zero-mean integral of the sinusoid, -(A / w) cos(w t + phase).
"""

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from systems.frames import R_QC, R_z
from systems.pan_compensator import (PanCompensator, PanCompensatorCore, PanCompensatorParams,
                                     bandpass_coefficients,
                                     chain_response, integrator_gain, k_px_from_camera,
                                     notch_coefficients)

DT = 0.002
A = 0.5
DEG = math.pi / 180.0
NOISE = 0.005
K_PX = 500.0
LOG_EVERY = 5  # outputs are logged every 5 updates (100 Hz)


class Playback(LeafSystem):
    """Output rows[k] at t = k DT (held after the last sample)."""

    def __init__(self, rows):
        super().__init__()
        self._rows = np.asarray(rows, dtype=float)
        self.DeclareVectorOutputPort("y", self._rows.shape[1], self._calc)

    def _calc(self, context, output):
        k = min(int(round(context.get_time() / DT)), len(self._rows) - 1)
        output.SetFromVector(self._rows[k])


def gyro_playback(rates):
    """omega_m = (0, 0, rates[k])."""
    rates = np.asarray(rates, dtype=float)
    return Playback(np.column_stack([np.zeros_like(rates), np.zeros_like(rates), rates]))


class Run:
    """Outputs of one simulated run, logged every LOG_EVERY updates.

    Row i of ``psi``, ``omega``, ``locked`` holds the outputs after the update of
    sample ``k[i]`` (time ``t[i]`` = k DT); ``truth`` is the true pan displacement there.
    """

    def __init__(self, rates, truth, params=None, k_px=K_PX, operator=None):
        builder = DiagramBuilder()
        block = builder.AddSystem(PanCompensator(k_px, params))
        gyro = builder.AddSystem(gyro_playback(rates))
        if operator is not None:
            command = builder.AddSystem(Playback(np.asarray(operator, dtype=float)[:, None]))
            builder.Connect(command.get_output_port(), block.GetInputPort("psi_dot_operator"))
        attitude = builder.AddSystem(ConstantVectorSource([0.0, 0.0]))
        builder.Connect(gyro.get_output_port(), block.GetInputPort("omega_m"))
        builder.Connect(attitude.get_output_port(), block.GetInputPort("phi_theta_hat"))
        simulator = Simulator(builder.Build())
        context = block.GetMyContextFromRoot(simulator.get_mutable_context())
        ports = [block.GetOutputPort(name) for name in ("psi_hat_s", "omega_hat", "locked")]
        rows, steps = [], []

        def monitor(root_context):
            # Called at t = (k + 1) DT with the state after the update of sample k.
            k = int(round(root_context.get_time() / DT)) - 1
            if k >= 0 and k % LOG_EVERY == 0:
                steps.append(k)
                rows.append([port.Eval(context)[0] for port in ports])
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
        simulator.AdvanceTo(len(rates) * DT)
        self.block, self.context = block, context
        self.k = np.array(steps)
        self.t = self.k * DT
        self.psi, self.omega, self.locked = np.array(rows).T
        self.truth = np.asarray(truth)[self.k]

    def out(self, name):
        return self.block.GetOutputPort(name).Eval(self.context)[0]

    def window(self, t0, t1=math.inf):
        return (self.t >= t0) & (self.t < t1)

    def lock_time(self, w, tol=0.02):
        """First time from which the block stays locked with |omega_hat / w - 1| < tol."""
        good = (np.abs(self.omega / w - 1.0) < tol) & (self.locked > 0.5)
        if not good[-1]:
            return math.inf
        bad = np.flatnonzero(~good)
        return self.t[bad[-1] + 1] if bad.size else self.t[0]


def pan_signal(duration, w=1.0, amplitude=A, phase=0.3, operator=0.0, bias=0.0, seed=0,
               w_after=None, t_change=1e9, pan_on=(0.0, math.inf)):
    """(measured yaw rates, true pan displacement) for ``duration`` seconds.

    The pan pulsation changes from w to ``w_after`` at ``t_change`` (continuous phase);
    the pan runs only for t in ``pan_on``; ``operator`` may be a constant or an array.
    """
    t = np.arange(int(round(duration / DT))) * DT
    w_after = w if w_after is None else w_after
    angle = phase + np.where(t < t_change, w * t, w * t_change + w_after * (t - t_change))
    pulsation = np.where(t < t_change, w, w_after)
    on = (t >= pan_on[0]) & (t < pan_on[1])
    pan = np.where(on, amplitude * np.sin(angle), 0.0)
    truth = np.where(on, -amplitude / pulsation * np.cos(angle), 0.0)
    noise = NOISE * np.random.default_rng(seed).standard_normal(t.size)
    return operator + pan + bias + noise, truth


@functools.lru_cache(maxsize=None)
def tracking_run(operator=0.0, bias=0.0):
    return Run(*pan_signal(40.0, operator=operator, bias=bias, seed=1))


def test_ports_and_no_direct_feedthrough():
    block = PanCompensator(K_PX)
    inputs = {block.get_input_port(i).get_name(): block.get_input_port(i).size()
              for i in range(block.num_input_ports())}
    outputs = {block.get_output_port(i).get_name(): block.get_output_port(i).size()
               for i in range(block.num_output_ports())}
    assert inputs == {"omega_m": 3, "phi_theta_hat": 2, "psi_dot_operator": 1}
    assert outputs == {"psi_hat_s": 1, "px": 1, "omega_hat": 1, "locked": 1, "bad_samples": 1}
    assert not block.HasAnyDirectFeedthrough()
    context = block.CreateDefaultContext()
    assert block.GetOutputPort("omega_hat").Eval(context)[0] == block.params.omega_initial_radps
    assert block.GetOutputPort("locked").Eval(context)[0] == 0.0


@pytest.mark.parametrize("w0", [0.2, 0.5, 1.0, 2.0, 6.0, 30.0])
def test_discrete_bandpass_unit_gain_zero_phase_at_centre(w0):
    zeta = PanCompensatorParams().zeta
    b0, b1, b2, a1, a2 = bandpass_coefficients(w0, zeta, DT)

    def response(w):  # from the difference equation's coefficients
        z1 = np.exp(-1j * w * DT)
        return (b0 + b1 * z1 + b2 * z1**2) / (1.0 + a1 * z1 + a2 * z1**2)

    assert abs(response(w0)) == pytest.approx(1.0, abs=1e-9)
    assert abs(np.angle(response(w0))) < 1e-8
    assert abs(response(0.0)) < 1e-12
    ratio = 10.0  # analogue |H(j 10 w0)| = 2 zeta 10 / sqrt(99^2 + (20 zeta)^2) = 0.1005
    assert abs(response(ratio * w0)) < 0.11
    assert abs(response(w0 / ratio)) < 0.11
    assert max(abs(np.roots([1.0, a1, a2]))) < 1.0  # stable

    # Time domain: driven at w0, the steady output is the input itself.
    n = int(round((12.0 / (zeta * w0) + 2.0 * math.pi / w0) / DT))  # transient e^-12, 1 period
    u = np.sin(w0 * DT * np.arange(n))
    y = np.zeros(n)
    for k in range(2, n):
        y[k] = b0 * u[k] + b1 * u[k - 1] + b2 * u[k - 2] - a1 * y[k - 1] - a2 * y[k - 2]
    last_period = slice(n - int(2.0 * math.pi / w0 / DT), n)
    assert np.max(np.abs(y[last_period] - u[last_period])) < 1e-4

    # The rest of the chain: notch zero at w0 / unit DC, integrator exact at w0, and the
    # whole chain psi_dot -> psi_hat_s equal to the ideal integral 1 / (j w0).
    n0, n1, n2, m1, m2 = notch_coefficients(w0, PanCompensatorParams().notch_zeta, DT)
    z1 = np.exp(-1j * w0 * DT)
    assert abs(n0 + n1 * z1 + n2 * z1**2) < 1e-9
    assert (n0 + n1 + n2) / (1.0 + m1 + m2) == pytest.approx(1.0, abs=1e-12)
    assert integrator_gain(w0, DT) * (1.0 + z1) / (1.0 - z1) == pytest.approx(1.0 / (1j * w0), rel=1e-9)
    assert chain_response(w0, w0, PanCompensatorParams()) * 1j * w0 == pytest.approx(1.0, abs=1e-8)


def test_chain_tolerates_the_lock_tolerance():
    """A centre 2 % off the pan frequency stays inside the 3 deg / 3 % budget."""
    params = PanCompensatorParams()
    for eps in (-0.02, 0.02):
        w = 1.0 + eps
        c = chain_response(w, 1.0, params) * 1j * w
        assert abs(abs(c) - 1.0) < 0.03
        assert abs(np.angle(c)) < 3.0 * DEG


@pytest.mark.parametrize("w", [0.5, 1.0, 2.0])
def test_frequency_lock_within_three_periods(w):
    period = 2.0 * math.pi / w
    run = Run(*pan_signal(3.0 * period + 0.5, w=w, operator=0.3, bias=0.02, seed=2))
    assert run.lock_time(w) < 3.0 * period
    at_3T = np.flatnonzero(run.t >= 3.0 * period)[0]
    assert run.locked[at_3T] == 1.0
    assert abs(run.omega[at_3T] / w - 1.0) < 0.02


def test_relock_after_frequency_change():
    t_change, w_new = 22.0, 1.5
    period_new = 2.0 * math.pi / w_new
    run = Run(*pan_signal(t_change + 3.0 * period_new + 2.0, w=1.0, w_after=w_new,
                          t_change=t_change, seed=3))
    before = run.window(15.0, t_change)
    assert np.all(np.abs(run.omega[before] - 1.0) < 0.02)
    after = run.window(t_change)
    relock = run.lock_time(w_new) - t_change
    assert relock < 3.0 * period_new
    assert np.all(run.locked[after] == 1.0)  # the oscillation was never lost
    # Retuning does not make psi_hat_s jump: steps stay near the true rate A dt.
    assert np.max(np.abs(np.diff(run.psi))) < 2.0 * A * LOG_EVERY * DT


@pytest.mark.parametrize("operator, bias", [(0.0, 0.0), (0.3, 0.0), (0.0, 0.02), (0.3, 0.02)])
def test_tracks_pan_displacement(operator, bias):
    run = tracking_run(operator, bias)
    converged = run.window(20.0)
    error = run.truth[converged] - run.psi[converged]
    assert np.sqrt(np.mean(error**2)) < 1.5 * DEG
    assert abs(np.mean(error)) < 0.3 * DEG
    # No drift: the last period is no worse than the first converged one.
    for t0 in (20.0, 40.0 - 2.0 * math.pi):
        part = run.window(t0, t0 + 2.0 * math.pi)
        assert abs(np.mean(run.truth[part] - run.psi[part])) < 0.3 * DEG
    assert np.all(run.locked[converged] == 1.0)
    assert run.out("px") == pytest.approx(K_PX * run.out("psi_hat_s"))


def test_operator_rate_step_is_debiased():
    """A 0.3 rad/s step of the operator's rate at 12 s, with bias: converged again."""
    t = np.arange(int(round(40.0 / DT))) * DT
    rates, truth = pan_signal(40.0, operator=np.where(t >= 12.0, 0.3, 0.0), bias=0.02, seed=4)
    run = Run(rates, truth)
    error = run.truth - run.psi
    transient = run.window(12.0, 20.0)
    assert np.max(np.abs(error[transient])) < 20.0 * DEG  # bounded: 2 zeta 0.3 / w0 at most
    settled = run.window(22.0)
    assert np.sqrt(np.mean(error[settled] ** 2)) < 1.5 * DEG
    assert abs(np.mean(error[settled])) < 0.3 * DEG


def test_no_pan_no_lock_then_lock_when_pan_resumes():
    run = Run(*pan_signal(45.0, operator=0.3, bias=0.02, pan_on=(20.0, math.inf), seed=5))
    quiet = run.window(0.0, 20.0)
    assert np.all(run.locked[quiet] == 0.0)
    assert np.max(np.abs(run.psi[quiet])) < 2.0 * DEG
    assert np.all(run.omega[quiet] == PanCompensatorParams().omega_initial_radps)
    assert run.lock_time(1.0) < 20.0 + 3.0 * 2.0 * math.pi


def test_pan_stop_unlocks_and_fades_out():
    period = 2.0 * math.pi
    run = Run(*pan_signal(60.0, operator=0.3, bias=0.02, pan_on=(0.0, 25.0), seed=6))
    assert run.locked[run.window(15.0, 25.0)].min() == 1.0
    # Lost at most 2 estimated periods after the last peak (<= half a period before 25 s).
    lost = run.t[np.flatnonzero(run.locked == 0.0)[-1]]
    first_lost = run.t[run.window(25.0) & (run.locked == 0.0)][0]
    assert lost == run.t[-1] and first_lost < 25.0 + 2.0 * period + 0.1
    tail = run.window(first_lost + 4.0)
    assert np.max(np.abs(run.psi[tail])) < 2.0 * DEG
    assert abs(run.psi[-1]) < 0.05 * DEG
    # Smooth: no step larger than the pan itself could produce.
    assert np.max(np.abs(np.diff(run.psi))) < 2.0 * A * LOG_EVERY * DT


def test_saturated_and_non_finite_gyro_samples():
    rates, truth = pan_signal(30.0, seed=7)
    rates = np.clip(rates, -0.3, 0.3)  # the sinusoid (amplitude 0.5) is clipped
    bad = np.arange(1000, rates.size, 997)
    rates[bad[::3]] = np.nan
    rates[bad[1::3]] = np.inf
    rates[bad[2::3]] = -np.inf
    rates[5000:5010] = 1e6  # a glitch far beyond the gyro range
    run = Run(rates, truth)
    assert np.all(np.isfinite(run.psi)) and np.all(np.isfinite(run.omega))
    assert run.out("bad_samples") == bad.size
    assert np.max(np.abs(run.psi)) < 2.0 * A  # twice the pan amplitude A / w
    assert PanCompensatorParams().omega_min_radps <= run.omega.min()
    assert run.omega.max() <= PanCompensatorParams().omega_max_radps
    assert run.locked[-1] == 1.0 and abs(run.omega[-1] - 1.0) < 0.05


def test_k_px_from_camera():
    width, hfov, tilt = 640.0, 58.0 * DEG, 30.0 * DEG
    # f = 320 / tan(29 deg) = 320 / 0.554309 = 577.295 px; f cos(30 deg) = 499.952 px/rad
    assert k_px_from_camera(width, hfov, tilt) == pytest.approx(499.952, abs=1e-3)
    assert k_px_from_camera(width, hfov, 0.0) == pytest.approx(577.295, abs=1e-3)
    # Pinhole check: yawing the level vehicle by d about the vertical moves the point
    # seen at the image centre of the tilted camera by k_px d pixels (to the left).
    R = R_QC(0.0, tilt)
    d = 1e-5
    p_C = R.T @ R_z(-d) @ (R @ np.array([0.0, 0.0, 3.0]))
    u = width / (2.0 * math.tan(hfov / 2.0)) * p_C[0] / p_C[2]
    assert -u / d == pytest.approx(k_px_from_camera(width, hfov, tilt), rel=1e-4)
    with pytest.raises(ValueError, match="hfov_rad"):
        k_px_from_camera(width, math.nan, tilt)


@pytest.mark.parametrize("field, value", [
    ("period_s", 0.0), ("zeta", -0.3), ("omega_initial_radps", math.nan),
    ("omega_initial_radps", 10.0), ("omega_max_radps", 0.1), ("hysteresis_fraction", 1.5),
    ("n_half_periods", 3), ("n_half_periods", 2.0), ("prefilter_highpass_radps", -1.0),
    ("prefilter_lowpass_radps", 2.0), ("debias_ratio", True), ("rate_limit_radps", math.inf),
])
def test_params_validate_names_the_field(field, value):
    params = PanCompensatorParams(**{field: value})
    with pytest.raises(ValueError, match=field):
        params.validate()
    with pytest.raises(ValueError, match=field):
        PanCompensator(K_PX, params)


def test_defaults_valid_and_bad_k_px_rejected():
    PanCompensatorParams().validate()
    with pytest.raises(ValueError, match="k_px"):
        PanCompensator(math.nan)


def test_yaw_rate_from_tilted_attitude_and_bad_attitude():
    """At phi, theta != 0 the block reads psi_dot through the ZYX Euler kinematics: a
    body rate made of a pure yaw rate gives the same outputs as the level case; a
    non-finite attitude sample counts as bad."""
    phi, theta = 0.2, -0.1
    axis = np.array([-math.sin(theta), math.sin(phi) * math.cos(theta),
                     math.cos(phi) * math.cos(theta)])  # omega_Q per unit psi_dot
    rates, _ = pan_signal(12.0, seed=8)
    results = []
    for attitude, direction in (((0.0, 0.0), np.array([0.0, 0.0, 1.0])), ((phi, theta), axis)):
        block = PanCompensator(K_PX)
        context = block.CreateDefaultContext()
        block.GetInputPort("phi_theta_hat").FixValue(context, list(attitude))
        omega_port = block.GetInputPort("omega_m")
        for rate in rates:
            omega_port.FixValue(context, rate * direction)
            context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
        results.append([block.GetOutputPort(name).Eval(context)[0]
                        for name in ("psi_hat_s", "omega_hat", "locked")])
        block.GetInputPort("phi_theta_hat").FixValue(context, [math.nan, 0.0])
        context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
        assert block.GetOutputPort("bad_samples").Eval(context)[0] == 1.0
    assert results[0][2] == 1.0 and abs(results[0][0]) > 1.0 * DEG
    assert results[1] == pytest.approx(results[0], abs=1e-9)


def _operator_turn(t, rate=0.27, t_on=14.0, t_off=17.0, ramp=1.0):
    """Operator yaw rate: ramps to ``rate`` over ``ramp`` s from t_on, back from t_off."""
    return rate * (np.clip((t - t_on) / ramp, 0.0, 1.0) - np.clip((t - t_off) / ramp, 0.0, 1.0))


_TWO_PEAKS = pytest.mark.xfail(reason="both ramps of the turn shift a peak: the median of "
                               "3 full periods cannot reject two disturbed peaks", strict=True)


@pytest.mark.parametrize("phase", [0.0, pytest.param(1.3, marks=_TWO_PEAKS), 2.6,
                                   pytest.param(4.0, marks=_TWO_PEAKS), 5.2])
def test_gated_start_and_operator_turn(phase):
    """The pan is gated on at 4.5 s at an arbitrary phase (partial first half period)
    and the operator turns at 0.27 rad/s (1 s ramps) in the middle of the lock."""
    t_on, duration = 4.5, 40.0
    t = np.arange(int(round(duration / DT))) * DT
    angle0 = phase - 1.0 * t_on  # sin(w (t - t_on) + phase) from t_on
    rates, truth = pan_signal(duration, phase=angle0, operator=_operator_turn(t), bias=0.02,
                              pan_on=(t_on, math.inf), seed=9)
    run = Run(rates, truth)
    assert run.lock_time(1.0) < t_on + 3.0 * 2.0 * math.pi


def test_operator_command_keeps_a_turn_out_of_the_displacement():
    """The operator's yaw-rate command psi_dot_d (input ``psi_dot_operator``) is taken
    out of the measured rate: a 0.27 rad/s turn that the yaw loop follows with a 0.14 s
    lag barely moves psi_hat_s, while the gyro-only chain is thrown off by it."""
    duration = 40.0
    t = np.arange(int(round(duration / DT))) * DT
    command = _operator_turn(t, t_on=20.0, t_off=23.0)
    flown = np.empty_like(command)  # first-order yaw loop, tau = 0.14 s
    flown[0], a = 0.0, 1.0 - math.exp(-DT / 0.14)
    for k in range(1, len(t)):
        flown[k] = flown[k - 1] + a * (command[k] - flown[k - 1])
    rates, truth = pan_signal(duration, operator=flown, bias=0.02, seed=11)
    turn = (t[::LOG_EVERY] >= 20.0) & (t[::LOG_EVERY] < 30.0)
    errors = {}
    for name, operator in (("gyro only", None), ("with psi_dot_d", command)):
        run = Run(rates, truth, operator=operator)
        errors[name] = np.degrees(np.abs(run.truth - run.psi)[turn[:len(run.t)]].max())
    # measured: 2.7 deg peak with psi_dot_d (the loop lag of the turn), 11.9 deg gyro only
    assert errors["with psi_dot_d"] < 3.5 and errors["gyro only"] > 3 * errors["with psi_dot_d"], errors


def _arena_case():
    from systems.frames import euler_rates_from_omega_Q
    data = np.load(Path(__file__).parent / "data" / "pan_case_arena.npz")
    t, omega_m, phi_theta = data["t"], data["omega_m"].astype(float), data["phi_theta"].astype(float)
    rate = np.array([euler_rates_from_omega_Q(w, a[0], a[1])[2] for w, a in zip(omega_m, phi_theta)])
    return t, rate, data["mode"]


def test_recorded_arena_case_converges_within_three_periods():
    """Closed-loop arena run (100 Hz log, pan at 1 rad/s gated on at FLYING, operator's
    forward push at 6-7 s and turn at 14-18 s, landing at ~24 s), replayed at 500 Hz."""
    t, rate, mode = _arena_case()
    t_fly = t[np.argmax(mode == 2)]
    t_fine = np.arange(int(round(t[-1] / DT)) + 1) * DT
    core = PanCompensatorCore()
    state = core.initial_state()
    omega, locked = [], []
    for r in np.interp(t_fine, t, rate):
        state = core.step(state, r)
        omega.append(state[1])
        locked.append(state[2])
    omega, locked = np.array(omega), np.array(locked)
    good = (np.abs(omega - 1.0) < 0.02) & (locked > 0.5)
    after = t_fine >= t_fly + 3.0 * 2.0 * math.pi
    t_end_flying = t[mode == 2][-1]
    assert np.all(good[after & (t_fine <= t_end_flying)])
    assert np.all(np.abs(omega[after] - 1.0) < 0.02)  # kept after the landing
