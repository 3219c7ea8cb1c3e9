"""Velocity tracker of the paper, Sec. III (the 'tracker' of ref. [14]).

A PID on the velocity error in the horizontal frame H, with gravity compensation,
gives the thrust and the roll/pitch references needed to accelerate as requested; an
attitude controller turns them into roll/pitch torques; the yaw rate is tracked with
the yaw torque; a mixer maps thrust and torques to the four propeller thrusts.

The integral term integrates the *velocity* error (position is unobservable without
SLAM, Sec. III). It is also what takes up a thrust error (a nominal mass or thrust
constant off the vehicle's, ``uavdiagram/model_mismatch.py``), and it does so by
accumulating it: the vehicle moves by the integrated velocity error, Delta a / k_i
(0.7 m for 7 % of the weight at k_i = 1), while it builds. Everything runs at one discrete rate on the onboard estimates
(^H v_hat_Q, phi_hat, theta_hat, ^Q omega_hat_Q); no ground truth enters.

The system is a ``TemplateSystem`` written with AutoDiff-safe maths so that Drake's
``Linearize`` applies (e.g. for the yaw-loop analysis).
"""


import math
from dataclasses import dataclass, field

import numpy as np

from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from systems.scalar_math import clip, is_finite, math_for, value_of

GRAVITY = 9.81  # m/s^2

#: values of the optional ``failsafe`` input: fly normally; hold (velocity integrators
#: frozen); level (also no horizontal velocity feedback: thrust stays vertical)
FAILSAFE_NONE, FAILSAFE_HOLD, FAILSAFE_LEVEL = 0.0, 1.0, 2.0


@dataclass
class VelocityTrackerParams:
    """Gains and limits of the tracker (Sec. III). Frames: H and Q are NED."""

    period_s: float = 0.002
    """Control period [s] (500 Hz, the IMU rate of Sec. II)."""
    k_p: list[float] = field(default_factory=lambda: [2.5, 2.5, 3.0])
    """Proportional gain on ^H v_r - ^H v_hat per H axis [1/s]."""
    k_i: list[float] = field(default_factory=lambda: [1.2, 1.2, 1.0])
    """Integral gain on the integrated velocity error per H axis [1/s^2]."""
    k_d: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.05])
    """Derivative gain on the (filtered) rate of -^H v_hat per H axis [-] (derivative on
    the measurement: a command step gives no derivative kick)."""
    setpoint_weight: list[float] = field(default_factory=lambda: [0.8, 0.8, 1.0])
    """Weight b of ^H v_r in the proportional term, k_p (b v_r - v_hat), per H axis [-]:
    b < 1 softens the response to command steps without weakening disturbance rejection."""
    derivative_time_constant_s: float = 0.03
    """Low-pass time constant of the derivative term [s]."""
    integral_limit_m: float = 0.5
    """Bound on the horizontal components of the integrated velocity error [m] (anti-windup)."""
    vertical_integral_limit_m: float = 1.5
    """Bound on its vertical component [m]: k_i,z times it (1.5 m/s^2) holds a thrust
    error of up to 15 % of the weight (the nominal mass and the rotors' thrust constant
    each a few per cent off the plant's, ``uavdiagram/model_mismatch.py``); 0.5 m held
    only 5 %, and a take-off with 7 % stalled below its height (0.91 m of 1.0 for 10 s)."""
    max_tilt_deg: float = 25.0
    """Largest commanded tilt of the thrust from the vertical [deg]."""
    max_vertical_accel_mps2: float = 4.0
    """Largest commanded vertical acceleration, up or down [m/s^2]."""
    k_R: float = 144.0
    """Attitude stiffness on the roll/pitch error [1/s^2] (12 rad/s bandwidth)."""
    k_omega: float = 19.0
    """Attitude damping on the body rates p, q [1/s]."""
    k_psi_dot: float = 6.0
    """Proportional gain on the yaw-rate error psi_dot_r - psi_dot_hat [1/s]."""
    k_psi_dot_i: float = 2.0
    """Integral gain on the yaw-rate error [1/s^2]."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        for name in ("k_p", "k_i", "k_d", "setpoint_weight"):
            gains = getattr(self, name)
            if len(gains) != 3:
                raise ValueError(f"tracker.{name} needs 3 entries (H x, y, z)")
            if not all(math.isfinite(g) and g >= 0 for g in gains):
                raise ValueError(f"tracker.{name} must be finite and >= 0, got {list(gains)!r}")
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"tracker.period_s must be positive, got {self.period_s!r}")
        if not 0.0 < self.max_tilt_deg < 80.0:
            raise ValueError("tracker.max_tilt_deg must lie in (0, 80)")
        for name in ("integral_limit_m", "vertical_integral_limit_m"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"tracker.{name} must be positive [m], got {getattr(self, name)!r}")


@dataclass
class VehicleNominal:
    """Nominal vehicle model the tracker compensates with (weighed / from CAD)."""

    mass_kg: float
    inertia_diag_kgm2: tuple
    """(J_x, J_y, J_z) about the Q axes [kg m^2]."""
    arm_length_m: float
    """Rotor distance from the centre ('+' configuration) [m]."""
    moment_ratio_m: float
    """Rotor reaction torque per unit thrust [N m / N]."""
    max_thrust_per_rotor_N: float


# Layout of the one discrete state vector (one group, as Drake's Linearize requires):
# integral of the velocity error, integral of the yaw-rate error, previous velocity
# estimate, filtered rate of -v_hat, rotor command, attitude reference, NaN count.
_I_V, _I_PSI, _E_PREV, _D_F = slice(0, 3), 3, slice(4, 7), slice(7, 10)
_U, _ATT_REF, _NAN = slice(10, 14), slice(14, 16), slice(16, 17)
_STATE_SIZE = 17


def mix(T, tau_Q, vehicle: VehicleNominal):
    """Propeller thrusts (front, left, back, right) for thrust T and torques ^Q tau.

    '+' configuration in the Drake body frame B (FLU, tau_B = R_x(pi) tau_Q); front and
    back rotors have reaction moment +c u about z_B, left and right -c u. Each thrust is
    saturated to [0, u_max]; when saturation looms, yaw torque is given up first.
    """
    l, c, u_max = vehicle.arm_length_m, vehicle.moment_ratio_m, vehicle.max_thrust_per_rotor_N
    tau_x, tau_y, tau_z = tau_Q[0], -tau_Q[1], -tau_Q[2]  # to B
    quarter = T / 4.0
    base = [quarter - tau_y / (2 * l), quarter + tau_x / (2 * l),
            quarter + tau_y / (2 * l), quarter - tau_x / (2 * l)]
    signs = (1.0, -1.0, 1.0, -1.0)
    delta = tau_z / (4 * c)
    lo = max(-b if s > 0 else b - u_max for b, s in zip(base, signs))
    hi = min(u_max - b if s > 0 else b for b, s in zip(base, signs))
    delta = clip(delta, lo, hi) if lo <= hi else 0.0 * delta
    return [clip(b + s * delta, 0.0, u_max) for b, s in zip(base, signs)]


@TemplateSystem.define("VelocityTracker_")
def VelocityTracker_(T):
    class Impl(LeafSystem_[T]):
        """PID velocity tracker with gravity compensation, attitude and yaw-rate
        control and mixer (paper Sec. III).

        .. pydrake_system::

            name: VelocityTracker
            input_ports:
            - v_r
            - psi_dot_r
            - v_hat
            - phi_theta_hat
            - omega_hat
            - enable
            - failsafe (optional)
            output_ports:
            - rotor_command
            - attitude_reference
            - nan_events

        ``v_r``: ^H v_r [m/s]; ``psi_dot_r`` [rad/s]; ``v_hat``: ^H v_hat_Q [m/s];
        ``phi_theta_hat``: (phi_hat, theta_hat) [rad]; ``omega_hat``: ^Q omega_hat_Q
        [rad/s]; ``enable`` > 0.5 arms the motors (else zero thrust and the integrators
        reset); ``failsafe`` (optional, unconnected = FAILSAFE_NONE): FAILSAFE_HOLD freezes
        the velocity integrators (the flight supervisor's HOLD: the velocity estimate is
        running on the IMU alone), FAILSAFE_LEVEL also zeroes the horizontal acceleration
        command, so the attitude loop holds the vehicle level (its failsafe landing).
        Outputs come from the state (one control period of latency, no direct
        feedthrough): thrusts of the front, left, back, right propellers [N];
        (phi_d, theta_d) [rad]; count of non-finite estimate samples replaced by the
        neutral value (zero error) with the integrators frozen.
        """

        def _construct(self, params: VelocityTrackerParams, vehicle: VehicleNominal,
                       converter=None):
            LeafSystem_[T].__init__(self, converter)
            params.validate()
            self.params, self.vehicle = params, vehicle
            self._v_r = self.DeclareVectorInputPort("v_r", 3)
            self._psi_dot_r = self.DeclareVectorInputPort("psi_dot_r", 1)
            self._v_hat = self.DeclareVectorInputPort("v_hat", 3)
            self._att_hat = self.DeclareVectorInputPort("phi_theta_hat", 2)
            self._omega_hat = self.DeclareVectorInputPort("omega_hat", 3)
            self._enable = self.DeclareVectorInputPort("enable", 1)
            self._failsafe = self.DeclareVectorInputPort("failsafe", 1)
            self.DeclareDiscreteState(_STATE_SIZE)
            self.DeclarePeriodicDiscreteUpdateEvent(params.period_s, 0.0, self._update)
            for name, rows in (("rotor_command", _U), ("attitude_reference", _ATT_REF),
                               ("nan_events", _NAN)):
                self.DeclareVectorOutputPort(name, rows.stop - rows.start, self._state_slice(rows),
                                             prerequisites_of_calc={self.xd_ticket()})
            self._math = math_for(T)
            self._tan_tilt = np.tan(np.radians(params.max_tilt_deg))
            self._alpha_d = params.period_s / (params.derivative_time_constant_s + params.period_s)
            self._thrust_max = 4.0 * vehicle.max_thrust_per_rotor_N

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.params, other.vehicle, converter=converter)

        @staticmethod
        def _state_slice(rows):
            def calc(context, output):
                output.SetFromVector(context.get_discrete_state_vector().CopyToVector()[rows])
            return calc

        def _read_estimates(self, context):
            """Inputs as lists, non-finite estimates replaced by neutral values."""
            v_r = self._v_r.Eval(context).tolist()
            psi_dot_r = self._psi_dot_r.Eval(context)[0]
            v_hat = self._v_hat.Eval(context).tolist()
            att = self._att_hat.Eval(context).tolist()
            omega = self._omega_hat.Eval(context).tolist()
            ok = True
            if not is_finite(v_hat):
                v_hat, ok = v_r, False
            if not is_finite(att):
                att, ok = [0.0, 0.0], False
            if not is_finite(omega):
                omega, ok = [0.0, 0.0, 0.0], False
            if not is_finite(v_r + [psi_dot_r]):
                v_r, psi_dot_r, ok = v_hat, 0.0, False
            return v_r, psi_dot_r, v_hat, att, omega, ok

        def _update(self, context, discrete_state):
            p, veh, fn = self.params, self.vehicle, self._math
            dt = p.period_s
            x = context.get_discrete_state_vector().CopyToVector().tolist()
            v_r, psi_dot_r, v_hat, att, omega, ok = self._read_estimates(context)
            if not ok:
                x[_NAN.start] = x[_NAN.start] + 1.0
            if value_of(self._enable.Eval(context)[0]) < 0.5:
                discrete_state.set_value([0.0] * _NAN.start + x[_NAN])
                return
            phi, theta = att
            failsafe = (value_of(self._failsafe.Eval(context)[0]) if self._failsafe.HasValue(context)
                        else FAILSAFE_NONE)
            # Velocity PID in H -> desired acceleration (NED).
            a_d = []
            for i in range(3):
                # proportional on the weighted error b v_r - v_hat, derivative on -v_hat
                e_p = p.setpoint_weight[i] * v_r[i] - v_hat[i]
                d_f = x[_D_F.start + i]
                d_f = d_f + self._alpha_d * ((x[_E_PREV.start + i] - v_hat[i]) / dt - d_f)
                x[_D_F.start + i], x[_E_PREV.start + i] = d_f, v_hat[i]
                a_d.append(p.k_p[i] * e_p + p.k_i[i] * x[_I_V.start + i] + p.k_d[i] * d_f)
            if failsafe >= FAILSAFE_LEVEL:
                a_d[0], a_d[1] = 0.0 * a_d[0], 0.0 * a_d[1]
            # Limits: vertical acceleration, then tilt (horizontal acceleration).
            a_z_max = p.max_vertical_accel_mps2
            a_z = clip(a_d[2], -a_z_max, a_z_max)
            a_h_max = (GRAVITY - a_z) * self._tan_tilt
            a_h_norm = fn.sqrt(a_d[0] * a_d[0] + a_d[1] * a_d[1] + 1e-12)
            scale = a_h_max / a_h_norm if a_h_norm > a_h_max else 1.0
            saturated = (a_h_norm > a_h_max, a_h_norm > a_h_max, not -a_z_max <= a_d[2] <= a_z_max)
            a_x, a_y = a_d[0] * scale, a_d[1] * scale
            # Anti-windup: integrate only unsaturated axes; bound the integral.
            if ok and failsafe < FAILSAFE_HOLD:
                for i in range(3):
                    if not saturated[i]:
                        limit = p.vertical_integral_limit_m if i == 2 else p.integral_limit_m
                        x[_I_V.start + i] = clip(x[_I_V.start + i] + dt * (v_r[i] - v_hat[i]), -limit, limit)
            # Gravity compensation: thrust vector f = m (a_d - g e_z), thrust along -z_Q.
            m = veh.mass_kg
            f_x, f_y, f_z = m * a_x, m * a_y, m * (a_z - GRAVITY)
            thrust = fn.sqrt(f_x * f_x + f_y * f_y + f_z * f_z)
            phi_d = fn.asin(f_y / thrust)
            theta_d = fn.atan2(-f_x, -f_z)
            # Attitude and yaw-rate control -> torques in Q.
            J = veh.inertia_diag_kgm2
            psi_dot_hat = (fn.sin(phi) * omega[1] + fn.cos(phi) * omega[2]) / fn.cos(theta)
            e_psi_dot = psi_dot_r - psi_dot_hat
            if ok:
                x[_I_PSI] = clip(x[_I_PSI] + dt * e_psi_dot, -1.0, 1.0)
            tau = (J[0] * (p.k_R * (phi_d - phi) - p.k_omega * omega[0]),
                   J[1] * (p.k_R * (theta_d - theta) - p.k_omega * omega[1]),
                   J[2] * (p.k_psi_dot * e_psi_dot + p.k_psi_dot_i * x[_I_PSI]))
            x[_U] = mix(clip(thrust, 0.0, self._thrust_max), tau, veh)
            x[_ATT_REF] = [phi_d, theta_d]
            discrete_state.set_value(x)

    return Impl


VelocityTracker = VelocityTracker_[None]
