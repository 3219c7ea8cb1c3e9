"""The whole-state error-state filter (systems/error_state_filter.py): propagation and
the relative-pose update against hand-computed values, and the block with delayed,
wrong, stale and missing inputs."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from systems.error_state_filter import (HEALTH, MOTION_SIZE, ErrorStateFilter, ErrorStateFilterParams, ImuSpec,
                                        camera_motion, initial_attitude, motion_jacobian, motion_update,
                                        noise_rates, propagate, with_clone)
from systems.frames import so3_exp, so3_log
from systems.imu_preintegration import GRAVITY

T = 0.002
IMU = ImuSpec(accel_std_mps2=0.2, gyro_std_radps=0.0138, period_s=T)
PARAMS = ErrorStateFilterParams()
Q_RATE = noise_rates(PARAMS, IMU)
#: a forward-looking camera: C's z along Q's x, C's x along Q's y (as the vehicle's)
R_QC = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
p_QC = np.array([0.1, 0.0, 0.02])
LEVEL = np.array([0.0, 0.0, -GRAVITY])


def nominal(p=(0, 0, 0), v=(0, 0, 0), R=np.eye(3), b_a=(0, 0, 0), b_g=(0, 0, 0)) -> np.ndarray:
    return np.concatenate([p, v, np.asarray(R).ravel(), b_a, b_g]).astype(float)


def test_at_rest_the_state_holds_and_the_velocity_variance_grows_by_the_white_noise():
    x, P = nominal(), np.zeros((15, 15))
    accel_only = ImuSpec(accel_std_mps2=0.2, gyro_std_radps=0.0, period_s=T)
    no_walk = ErrorStateFilterParams(accel_bias_walk=1e-300, gyro_bias_walk=1e-300)
    for _ in range(500):
        x, P = propagate(x, P, LEVEL, np.zeros(3), T, noise_rates(no_walk, accel_only))
    assert np.allclose(x[0:6], 0.0, atol=1e-12)
    # 500 samples of white noise 0.2 m/s^2 each: var = 500 (0.2 T)^2 = 8e-5 m^2/s^2
    assert P[3, 3] == pytest.approx(500 * (0.2 * T) ** 2, rel=1e-9)
    # a bias walk: var = walk^2 t
    P = np.zeros((15, 15))
    for _ in range(500):
        _, P = propagate(nominal(), P, LEVEL, np.zeros(3), T, Q_RATE)
    assert P[12, 12] == pytest.approx(PARAMS.gyro_bias_walk ** 2 * 1.0, rel=1e-9)


def test_a_constant_specific_force_and_rate_integrate_by_hand():
    x, P = nominal(b_a=(0.1, 0, 0), b_g=(0, 0, 0.01)), np.eye(15) * 1e-6
    a_m = LEVEL + np.array([0.6, 0.0, 0.0])  # 0.5 m/s^2 forward once the 0.1 bias is removed
    for _ in range(250):
        x, P = propagate(x, P, a_m, np.array([0.0, 0.0, 0.21]), T, Q_RATE)
    # yaw turns at 0.2 rad/s (0.21 - b_g): 0.1 rad in 0.5 s; the forward force turns with it
    R = x[6:15].reshape(3, 3)
    assert so3_log(R) == pytest.approx([0.0, 0.0, 0.1], abs=1e-9)
    # v = int_0^0.5 0.5 (cos 0.2 t, sin 0.2 t) dt = 2.5 (sin 0.1, 1 - cos 0.1)
    assert x[3:6] == pytest.approx([2.5 * np.sin(0.1), 2.5 * (1 - np.cos(0.1)), 0.0], abs=2e-4)
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_the_initial_attitude_reads_roll_and_pitch_from_gravity():
    R = so3_exp([0.0, 0.1, 0.0]) @ so3_exp([0.05, 0.0, 0.0])  # theta 0.1, phi 0.05
    a_m = R.T @ np.array([0.0, 0.0, -GRAVITY])
    assert initial_attitude(a_m) == pytest.approx(R, abs=1e-12)


def test_the_predicted_camera_motion_and_its_jacobian():
    x_r = nominal(p=(1.0, 2.0, -1.0))
    x_k = nominal(p=(1.03, 2.0, -1.0), R=so3_exp([0, 0, 0.02]))
    R_pred, p_pred = camera_motion(x_r, x_k, R_QC, p_QC)
    # the camera moved 3 cm forward (its z) and yawed 0.02 rad: C_r's origin is 3 cm
    # behind C_k, seen from the turned camera
    R_NCk = so3_exp([0, 0, 0.02]) @ R_QC
    p_C = np.array([1.0, 2.0, -1.0]) + p_QC - (np.array([1.03, 2.0, -1.0]) + so3_exp([0, 0, 0.02]) @ p_QC)
    assert p_pred == pytest.approx(R_NCk.T @ p_C, abs=1e-12)
    assert R_pred == pytest.approx(R_NCk.T @ R_QC, abs=1e-12)
    J = motion_jacobian(x_r, x_k, R_pred, p_pred, R_QC, p_QC)
    # y_p = p_meas - R_NCk^T (p_r + R_r p_QC - p_k - R_k p_QC): dy_p/dp_k = R_NCk^T, dy_p/dp_r = -R_NCk^T
    assert J[0:3, 6:9] == pytest.approx(R_NCk.T, abs=1e-6)
    assert J[0:3, 0:3] == pytest.approx(-R_NCk.T, abs=1e-6)
    # R_pred = R_NCk^T R_r Exp(d) R_QC = R_pred Exp(R_QC^T d): a turn of the reference
    # about Q's z is a turn about C's y, and the residual Log(R_pred^T R_meas) moves against it
    assert J[3:6, 5] == pytest.approx(-R_QC.T @ [0, 0, 1], abs=1e-6)


def _pair(v_true: float, v_hat: float):
    """The reference at the origin, the frame 1/30 s later moved by v_true; the
    estimate (velocity v_hat, sigma 0.05 m/s) propagated to the frame with its clone.
    Returns (x_r, x_k, P_aug, R_meas, p_meas)."""
    dt = 1 / 30
    x_r = nominal(v=(v_hat, 0, 0))
    P = np.diag(np.concatenate([np.full(3, 1e-8), np.full(3, 0.05 ** 2), np.full(3, 1e-6),
                                np.full(3, 1e-4), np.full(3, 1e-6)]))
    x_k, P_aug = x_r, with_clone(P)
    for _ in range(10):
        x_k, P_aug = propagate(x_k, P_aug, LEVEL, np.zeros(3), dt / 10, Q_RATE)
    R_meas, p_meas = camera_motion(x_r, nominal(p=(v_true * dt, 0, 0)), R_QC, p_QC)
    return x_r, x_k, P_aug, R_meas, p_meas


def test_an_update_moves_the_estimate_towards_the_measured_motion():
    x_r, x_k, P_aug, R_meas, p_meas = _pair(v_true=0.40, v_hat=0.36)
    x, P, accepted, chi2 = motion_update(x_r, x_k, P_aug, R_meas, p_meas, PARAMS.motion_noise_std(False),
                                         PARAMS.gate_chi2, R_QC, p_QC)
    assert accepted and chi2 > 0
    assert 0.36 < x[3] < 0.40 and x[0] > 0.36 / 30
    assert P[3, 3] < P_aug[3, 3]


def test_a_measurement_beyond_the_gate_is_rejected_and_changes_nothing():
    x_r, x_k, P_aug, R_meas, p_meas = _pair(v_true=2.0, v_hat=0.36)  # 5.5 cm off in one frame
    x, P, accepted, chi2 = motion_update(x_r, x_k, P_aug, R_meas, p_meas, PARAMS.motion_noise_std(False),
                                         PARAMS.gate_chi2, R_QC, p_QC)
    assert not accepted and chi2 > PARAMS.gate_chi2
    assert np.array_equal(x, x_k) and np.array_equal(P, P_aug[:15, :15])


def test_a_depth_only_pair_counts_for_less():
    assert PARAMS.motion_noise_std(True) == pytest.approx(3 * PARAMS.motion_noise_std(False))


@pytest.mark.parametrize("field", ["sigma_translation_m", "gate_chi2", "max_delay_s"])
def test_invalid_parameters_are_named(field):
    for bad in (0.0, float("nan")):
        params = ErrorStateFilterParams(**{field: bad})
        with pytest.raises(ValueError, match=f"error_state_filter.{field}"):
            params.validate()


class _DelayedMotion(LeafSystem):
    """The odometry's ``relative_motion`` of a level vehicle flying along N's x at
    ``speed``: frame k captured at k/30 s and aligned to frame k-1, released
    ``latency_s`` later; frames in ``wrong`` carry a 10 cm error, frames listed in
    ``stale`` are aligned to a reference 0.6 s older."""

    def __init__(self, speed: float, latency_s: float, wrong=(), stale=()):
        super().__init__()
        self.speed, self.latency, self.wrong, self.stale = speed, latency_s, set(wrong), set(stale)
        self.DeclareVectorOutputPort("relative_motion", MOTION_SIZE, self._calc)

    def _calc(self, context, output):
        k = int(np.floor((context.get_time() - self.latency) * 30 + 1e-9))
        if k < 1:
            output.SetFromVector(np.r_[-1.0, -1.0, np.zeros(7)])
            return
        t_k = k / 30
        t_r = t_k - (0.6 if k in self.stale else 1 / 30)
        x_r, x_k = nominal(p=(self.speed * t_r, 0, 0)), nominal(p=(self.speed * t_k, 0, 0))
        R, p = camera_motion(x_r, x_k, R_QC, p_QC)
        if k in self.wrong:
            p = p + np.array([0.1, 0.0, 0.0])
        output.SetFromVector(np.concatenate([[t_r, t_k], p, so3_log(R), [0.0]]))


def _fly(duration: float, latency_s: float = 0.065, a_m=LEVEL, initial_sigma_velocity_mps: float = 0.5,
         **motion):
    """The block on a level IMU at rest in acceleration and the delayed relative poses
    of a 0.4 m/s flight; its initial velocity error (0.4 m/s) inside a wide prior."""
    builder = DiagramBuilder()
    params = ErrorStateFilterParams(initial_sigma_velocity_mps=initial_sigma_velocity_mps)
    block = builder.AddSystem(ErrorStateFilter(params, IMU, R_QC, p_QC))
    accel = builder.AddSystem(ConstantVectorSource(np.asarray(a_m, dtype=float)))
    builder.Connect(accel.get_output_port(), block.GetInputPort("a_m"))
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(3))).get_output_port(),
                    block.GetInputPort("omega_m"))
    source = builder.AddSystem(_DelayedMotion(0.4, latency_s, **motion))
    builder.Connect(source.get_output_port(), block.GetInputPort("relative_motion"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    context = block.GetMyContextFromRoot(simulator.get_context())
    out = {name: block.GetOutputPort(name).Eval(context) for name in ("v_hat", "sigma_v", "health", "biases")}
    return out


def test_delayed_relative_poses_teach_the_velocity_at_their_capture_times():
    out = _fly(2.0)
    assert out["v_hat"] == pytest.approx([0.4, 0.0, 0.0], abs=0.005)
    assert out["sigma_v"][0] < 0.05  # from the prior's 0.5
    since, accepted, rejected, skipped, held, relocks, restarts = out["health"]
    # the last frame released by 2.0 s was captured 65-98 ms before
    assert 0.065 - 1e-6 <= since <= 0.065 + 1 / 30 + 1e-6
    assert accepted >= 55 and rejected == 0 and skipped == 0 and held == 0 and relocks == restarts == 0


def test_a_filter_sure_of_a_wrong_velocity_relocks_after_rejections_in_a_row():
    # 0.4 m/s off with sigma 5 mm/s: every pair is far outside the gate (as after an
    # unsampled touch-down)
    out = _fly(1.0, initial_sigma_velocity_mps=0.005)
    assert out["v_hat"] == pytest.approx([0.4, 0.0, 0.0], abs=0.01)
    _, accepted, rejected, _, _, relocks, _ = out["health"]
    # the third rejection relocks and is accepted then
    assert relocks == 1 and rejected == ErrorStateFilterParams().relock_after_rejections
    assert accepted >= 20


def test_wrong_and_stale_alignments_are_rejected_or_skipped_and_counted():
    out = _fly(2.0, wrong=(30, 40), stale=(50,))
    assert out["v_hat"] == pytest.approx([0.4, 0.0, 0.0], abs=0.005)
    _, _, rejected, skipped, _, relocks, _ = out["health"]
    assert rejected == 2 and skipped == 1 and relocks == 0


@pytest.mark.parametrize("bad", [np.nan, 1e300])
def test_an_implausible_imu_sample_never_starts_the_filter_and_leaves_it_untrusted(bad):
    out = _fly(0.5, a_m=[bad, 0.0, -GRAVITY])
    assert all(np.all(np.isfinite(value)) for key, value in out.items() if key != "sigma_v")
    assert out["sigma_v"][0] == np.inf and np.array_equal(out["v_hat"], np.zeros(3))


class _Switch(LeafSystem):
    """``before`` until ``t_s``, ``after`` from then on."""

    def __init__(self, before, after, t_s: float):
        super().__init__()
        self.values, self.t_s = (np.asarray(before, dtype=float), np.asarray(after, dtype=float)), t_s
        self.DeclareVectorOutputPort("y", 3, lambda c, o: o.SetFromVector(self.values[c.get_time() >= self.t_s]))


def test_implausible_samples_in_flight_are_held_and_counted():
    builder = DiagramBuilder()
    block = builder.AddSystem(ErrorStateFilter(ErrorStateFilterParams(initial_sigma_velocity_mps=0.5),
                                               ImuSpec(0.2, 0.0138, T, accel_range_mps2=2 * GRAVITY), R_QC, p_QC))
    accel = builder.AddSystem(_Switch(LEVEL, [np.nan, 1e300, -GRAVITY], 1.0))
    builder.Connect(accel.get_output_port(), block.GetInputPort("a_m"))
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(3))).get_output_port(),
                    block.GetInputPort("omega_m"))
    builder.Connect(builder.AddSystem(_DelayedMotion(0.4, 0.065)).get_output_port(),
                    block.GetInputPort("relative_motion"))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(1.5)
    context = block.GetMyContextFromRoot(simulator.get_context())
    health = dict(zip(HEALTH, block.GetOutputPort("health").Eval(context)))
    # from 1.0 s every sample is held (the last plausible one: level, at rest in acceleration)
    assert health["imu_held"] == pytest.approx(250, abs=1) and health["restarts"] == 0
    assert block.GetOutputPort("v_hat").Eval(context) == pytest.approx([0.4, 0.0, 0.0], abs=0.01)


def test_the_imu_spec_is_checked():
    with pytest.raises(ValueError, match="period"):
        ImuSpec(0.2, 0.01, 0.0).validate()
    with pytest.raises(ValueError, match="gyro_std_radps"):
        ImuSpec(0.2, -1.0, T).validate()
