"""Take-off and landing supervisor (paper, end of Sec. III).

The paper integrates "autonomous take off and landing subroutines" without
describing them. This block sequences the flight:

    ON_GROUND --(takeoff_time_s)--> TAKEOFF --(height reached)--> FLYING
    FLYING --(landing_time_s)--> LANDING --(touch-down detected)--> LANDED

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


class FlightMode(IntEnum):
    ON_GROUND = 0
    TAKEOFF = 1
    FLYING = 2
    LANDING = 3
    LANDED = 4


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

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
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

# state: mode, height gained [m], time spent stopped while landing [s], time in mode [s]
_MODE, _HEIGHT, _STOPPED, _IN_MODE = range(4)


class FlightSupervisor(LeafSystem):
    """Mode sequencer that overrides the operator's reference outside FLYING.

    .. pydrake_system::

        name: FlightSupervisor
        input_ports:
        - v_command
        - psi_dot_command
        - v_hat
        output_ports:
        - v_r
        - psi_dot_r
        - enable
        - mode
        - flying
        - pan_gate

    ``v_command``/``psi_dot_command``: the operator's (or reference generator's)
    ^H v and psi_dot; ``v_hat``: ^H v_hat_Q. ``enable`` arms the tracker; ``mode`` is a
    :class:`FlightMode`; ``flying`` is 1 in FLYING; ``pan_gate`` ramps from 0 to 1 over
    ``pan_ramp_s`` in FLYING and is 0 otherwise (it gates the pan-scanning, which the
    vehicle only flies then). All outputs are sampled in the update (no feedthrough).
    """

    def __init__(self, params: SupervisorParams):
        super().__init__()
        params.validate()
        self.params = params
        self._v_cmd = self.DeclareVectorInputPort("v_command", 3)
        self._psi_dot_cmd = self.DeclareVectorInputPort("psi_dot_command", 1)
        self._v_hat = self.DeclareVectorInputPort("v_hat", 3)
        self._internal = int(self.DeclareDiscreteState(4))
        self._outputs = []
        for name, size in (("v_r", 3), ("psi_dot_r", 1), ("enable", 1), ("mode", 1), ("flying", 1),
                           ("pan_gate", 1)):
            index = self.DeclareDiscreteState(size)
            self.DeclareStateOutputPort(name, index)
            self._outputs.append(int(index))
        self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, 0.0, self._update)

    def _takeoff_velocity(self, height: float) -> list:
        """Climb at the take-off speed, slowing down (1/s times the remaining height) near
        the target so that the climb ends without overshoot (NED: up is -z)."""
        p = self.params
        remaining = p.takeoff_height_m - p.ground_clearance_m - height
        return [0.0, 0.0, -min(p.takeoff_speed_mps, max(_MIN_CLIMB_MPS, remaining))]

    def _next_mode(self, x: list, t: float, v_z_hat: float) -> FlightMode:
        """Advances the mode machine by one period; updates the internal state x."""
        p, dt = self.params, self.params.period_s
        mode = FlightMode(int(x[_MODE]))
        new_mode = mode
        if mode == FlightMode.ON_GROUND and t >= p.takeoff_time_s:
            new_mode = FlightMode.TAKEOFF
        elif mode == FlightMode.TAKEOFF:
            if math.isfinite(v_z_hat):
                x[_HEIGHT] -= v_z_hat * dt
            if x[_HEIGHT] >= p.takeoff_height_m - p.ground_clearance_m - _TAKEOFF_TOLERANCE_M:
                new_mode = FlightMode.FLYING
        elif mode == FlightMode.FLYING and p.landing_time_s is not None and t >= p.landing_time_s:
            new_mode = FlightMode.LANDING
        elif mode == FlightMode.LANDING:
            # a NaN estimate fails the comparison: a lost estimate is no evidence of rest
            stopped = abs(v_z_hat) < p.touchdown_speed_mps and x[_IN_MODE] > 1.0
            x[_STOPPED] = x[_STOPPED] + dt if stopped else 0.0
            if x[_STOPPED] >= p.touchdown_time_s:
                new_mode = FlightMode.LANDED
        x[_IN_MODE] = 0.0 if new_mode != mode else x[_IN_MODE] + dt
        x[_MODE] = float(new_mode)
        return new_mode

    def _update(self, context, discrete_state):
        # the handler's discrete_state starts as a copy of the current state
        internal = discrete_state.get_mutable_value(self._internal)
        x = internal.tolist()
        v_z_hat = float(self._v_hat.Eval(context)[2])
        mode = self._next_mode(x, context.get_time(), v_z_hat)
        v_r, psi_dot_r = [0.0, 0.0, 0.0], [0.0]
        if mode == FlightMode.FLYING:
            v_r, psi_dot_r = self._v_cmd.Eval(context), self._psi_dot_cmd.Eval(context)
        elif mode == FlightMode.TAKEOFF:
            v_r = self._takeoff_velocity(x[_HEIGHT])
        elif mode == FlightMode.LANDING:
            v_r = [0.0, 0.0, self.params.landing_speed_mps]
        armed = mode in (FlightMode.TAKEOFF, FlightMode.FLYING, FlightMode.LANDING)
        internal[:] = x
        flying = 1.0 if mode == FlightMode.FLYING else 0.0
        ramp = self.params.pan_ramp_s
        pan_gate = flying * (min(1.0, x[_IN_MODE] / ramp) if ramp else 1.0)
        for index, value in zip(self._outputs, (v_r, psi_dot_r, 1.0 if armed else 0.0, float(mode),
                                                flying, pan_gate)):
            discrete_state.get_mutable_value(index)[:] = value
