"""The bilateral loop with the operator's hand on the omega.6 (paper Secs. III, VI-A):
pushing the handle flies the UAV along alpha; with pan-scanning the yaw swings by
A'_omega A / omega yet the UAV flies straight; the operator feels the UAV lag.
(Camera off and the ideal velocity source, for speed.)"""

import numpy as np
import pytest

from analysis.yaw_loop import fit_sinusoid
from uavdiagram.config import NO_CAMERA, PROFILES, load_scenario
from uavdiagram.run import simulate

PUSH_Q_X = 0.045  # m, intended; the centring spring K_f makes the hand hold ~0.039 m
PUSH = (f"operator.hand_script=[{{t: 0, q: [0, 0, 0]}}, {{t: 4.5, q: [0, 0, 0]}},"
        f" {{t: 5.0, q: [{PUSH_Q_X}, 0, 0]}}]")
BASE = NO_CAMERA + PROFILES["ideal_sensing"] + ("output.recording=false",
        "supervisor.takeoff_time_s=1.5", "operator=!HapticOperator {}", PUSH,
        # nose 45 deg left of +x_W, so that alpha (the camera, 45 deg right) points along +x_W
        "vehicle.initial_position_m=[-4.0, 1.5, 0.0]", "vehicle.initial_yaw_deg=-45")


def _window(signal, t0, t1):
    keep = (signal.t >= t0) & (signal.t <= t1)
    return signal.t[keep], signal.data[keep]


@pytest.fixture(scope="module")
def pan_scanning():
    return simulate(load_scenario(None, BASE + ("duration_s=22",)))


@pytest.fixture(scope="module")
def cue_off():
    """The same flight to 8 s with the cue of eq. 15 off (K = 0): damping and centring only."""
    return simulate(load_scenario(None, BASE + ("duration_s=8", "haptic.feedback.K=[0, 0, 0]")))


@pytest.fixture(scope="module")
def no_pan_scanning():
    return simulate(load_scenario(None, BASE + ("duration_s=10", "reference.generator.pan_scanning=false")))


def test_pushing_forward_flies_along_alpha(no_pan_scanning):
    s = no_pan_scanning.signals
    _, v_r = _window(s["v_r"], 8.0, 10.0)
    _, q = _window(s["q"], 8.0, 10.0)
    k_v = no_pan_scanning.sim.systems["reference_generator"].params.k_v
    # eq. 2 in the loop: the handle's q_x becomes k_v q_x along alpha = alpha_0 (45 deg right)
    np.testing.assert_allclose(np.degrees(np.arctan2(v_r[:, 1], v_r[:, 0])), 45.0, atol=0.5)
    np.testing.assert_allclose(np.linalg.norm(v_r[:, :2], axis=1), k_v * q[:, 0], rtol=0.02)
    _, v = _window(s["true_v_H"], 8.0, 10.0)
    assert np.max(np.abs(v - v_r)) < 0.05, "the UAV flies the handle's command"


@pytest.mark.xdist_group("test_haptic_loop.pan_scanning")
def test_pan_scanning_swings_the_yaw_but_the_uav_flies_straight(pan_scanning):
    s = pan_scanning.signals
    # from the end of the pan's one-period fade-in (supervisor.pan_ramp_s), ~10.5 s
    t, psi = _window(s["true_euler"], 11.0, 22.0)
    amplitude = abs(fit_sinusoid(t, np.unwrap(psi[:, 2]), 1.0))
    params = pan_scanning.sim.systems["reference_generator"].params
    expected = params.A_prime * params.A / params.omega
    assert amplitude == pytest.approx(expected, rel=0.1)
    _, p = _window(s["true_position"], 11.0, 22.0)
    xy = p[:, :2] - p[:, :2].mean(axis=0)
    direction = np.linalg.svd(xy)[2][0]
    along = xy @ direction
    lateral = xy @ np.array([-direction[1], direction[0]])
    assert np.ptp(along) > 5.0
    assert np.max(np.abs(lateral)) < 0.10, f"lateral deviation {np.max(np.abs(lateral)):.3f} m"


@pytest.mark.xdist_group("test_haptic_loop.pan_scanning")
def test_operator_feels_the_uav_lag(pan_scanning, cue_off):
    """While the UAV accelerates after the push (5.0-5.6 s) the handle pushes back harder
    than with the cue off (the centring spring alone gives ~1.6 N: 40 N/m x 0.039 m), and
    the cue's own part, -K (q_x - q_tilde_x) of eq. 15, opposes the push then and has
    faded once the UAV flies what the handle commands (12-18 s)."""
    s = pan_scanning.signals
    _, tau = _window(s["tau_applied"], 5.0, 5.6)
    _, tau_off = _window(cue_off.signals["tau_applied"], 5.0, 5.6)
    _, q = _window(s["q"], 5.0, 5.6)
    assert np.all(q[:, 0] > 0)
    assert np.mean(tau[:, 0]) - np.mean(tau_off[:, 0]) < -1.0, "the cue adds a force opposing the push"
    K_x = pan_scanning.sim.systems["haptic_feedback"].params.K[0]

    def cue_x(t0, t1):
        _, q = _window(s["q"], t0, t1)
        _, q_tilde = _window(s["q_tilde"], t0, t1)
        return -K_x * (q[:, 0] - q_tilde[:, 0])

    accelerating, steady = np.mean(cue_x(5.0, 5.6)), np.mean(cue_x(12.0, 18.0))
    assert accelerating < -1.0
    assert abs(steady) < 0.3 * abs(accelerating), "the lag's cue fades once the UAV keeps up"
    assert pan_scanning.metrics["collisions"] == 0 and pan_scanning.metrics["nan_events"] == 0
