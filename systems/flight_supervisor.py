"""Take-off and landing supervisor (paper, end of Sec. III).

The paper integrates "autonomous take off and landing subroutines" without
describing them. This block sequences the flight:

    ON_GROUND --(takeoff_time_s)--> TAKEOFF --(height reached)--> FLYING
    FLYING --(landing_time_s)--> LANDING --(touch-down detected)--> LANDED

and, beyond the paper, acts on the health of the velocity estimate (a flight stack's
failsafe, e.g. PX4's fall-back from velocity control to landing when its estimate is
lost). The estimate is untrusted when its 1-sigma error ``sigma_v`` exceeds
``max_velocity_sigma_mps`` or it is not finite:

    FLYING --(untrusted)--> HOLD --(trusted for resume_after_s)--> FLYING
    HOLD --(hold_timeout_s, or landing_time_s)--> FAILSAFE_LANDING --(touch-down)--> LANDED
    FAILSAFE_LANDING --(trusted for resume_after_s)--> FLYING (climbing back to the height
                                                            at which HOLD began)

HOLD: zero velocity reference, no yaw-rate command, no pan, the tracker's velocity
integrators frozen (``failsafe`` = FAILSAFE_HOLD): the tracker brakes on the
IMU-propagated estimate. FAILSAFE_LANDING: a slow descent, braking likewise (or, with
``failsafe_landing_level``, the horizontal velocity loop off and the attitude held level:
``failsafe`` = FAILSAFE_LEVEL); when the estimate is trusted again before the touch-down
the operator gets the vehicle back (a blind landing would land on whatever is below, e.g.
a desk). Level is what a flight stack does without a velocity estimate; braking is the
default because the IMU-propagated estimate, bias-corrected from the odometry, drifts
less than the level attitude does (the attitude estimate's tilt error times g), and
keeps braking once the odometry is back (measured: ``analysis/fault_table.py``, README).
A scheduled LANDING goes on when the estimate is lost (close to the floor the camera
often is), the tracker braking on the IMU-propagated estimate while it is untrusted, as in
FAILSAFE_LANDING (``failsafe_landing_level`` holds it level in both instead): in the
office's landing 0.47 m from an obstacle with the odometry failing, level drifted 0.2 m/s into
it, braking 0.07 m/s (``analysis/fault_table.py``). Either landing also ends once the commanded
height (the height gained in the take-off plus every commanded climb and descent since)
is ``touchdown_margin_s`` of descent below the floor: an estimate on the IMU alone may
miss the touch-down. Take-off is not guarded: it integrates the vertical estimate for a
few seconds before any of this applies.

With no altitude sensor onboard, the height gained during take-off is the integral
of the estimated vertical velocity (valid for the few seconds of a take-off, Sec. III);
touch-down is declared when, while descending is commanded, the estimated vertical
speed has stayed near zero for a while (the floor stopped the vehicle). In FLYING the
operator's reference passes through; otherwise the supervisor overrides it.
"""


from dataclasses import dataclass
from enum import IntEnum
from typing import Optional

import math

from pydrake.systems.framework import LeafSystem

from systems.velocity_tracker import FAILSAFE_HOLD, FAILSAFE_LEVEL, FAILSAFE_NONE


class FlightMode(IntEnum):
    ON_GROUND = 0
    TAKEOFF = 1
    FLYING = 2
    LANDING = 3
    LANDED = 4
    HOLD = 5
    FAILSAFE_LANDING = 6


#: modes in which the vehicle is in the air under the supervisor's control
AIRBORNE_MODES = (FlightMode.TAKEOFF, FlightMode.FLYING, FlightMode.LANDING, FlightMode.HOLD,
                  FlightMode.FAILSAFE_LANDING)


@dataclass
class SupervisorParams:
    """Timing and speeds of the take-off and landing subroutines."""

    period_s: float = 0.002
    """Update period [s] (the tracker's rate, so the reference is not delayed further)."""
    takeoff_time_s: float = 2.0
    """Time at which the take-off starts [s] (paper Sec. VII: 2 s)."""
    takeoff_height_m: float = 1.0
    """Height of O_Q above the floor at which the operator takes over [m]."""
    ground_clearance_m: float = 0.12
    """Height of O_Q above the floor when the vehicle rests on its feet [m]."""
    takeoff_speed_mps: float = 0.5
    """Climb speed during take-off [m/s]."""
    landing_time_s: Optional[float] = None
    """Time at which the landing starts [s]; None: no landing."""
    landing_speed_mps: float = 0.3
    """Descent speed during landing [m/s]."""
    touchdown_speed_mps: float = 0.05
    """Estimated vertical speed below which the vehicle counts as stopped [m/s]."""
    touchdown_time_s: float = 0.5
    """How long it must stay stopped to declare touch-down [s]."""
    pan_ramp_s: Optional[float] = None
    """The ``pan_gate`` output rises linearly from 0 to 1 over this time after the
    take-off ends [s] (0 or None: a step; the diagram sets None to one pan period,
    2 pi / omega). A step starts the pan-scanning (eq. 4) at full amplitude and an
    arbitrary phase: the swing's centre lands up to A / omega (29 deg) off the take-off
    yaw, and the haptic yaw cue (eq. 17, which expects the steady swing) kicks the
    handle with ~4.5 N while the yaw loop catches up. A linear ramp over a whole
    period leaves the centre at the take-off yaw for any phase: with T = 2 pi / omega,
    the yaw gathered during the ramp, -(A / omega) cos(omega t_0), cancels the offset
    +(A / omega) cos(omega t_0) of the steady swing that follows."""

    max_velocity_sigma_mps: Optional[float] = 0.05
    """HOLD when the velocity estimate's 1-sigma error exceeds this [m/s] (None: no
    failsafe). With the odometry's defaults it is reached ~1 s after the last trusted
    frame; a short outage is flown through on the IMU-propagated estimate."""
    resume_after_s: float = 0.3
    """HOLD returns to FLYING once the estimate has been trusted this long [s]."""
    hold_timeout_s: float = 3.0
    """FAILSAFE_LANDING after this long in HOLD [s]."""
    failsafe_landing_speed_mps: float = 0.2
    """Descent speed of the failsafe landing [m/s]."""
    touchdown_margin_s: float = 1.0
    """A landing ends (LANDED, disarmed) at the latest this long after the commanded
    height, the height gained in the take-off plus every commanded climb and descent
    since, has reached the floor [s]: an estimate on the IMU alone may miss the
    touch-down (the impact saturates the accelerometer), and the vehicle must not push
    on the floor, or bounce off it, on a drifting estimate."""
    failsafe_landing_level: bool = False
    """A landing without a trusted estimate (FAILSAFE_LANDING, or LANDING while the
    estimate is untrusted) with the horizontal velocity loop off, the attitude held level
    (True), or still braking on the IMU-propagated estimate as in HOLD (False)."""
    resume_height: bool = True
    """Back in FLYING after a failsafe, climb back to the commanded height at which HOLD
    began (as the take-off climbs, on top of the operator's command): the operator gets
    the vehicle back where the estimate was lost, not where the failsafe landing left it."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        if self.max_velocity_sigma_mps is not None and not (
                math.isfinite(self.max_velocity_sigma_mps) and self.max_velocity_sigma_mps > 0):
            raise ValueError("supervisor.max_velocity_sigma_mps must be positive (or null: no "
                             f"failsafe), got {self.max_velocity_sigma_mps!r}")
        for name in ("resume_after_s", "hold_timeout_s", "failsafe_landing_speed_mps",
                     "touchdown_margin_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"supervisor.{name} must be positive, got {getattr(self, name)!r}")
        if not (math.isfinite(self.takeoff_time_s) and self.takeoff_time_s >= 0):
            raise ValueError(f"supervisor.takeoff_time_s must be finite and >= 0, got {self.takeoff_time_s!r}")
        if self.takeoff_height_m <= self.ground_clearance_m:
            raise ValueError("supervisor.takeoff_height_m must exceed ground_clearance_m")
        for name in ("period_s", "takeoff_speed_mps", "landing_speed_mps", "touchdown_speed_mps",
                     "touchdown_time_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"supervisor.{name} must be positive")
        if self.pan_ramp_s is not None and not self.pan_ramp_s >= 0:
            raise ValueError(f"supervisor.pan_ramp_s must be >= 0, got {self.pan_ramp_s!r}")
        if self.landing_time_s is not None and self.landing_time_s <= self.takeoff_time_s:
            raise ValueError("supervisor.landing_time_s must come after takeoff_time_s")


#: slowest climb at the end of a take-off [m/s]
_MIN_CLIMB_MPS = 0.05
#: the take-off ends this close to the target height [m]
_TAKEOFF_TOLERANCE_M = 0.02

#: the ``failsafe`` output (what the operator's cues show) in the failsafe modes
_OPERATOR_FAILSAFE = {FlightMode.HOLD: 1.0, FlightMode.FAILSAFE_LANDING: 2.0}

# state: mode, height above the resting height [m] (gained in the take-off, then commanded),
# time spent stopped while landing [s], time in mode [s], time the velocity estimate has
# been trusted in a row [s], height to climb back to after a failsafe [m] (-inf: none)
_MODE, _HEIGHT, _STOPPED, _IN_MODE, _TRUSTED, _RESUME_HEIGHT = range(6)


class FlightSupervisor(LeafSystem):
    """Mode sequencer that overrides the operator's reference outside FLYING.

    .. pydrake_system::

        name: FlightSupervisor
        input_ports:
        - v_command
        - psi_dot_command
        - v_hat
        - sigma_v
        output_ports:
        - v_r
        - psi_dot_r
        - enable
        - mode
        - flying
        - pan_gate
        - failsafe
        - tracker_failsafe

    ``v_command``/``psi_dot_command``: the operator's (or reference generator's)
    ^H v and psi_dot; ``v_hat``: ^H v_hat_Q; ``sigma_v``: its 1-sigma error [m/s] (the
    velocity source's health). ``enable`` arms the tracker; ``mode`` is a
    :class:`FlightMode`; ``flying`` is 1 in FLYING; ``pan_gate`` ramps from 0 to 1 over
    ``pan_ramp_s`` in FLYING and is 0 otherwise (it gates the pan-scanning, which the
    vehicle only flies then); ``failsafe``: what the operator is told (0, 1 in HOLD, 2 in
    FAILSAFE_LANDING); ``tracker_failsafe``: the tracker's ``failsafe`` input
    (FAILSAFE_NONE, FAILSAFE_HOLD or FAILSAFE_LEVEL). All outputs are sampled in the
    update (no feedthrough).
    """

    def __init__(self, params: SupervisorParams):
        super().__init__()
        params.validate()
        self.params = params
        self._v_cmd = self.DeclareVectorInputPort("v_command", 3)
        self._psi_dot_cmd = self.DeclareVectorInputPort("psi_dot_command", 1)
        self._v_hat = self.DeclareVectorInputPort("v_hat", 3)
        self._sigma_v = self.DeclareVectorInputPort("sigma_v", 1)
        self._internal = int(self.DeclareDiscreteState([0.0] * _RESUME_HEIGHT + [-math.inf]))
        self._outputs = []
        for name, size in (("v_r", 3), ("psi_dot_r", 1), ("enable", 1), ("mode", 1), ("flying", 1),
                           ("pan_gate", 1), ("failsafe", 1), ("tracker_failsafe", 1)):
            index = self.DeclareDiscreteState(size)
            self.DeclareStateOutputPort(name, index)
            self._outputs.append(int(index))
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, 0.0, self._update)

    def _climb_speed(self, remaining: float) -> float:
        """The take-off speed, slowing down (1/s times the ``remaining`` height) near the
        target so that a climb ends without overshoot [m/s, up]."""
        return min(self.params.takeoff_speed_mps, max(_MIN_CLIMB_MPS, remaining))

    def _takeoff_velocity(self, height: float) -> list:
        """Climb to the take-off height (NED: up is -z)."""
        p = self.params
        return [0.0, 0.0, -self._climb_speed(p.takeoff_height_m - p.ground_clearance_m - height)]

    def _with_resume_climb(self, x: list, v_r) -> list:
        """FLYING's reference with the climb back to the height at which HOLD began, while
        the commanded height is below it (the target is dropped once reached)."""
        remaining = x[_RESUME_HEIGHT] - x[_HEIGHT]
        if not self.params.resume_height or remaining <= _TAKEOFF_TOLERANCE_M:
            x[_RESUME_HEIGHT] = -math.inf
            return list(v_r)
        return [v_r[0], v_r[1], min(v_r[2], -self._climb_speed(remaining))]

    def trusted(self, v_hat, sigma_v: float) -> bool:
        """Whether the velocity estimate may be flown on (module docstring)."""
        limit = self.params.max_velocity_sigma_mps
        if limit is None:
            return True
        return all(math.isfinite(v) for v in v_hat) and math.isfinite(sigma_v) and sigma_v <= limit

    def _touched_down(self, x: list, v_z_hat: float) -> bool:
        """Landing: whether the vehicle has stayed stopped for ``touchdown_time_s``."""
        p, dt = self.params, self.params.period_s
        # a NaN estimate fails the comparison: a lost estimate is no evidence of rest
        stopped = abs(v_z_hat) < p.touchdown_speed_mps and x[_IN_MODE] > 1.0
        x[_STOPPED] = x[_STOPPED] + dt if stopped else 0.0
        return x[_STOPPED] >= p.touchdown_time_s

    def _next_mode(self, x: list, t: float, v_hat, trusted: bool, v_r_z: float) -> FlightMode:
        """Advances the mode machine by one period; updates the internal state x
        (``v_r_z``: the vertical reference of the last period)."""
        p, dt = self.params, self.params.period_s
        v_z_hat = v_hat[2]
        mode = FlightMode(int(x[_MODE]))
        landing_due = p.landing_time_s is not None and t >= p.landing_time_s
        x[_TRUSTED] = x[_TRUSTED] + dt if trusted else 0.0
        new_mode = mode
        if mode in (FlightMode.FLYING, FlightMode.HOLD, FlightMode.LANDING, FlightMode.FAILSAFE_LANDING):
            x[_HEIGHT] -= v_r_z * dt  # NED: a positive v_r_z descends
        if mode == FlightMode.ON_GROUND and t >= p.takeoff_time_s:
            new_mode = FlightMode.TAKEOFF
        elif mode == FlightMode.TAKEOFF:
            if math.isfinite(v_z_hat):
                x[_HEIGHT] -= v_z_hat * dt
            if x[_HEIGHT] >= p.takeoff_height_m - p.ground_clearance_m - _TAKEOFF_TOLERANCE_M:
                new_mode = FlightMode.FLYING
        elif mode == FlightMode.FLYING and landing_due:
            new_mode = FlightMode.LANDING
        elif mode == FlightMode.FLYING and not trusted:
            new_mode = FlightMode.HOLD
            x[_RESUME_HEIGHT] = x[_HEIGHT]
        elif mode == FlightMode.HOLD:
            if landing_due or x[_IN_MODE] >= p.hold_timeout_s:
                new_mode = FlightMode.FAILSAFE_LANDING
            elif x[_TRUSTED] >= p.resume_after_s:
                new_mode = FlightMode.FLYING
        elif mode == FlightMode.FAILSAFE_LANDING and not landing_due and x[_TRUSTED] >= p.resume_after_s:
            new_mode = FlightMode.FLYING
        elif mode in (FlightMode.LANDING, FlightMode.FAILSAFE_LANDING) and self._touched_down(x, v_z_hat):
            new_mode = FlightMode.LANDED
        elif mode in (FlightMode.LANDING, FlightMode.FAILSAFE_LANDING) and (
                x[_HEIGHT] <= -p.touchdown_margin_s * self._descent_speed(mode)):
            new_mode = FlightMode.LANDED  # the commanded descent is past the floor
        if new_mode != mode:
            x[_IN_MODE], x[_STOPPED] = 0.0, 0.0
        else:
            x[_IN_MODE] += dt
        x[_MODE] = float(new_mode)
        return new_mode

    def _descent_speed(self, mode: FlightMode) -> float:
        p = self.params
        return p.landing_speed_mps if mode == FlightMode.LANDING else p.failsafe_landing_speed_mps

    def _tracker_failsafe(self, mode: FlightMode, trusted: bool) -> float:
        """The ``tracker_failsafe`` output in ``mode`` (the tracker's FAILSAFE_* values)."""
        if mode == FlightMode.HOLD:
            return FAILSAFE_HOLD
        if mode == FlightMode.FAILSAFE_LANDING or (mode == FlightMode.LANDING and not trusted):
            return FAILSAFE_LEVEL if self.params.failsafe_landing_level else FAILSAFE_HOLD
        return FAILSAFE_NONE

    def _update(self, context, discrete_state):
        # the handler's discrete_state starts as a copy of the current state
        internal = discrete_state.get_mutable_value(self._internal)
        x = internal.tolist()
        v_hat = self._v_hat.Eval(context).tolist()
        trusted = self.trusted(v_hat, float(self._sigma_v.Eval(context)[0]))
        v_r_z = float(discrete_state.get_value(self._outputs[0])[2])
        mode = self._next_mode(x, context.get_time(), v_hat, trusted, v_r_z)
        v_r, psi_dot_r = [0.0, 0.0, 0.0], [0.0]
        if mode == FlightMode.FLYING:
            v_r = self._with_resume_climb(x, self._v_cmd.Eval(context))
            psi_dot_r = self._psi_dot_cmd.Eval(context)
        elif mode == FlightMode.TAKEOFF:
            v_r = self._takeoff_velocity(x[_HEIGHT])
        elif mode == FlightMode.LANDING:
            v_r = [0.0, 0.0, self.params.landing_speed_mps]
        elif mode == FlightMode.FAILSAFE_LANDING:
            v_r = [0.0, 0.0, self.params.failsafe_landing_speed_mps]
        armed = mode in AIRBORNE_MODES
        internal[:] = x
        flying = 1.0 if mode == FlightMode.FLYING else 0.0
        ramp = self.params.pan_ramp_s
        pan_gate = flying * (min(1.0, x[_IN_MODE] / ramp) if ramp else 1.0)
        for index, value in zip(self._outputs, (v_r, psi_dot_r, 1.0 if armed else 0.0, float(mode),
                                                flying, pan_gate, _OPERATOR_FAILSAFE.get(mode, 0.0),
                                                self._tracker_failsafe(mode, trusted))):
            discrete_state.get_mutable_value(index)[:] = value
