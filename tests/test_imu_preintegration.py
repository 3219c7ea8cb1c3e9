"""IMU preintegration (``systems/imu_preintegration.py``): the yaw and the summed
acceleration against hand-computed values, and non-finite samples skipped."""

import math

import numpy as np
import pytest

from systems.frames import v_H_from_v_Q
from systems.imu_preintegration import ImuPreintegration, a_H_from_specific_force

DT = 0.002


def _run(a_m, omega, phi_theta, steps, system=None, context=None):
    system = system or ImuPreintegration(DT)
    context = context or system.CreateDefaultContext()
    for name, value in (("a_m", a_m), ("omega_hat", omega), ("phi_theta_hat", phi_theta)):
        system.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    for _ in range(steps):
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
    return system, context, system.get_output_port().Eval(context).copy()


@pytest.mark.parametrize("phi, theta", [(0.0, 0.0), (0.1, -0.2), (-0.3, 0.25)])
def test_the_acceleration_in_H_is_eq_13_plus_gravity(phi, theta):
    a_m = np.array([0.3, -1.2, -9.5])
    expected = v_H_from_v_Q(a_m, phi, theta) + [0.0, 0.0, 9.81]
    np.testing.assert_allclose(a_H_from_specific_force(a_m, phi, theta), expected, atol=1e-12)


def test_a_level_forward_push_sums_to_a_velocity_change():
    *_, out = _run([0.5, 0.0, -9.81], [0.0, 0.0, 0.0], [0.0, 0.0], 250)  # 0.5 s
    np.testing.assert_allclose(out, [0.0, 0.25, 0.0, 0.0, 0.0, 0.25, 0.0], atol=1e-12)


def test_the_specific_force_in_Q_is_summed_whatever_the_attitude():
    """S sums a_m's x and y in Q (the drag the odometry reads), not rotated into H."""
    *_, out = _run([0.3, -0.2, -9.7], [0.0, 0.0, 0.5], [0.2, -0.1], 500)  # 1 s, tilted, turning
    np.testing.assert_allclose(out[5:7], [0.3, -0.2], atol=1e-12)


def test_a_turn_is_summed_in_the_frame_of_the_start():
    """Yawing at 1 rad/s while pushed forward (along x_H) at 1 m/s^2: psi = t and in H_0
    V = (sin t, 1 - cos t), the Riemann sum of the rotated pushes."""
    n = 500  # 1 s
    *_, out = _run([1.0, 0.0, -9.81], [0.0, 0.0, 1.0], [0.0, 0.0], n)
    psi = np.arange(n) * DT
    assert out[0] == pytest.approx(n * DT)
    np.testing.assert_allclose(out[1:3], [DT * np.sum(np.cos(psi)), DT * np.sum(np.sin(psi))], atol=1e-12)
    np.testing.assert_allclose(out[1:3], [math.sin(1.0), 1 - math.cos(1.0)], atol=2e-3)


@pytest.mark.parametrize("bad", ["a_m", "omega_hat", "phi_theta_hat"])
def test_non_finite_samples_are_skipped_and_counted(bad):
    system, context, before = _run([0.5, 0.0, -9.81], [0.0, 0.0, 0.2], [0.0, 0.0], 10)
    inputs = {"a_m": [0.5, 0.0, -9.81], "omega_hat": [0.0, 0.0, 0.2], "phi_theta_hat": [0.0, 0.0]}
    inputs[bad] = [math.nan] * len(inputs[bad])
    *_, out = _run(inputs["a_m"], inputs["omega_hat"], inputs["phi_theta_hat"], 5, system, context)
    np.testing.assert_array_equal(out[:4], before[:4])
    np.testing.assert_array_equal(out[5:7], before[5:7])
    assert out[4] == 5.0


def test_a_non_positive_period_is_refused():
    with pytest.raises(ValueError, match="period_s"):
        ImuPreintegration(0.0)
