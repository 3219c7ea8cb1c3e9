"""Take-off / landing supervisor (paper, end of Sec. III), driven alone step by step.

v_hat is ^H v_hat_Q in NED: climbing is negative z.
"""

import math

import numpy as np
import pytest

from systems.flight_supervisor import FlightMode, FlightSupervisor, SupervisorParams
from systems.velocity_tracker import FAILSAFE_HOLD, FAILSAFE_LEVEL, FAILSAFE_NONE

V_CMD, PSI_DOT_CMD = [0.4, -0.2, 0.1], 0.3


class Rig:
    """The supervisor with fixed inputs, advanced one period at a time (t_k = k dt)."""

    def __init__(self, params):
        self.sys = FlightSupervisor(params)
        self.context = self.sys.CreateDefaultContext()
        self.dt = params.period_s
        self.k = 0
        self.sys.GetInputPort("v_command").FixValue(self.context, V_CMD)
        self.sys.GetInputPort("psi_dot_command").FixValue(self.context, [PSI_DOT_CMD])
        self.sigma_v = 0.015  # a trusted estimate

    def step(self, v_hat_z):
        """One update at t_k with v_hat = (0, 0, v_hat_z) and sigma_v = ``self.sigma_v``;
        returns the outputs after it."""
        self.context.SetTime(self.k * self.dt)
        self.sys.GetInputPort("v_hat").FixValue(self.context, [0.0, 0.0, v_hat_z])
        self.sys.GetInputPort("sigma_v").FixValue(self.context, [self.sigma_v])
        self.context.SetDiscreteState(self.sys.EvalUniquePeriodicDiscreteUpdate(self.context))
        self.k += 1
        return self.outputs()

    def outputs(self):
        port = self.sys.GetOutputPort
        return (FlightMode(int(port("mode").Eval(self.context)[0])), port("v_r").Eval(self.context).copy(),
                port("psi_dot_r").Eval(self.context)[0], port("enable").Eval(self.context)[0])

    def step_until(self, mode, v_hat_z, max_steps=10000):
        """Steps until the mode output equals ``mode``; returns the number of steps."""
        for n in range(1, max_steps + 1):
            if self.step(v_hat_z)[0] == mode:
                return n
        raise AssertionError(f"{mode.name} not reached in {max_steps} steps")


def test_on_ground_until_takeoff_time():
    """Default take-off at 2 s (paper Sec. VII): disarmed, zero reference before it."""
    rig = Rig(SupervisorParams())
    assert rig.outputs() == (FlightMode.ON_GROUND, pytest.approx([0, 0, 0]), 0.0, 0.0)
    for _ in range(1000):  # t = 0 .. 1.998 s
        mode, v_r, psi_dot_r, enable = rig.step(0.0)
        assert (mode, enable, psi_dot_r) == (FlightMode.ON_GROUND, 0.0, 0.0)
        np.testing.assert_array_equal(v_r, [0, 0, 0])
    mode, v_r, psi_dot_r, enable = rig.step(0.0)  # t = 2.0 s
    assert (mode, enable, psi_dot_r) == (FlightMode.TAKEOFF, 1.0, 0.0)
    np.testing.assert_allclose(v_r, [0, 0, -0.5])  # takeoff_speed_mps, up = -z


def test_takeoff_climbs_slows_near_target_and_hands_over_after_hand_computed_steps():
    """Climb estimate -0.3 m/s, dt = 2 ms: 0.6 mm per step. The take-off ends 2 cm short
    of takeoff_height_m - ground_clearance_m = 0.88 m, i.e. at 0.86 m: ceil(0.86 / 0.0006)
    = 1434 integrating steps after the step that entered TAKEOFF. The command is
    -min(0.5, max(0.05, 0.88 - h)): -0.5 at first, -0.28 at h = 0.6 m, -0.05 at the end."""
    rig = Rig(SupervisorParams(takeoff_time_s=0.0))
    mode, v_r, _, _ = rig.step(-0.3)
    assert mode == FlightMode.TAKEOFF
    np.testing.assert_allclose(v_r, [0, 0, -0.5])
    for n in range(1, 1434):
        mode, v_r, psi_dot_r, enable = rig.step(-0.3)
        assert (mode, psi_dot_r, enable) == (FlightMode.TAKEOFF, 0.0, 1.0), n
        if n == 100:
            np.testing.assert_allclose(v_r, [0, 0, -0.5])
        if n == 1000:  # h = 0.6 m
            np.testing.assert_allclose(v_r, [0, 0, -0.28], atol=1e-9)
    np.testing.assert_allclose(v_r, [0, 0, -0.05])  # h = 0.8598 m: floor of the climb
    mode, v_r, psi_dot_r, enable = rig.step(-0.3)
    assert (mode, enable) == (FlightMode.FLYING, 1.0)
    np.testing.assert_allclose(v_r, V_CMD)
    assert psi_dot_r == pytest.approx(PSI_DOT_CMD)


def test_takeoff_height_integrates_the_estimate_not_the_command():
    """Climbing at half the estimated speed (-0.15 m/s) takes twice the steps: 2867."""
    rig = Rig(SupervisorParams(takeoff_time_s=0.0))
    rig.step(-0.15)
    assert rig.step_until(FlightMode.FLYING, -0.15) == 2867  # ceil(0.86 / 0.0003)


def test_nan_estimate_during_takeoff_adds_no_height():
    """NaN samples keep the machine in TAKEOFF with a finite command and do not count
    as climb: the hand-over still needs 1434 finite steps at -0.3 m/s."""
    rig = Rig(SupervisorParams(takeoff_time_s=0.0))
    rig.step(-0.3)
    for _ in range(300):
        mode, v_r, _, enable = rig.step(math.nan)
        assert (mode, enable) == (FlightMode.TAKEOFF, 1.0)
        np.testing.assert_allclose(v_r, [0, 0, -0.5])
    assert rig.step_until(FlightMode.FLYING, -0.3) == 1434


# Landing timing with dt = 3 ms so that no threshold is a whole number of periods.
LANDING = dict(period_s=0.003, takeoff_time_s=0.0, landing_time_s=6.0)


def flying_rig(**overrides):
    """A rig that has taken off (climb estimate -0.5 m/s) and hovers until landing_time_s."""
    rig = Rig(SupervisorParams(**{**LANDING, **overrides}))
    rig.step(-0.5)
    rig.step_until(FlightMode.FLYING, -0.5)
    return rig


def test_flying_passes_the_operator_command_until_landing_time():
    rig = flying_rig()
    while rig.k * rig.dt < 6.0 - 1e-9:
        mode, v_r, psi_dot_r, enable = rig.step(0.0)
        assert (mode, enable) == (FlightMode.FLYING, 1.0)
        np.testing.assert_allclose(v_r, V_CMD)
        assert psi_dot_r == pytest.approx(PSI_DOT_CMD)
    mode, v_r, psi_dot_r, enable = rig.step(0.0)  # t_k = 6.0 s (k = 2000)
    assert (mode, psi_dot_r, enable) == (FlightMode.LANDING, 0.0, 1.0)
    np.testing.assert_allclose(v_r, [0, 0, 0.3])  # landing_speed_mps, down = +z


def test_touchdown_not_declared_before_one_second_in_landing():
    """Estimate already at rest when LANDING starts: a step counts as stopped once more
    than 1 s has passed in LANDING (time in mode (j-1) dt > 1 s -> step j = 335), and
    touch-down needs 0.5 s = ceil(0.5 / 0.003) = 167 stopped steps: LANDED at step 501."""
    rig = flying_rig(touchdown_margin_s=100.0)  # the detector alone
    rig.step_until(FlightMode.LANDING, 0.0)
    for j in range(1, 501):
        mode, v_r, _, enable = rig.step(0.0)
        assert (mode, enable) == (FlightMode.LANDING, 1.0), j
        np.testing.assert_allclose(v_r, [0, 0, 0.3])
    mode, v_r, psi_dot_r, enable = rig.step(0.0)
    assert (mode, enable, psi_dot_r) == (FlightMode.LANDED, 0.0, 0.0)
    np.testing.assert_array_equal(v_r, [0, 0, 0])


def test_touchdown_needs_touchdown_time_of_continuous_rest():
    """Descending at 0.3 m/s for 2 s, then |v_hat_z| = 0.04 < 0.05 m/s: LANDED after
    167 quiet steps; one sample at 0.06 m/s restarts the count. LANDED is final."""
    rig = flying_rig(touchdown_margin_s=100.0)  # the detector alone
    rig.step_until(FlightMode.LANDING, 0.0)
    for _ in range(667):
        assert rig.step(0.3)[0] == FlightMode.LANDING
    for _ in range(100):
        assert rig.step(-0.04)[0] == FlightMode.LANDING
    assert rig.step(0.06)[0] == FlightMode.LANDING
    assert rig.step_until(FlightMode.LANDED, 0.04) == 167
    for _ in range(100):
        mode, v_r, _, enable = rig.step(0.5)
        assert (mode, enable) == (FlightMode.LANDED, 0.0)
        np.testing.assert_array_equal(v_r, [0, 0, 0])


@pytest.mark.parametrize("level", [False, True])
def test_nan_estimate_during_landing_is_not_a_touchdown(level):
    """A lost estimate is no evidence of rest: 2 s of NaN while descending must neither
    declare touch-down (which would disarm in the air) nor stall the later detection; the
    landing goes on while the estimate is untrusted, the tracker braking on the
    IMU-propagated estimate as in HOLD (or, with failsafe_landing_level, level)."""
    rig = flying_rig(touchdown_margin_s=100.0, failsafe_landing_level=level)  # the detector alone
    rig.step_until(FlightMode.LANDING, 0.0)
    for _ in range(400):
        rig.step(0.3)
        assert _failsafe_outputs(rig)[:2] == (0.0, FAILSAFE_NONE)
    for _ in range(667):
        mode, v_r, _, enable = rig.step(math.nan)
        assert (mode, enable) == (FlightMode.LANDING, 1.0)
        np.testing.assert_allclose(v_r, [0, 0, 0.3])
        assert _failsafe_outputs(rig)[:2] == (0.0, FAILSAFE_LEVEL if level else FAILSAFE_HOLD)
    assert rig.step_until(FlightMode.LANDED, 0.0) == 167


def test_no_landing_without_landing_time():
    rig = Rig(SupervisorParams(period_s=0.01, takeoff_time_s=0.0))
    rig.step(-0.5)
    rig.step_until(FlightMode.FLYING, -0.5)
    for _ in range(3000):  # 30 s
        assert rig.step(0.0)[0] == FlightMode.FLYING


@pytest.mark.parametrize("field, value", [
    ("takeoff_height_m", 0.1),  # below ground_clearance_m = 0.12
    ("takeoff_speed_mps", 0.0),
    ("landing_time_s", 1.0),  # before takeoff_time_s = 2
    ("period_s", 0.0),
    ("landing_speed_mps", -0.3),
    ("touchdown_speed_mps", 0.0),
    ("touchdown_time_s", 0.0),  # would declare touch-down on entering LANDING
    ("max_velocity_sigma_mps", 0.0),
    ("max_velocity_sigma_mps", math.nan),
    ("resume_after_s", -1.0),
    ("hold_timeout_s", math.inf),
    ("failsafe_landing_speed_mps", 0.0),
    ("touchdown_margin_s", -1.0),
])
def test_invalid_params_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FlightSupervisor(SupervisorParams(**{field: value}))


@pytest.mark.parametrize("ramp_s", [0.0, 0.6])
def test_pan_gate_ramps_up_after_the_takeoff_and_drops_when_landing(ramp_s):
    """dt = 3 ms: the gate is 0 before FLYING, then (time in FLYING) / pan_ramp_s up to 1
    (with 0: 1 at once), and 0 again in LANDING."""
    rig = flying_rig(pan_ramp_s=ramp_s)
    gate = rig.sys.GetOutputPort("pan_gate")
    assert gate.Eval(rig.context)[0] == (1.0 if ramp_s == 0 else 0.0)  # the first FLYING step
    for j in range(1, 300):
        rig.step(0.0)
        expected = 1.0 if ramp_s == 0 else min(1.0, j * 0.003 / ramp_s)
        assert gate.Eval(rig.context)[0] == pytest.approx(expected, abs=1e-12), j
    rig.step_until(FlightMode.LANDING, 0.0)
    assert gate.Eval(rig.context)[0] == 0.0


def test_negative_pan_ramp_is_refused():
    with pytest.raises(ValueError, match="supervisor.pan_ramp_s"):
        SupervisorParams(pan_ramp_s=-1.0).validate()


@pytest.mark.parametrize("phase", [0.0, 1.0, 2.5, 4.0])
def test_a_one_period_pan_ramp_starts_the_swing_centred_on_the_takeoff_yaw(phase):
    """psi = integral of pan_gate * A sin(omega t + phase) (a yaw that follows eq. 4
    exactly): after a ramp over one period 2 pi / omega the swing's centre (its mean over
    a period) is the take-off yaw, 0; with a step it is off by (A / omega) cos(...)."""
    A, omega = 0.5, 1.0
    centres = {}
    for ramp in (2 * np.pi / omega, 0.0):
        rig = flying_rig(pan_ramp_s=ramp, landing_time_s=None)
        t_start = rig.k * rig.dt
        gate = rig.sys.GetOutputPort("pan_gate")
        psi, history = 0.0, []
        for _ in range(int(4 * np.pi / omega / rig.dt)):  # the ramp, then one full period
            t = rig.k * rig.dt
            psi += rig.dt * gate.Eval(rig.context)[0] * A * np.sin(omega * t + phase)
            history.append(psi)
            rig.step(0.0)
        centres[ramp] = np.mean(history[len(history) // 2:])
    assert abs(centres[2 * np.pi]) < 0.003  # rad, the Euler sum's step error
    assert centres[0.0] == pytest.approx(A / omega * np.cos(omega * t_start + phase), abs=0.003)


def _failsafe_outputs(rig):
    """(failsafe, tracker_failsafe, pan_gate)."""
    port = rig.sys.GetOutputPort
    return tuple(port(name).Eval(rig.context)[0] for name in ("failsafe", "tracker_failsafe", "pan_gate"))


def test_an_untrusted_estimate_holds_and_a_trusted_one_resumes():
    """sigma_v above max_velocity_sigma_mps (0.05): HOLD at once (zero reference, no
    yaw rate, no pan, armed, the tracker's FAILSAFE_HOLD); back to FLYING after
    resume_after_s = 0.3 s = ceil(0.3 / 0.003) = 100 trusted steps."""
    rig = flying_rig()
    rig.sigma_v = 0.051
    mode, v_r, psi_dot_r, enable = rig.step(0.0)
    assert (mode, psi_dot_r, enable) == (FlightMode.HOLD, 0.0, 1.0)
    np.testing.assert_array_equal(v_r, [0, 0, 0])
    assert _failsafe_outputs(rig) == (1.0, FAILSAFE_HOLD, 0.0)
    for _ in range(200):
        assert rig.step(0.0)[0] == FlightMode.HOLD
    rig.sigma_v = 0.05
    assert rig.step_until(FlightMode.FLYING, 0.0) == 100
    mode, v_r, psi_dot_r, _ = rig.outputs()
    np.testing.assert_allclose(v_r, V_CMD)
    assert _failsafe_outputs(rig)[:2] == (0.0, FAILSAFE_NONE)


@pytest.mark.parametrize("level", [False, True])
def test_a_hold_that_lasts_lands_slowly(level):
    """hold_timeout_s = 3 s = 1000 steps of 3 ms in HOLD, then FAILSAFE_LANDING at 0.2
    m/s (the tracker braking as in HOLD, or level), until the touch-down as in LANDING;
    LANDED disarms."""
    rig = flying_rig(landing_time_s=None, failsafe_landing_level=level)
    rig.sigma_v = 1.0
    assert rig.step(0.0)[0] == FlightMode.HOLD
    assert rig.step_until(FlightMode.FAILSAFE_LANDING, 0.0) == 1001
    mode, v_r, psi_dot_r, enable = rig.outputs()
    np.testing.assert_allclose(v_r, [0, 0, 0.2])
    assert (psi_dot_r, enable) == (0.0, 1.0)
    assert _failsafe_outputs(rig) == (2.0, FAILSAFE_LEVEL if level else FAILSAFE_HOLD, 0.0)
    for _ in range(400):  # 1.2 s: rest counts from 1 s in the mode on
        assert rig.step(0.2)[0] == FlightMode.FAILSAFE_LANDING
    assert rig.step_until(FlightMode.LANDED, 0.0) == 167
    assert rig.outputs()[3] == 0.0


def test_a_failsafe_landing_gives_the_vehicle_back_when_the_estimate_returns():
    rig = flying_rig(landing_time_s=None, hold_timeout_s=0.3)
    rig.sigma_v = 1.0
    rig.step_until(FlightMode.FAILSAFE_LANDING, 0.0)
    for _ in range(200):
        assert rig.step(0.2)[0] == FlightMode.FAILSAFE_LANDING
    rig.sigma_v = 0.015
    assert rig.step_until(FlightMode.FLYING, 0.2) == 100  # resume_after_s
    # the failsafe descended 0.2 m/s for 300 steps of 3 ms: climb back 0.18 m, at the
    # take-off's speed law (1/s times what remains), on top of the operator's x, y
    np.testing.assert_allclose(rig.outputs()[1], [V_CMD[0], V_CMD[1], -0.18], atol=1e-9)
    steps = 0
    while rig.outputs()[1][2] < 0.0:
        rig.step(rig.outputs()[1][2])
        steps += 1
    # at 1/s times what remains down to 0.05 m/s, then 0.05 m/s to within 0.02 m
    expected_s = math.log(0.18 / 0.05) + (0.05 - 0.02) / 0.05
    assert steps * rig.dt == pytest.approx(expected_s, rel=0.02)
    np.testing.assert_allclose(rig.outputs()[1], V_CMD)


@pytest.mark.parametrize("resume_height", [True, False])
def test_a_hold_resumes_without_a_climb_and_the_climb_can_be_off(resume_height):
    """A HOLD commands no descent: back in FLYING there is nothing to climb. With
    resume_height off, a failsafe landing's descent is not climbed back either."""
    rig = flying_rig(landing_time_s=None, hold_timeout_s=0.3, resume_height=resume_height)
    rig.sigma_v = 1.0
    rig.step(0.0)
    rig.sigma_v = 0.015
    assert rig.step_until(FlightMode.FLYING, 0.0) == 100
    np.testing.assert_allclose(rig.outputs()[1], V_CMD)
    if not resume_height:
        rig.sigma_v = 1.0
        rig.step_until(FlightMode.FAILSAFE_LANDING, 0.0)
        for _ in range(200):
            rig.step(0.2)
        rig.sigma_v = 0.015
        rig.step_until(FlightMode.FLYING, 0.2)
        np.testing.assert_allclose(rig.outputs()[1], V_CMD)


def test_a_nan_estimate_holds_and_landing_time_in_hold_lands():
    rig = flying_rig(hold_timeout_s=10.0)
    assert rig.step(math.nan)[0] == FlightMode.HOLD
    while rig.k * rig.dt < 6.0 - 1e-9:
        assert rig.step(math.nan)[0] == FlightMode.HOLD
    assert rig.step(math.nan)[0] == FlightMode.FAILSAFE_LANDING


def test_no_failsafe_when_the_threshold_is_null():
    rig = flying_rig(max_velocity_sigma_mps=None)
    rig.sigma_v = 10.0
    for _ in range(500):
        assert rig.step(0.0)[0] == FlightMode.FLYING


def test_a_landing_ends_when_the_commanded_descent_is_past_the_floor():
    """The estimate may miss the touch-down: with a vertical estimate stuck at the
    commanded 0.2 m/s, LANDED once the commanded height, the 0.86 m gained in the
    take-off (1.0 - 0.12 - 0.02 tolerance, to one climb step of 1.5 mm) less 0.2 m/s
    times the time, is 1 s of descent (0.2 m) below the floor: after
    (0.86 + 0.2) / (0.2 * 0.003) = 1767 steps (HOLD commands no climb or descent)."""
    rig = flying_rig(landing_time_s=None, hold_timeout_s=0.3)
    rig.sigma_v = 1.0
    rig.step_until(FlightMode.FAILSAFE_LANDING, 0.0)
    assert 1767 <= rig.step_until(FlightMode.LANDED, 0.2) <= 1770
