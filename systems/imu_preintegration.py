"""IMU preintegration for the odometry's propagation between camera frames (Sec. IV).

The odometry runs at the camera's 30 Hz; the IMU at 500 Hz. Sampling the specific
force once per frame would alias every short event (a touch-down, a gust) into a
velocity step or miss it, and 17 times the noise variance. This block sums, at the IMU
rate, the acceleration in the horizontal frame H,

    ^H a = R_Q^H(phi_hat, theta_hat) a_m + g z_H,

in a frame that does not turn with the vehicle: H_0, the H of the start. H yaws by
psi (the integral of psi_dot_hat from the gyro), so a vector x_H is R_z(psi) x_H in H_0:

    psi <- psi + dT psi_dot_hat,      V <- V + dT R_z(psi) ^H a.

A reader differencing two samples (psi_j, V_j), (psi_k, V_k) gets the velocity change
between them in H_k as R_z(-psi_k) (V_k - V_j), and the turn of H as psi_k - psi_j.

It also sums the specific force's x and y in Q, S <- S + dT (a_m,x, a_m,y): the rotor
drag the accelerometer measures there (ref. [18]; the thrust is along z_Q), whose mean
over a frame interval, (S_k - S_j) / (t_k - t_j), the odometry turns into a velocity.
Samples with a non-finite input are not summed (the sums hold) and are counted.
"""

import math

from pydrake.systems.framework import LeafSystem

GRAVITY = 9.81  # m/s^2

#: state layout: psi [rad], V (3) [m/s, H_0], count of samples not summed, S (2) [m/s, Q]
PSI, V, SKIPPED, S_Q = 0, slice(1, 4), 4, slice(5, 7)


def a_H_from_specific_force(a_m, phi: float, theta: float) -> tuple:
    """^H a = R_y(theta) R_x(phi) a_m + g z_H (NED), written out for the 500 Hz loop."""
    c_phi, s_phi, c_theta, s_theta = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    x, y, z = a_m
    y1, z1 = c_phi * y - s_phi * z, s_phi * y + c_phi * z
    return (c_theta * x + s_theta * z1, y1, -s_theta * x + c_theta * z1 + GRAVITY)


class ImuPreintegration(LeafSystem):
    """Running (psi, V) of the module docstring, updated every ``period_s``.

    .. pydrake_system::

        name: ImuPreintegration
        input_ports:
        - a_m
        - omega_hat
        - phi_theta_hat
        output_ports:
        - integral

    ``a_m``: specific force in Q [m/s^2]; ``omega_hat``: ^Q omega_hat_Q [rad/s];
    ``phi_theta_hat`` [rad]; ``integral``: (psi [rad], V [m/s, H_0], samples skipped,
    S [m/s, x and y of Q]), from the state.
    """

    def __init__(self, period_s: float):
        super().__init__()
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"ImuPreintegration: period_s must be positive, got {period_s!r}")
        self.period_s = period_s
        self._a_m = self.DeclareVectorInputPort("a_m", 3)
        self._omega = self.DeclareVectorInputPort("omega_hat", 3)
        self._attitude = self.DeclareVectorInputPort("phi_theta_hat", 2)
        self._state = self.DeclareDiscreteState(7)
        self.DeclareStateOutputPort("integral", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, 0.0, self._update)

    def _update(self, context, discrete_state):
        x = discrete_state.get_mutable_value(int(self._state))
        a_m = self._a_m.Eval(context).tolist()
        _, w_y, w_z = self._omega.Eval(context).tolist()
        phi, theta = self._attitude.Eval(context).tolist()
        if not math.isfinite(sum(a_m) + w_y + w_z + phi + theta):
            x[SKIPPED] += 1.0
            return
        dt, psi = self.period_s, x[PSI]
        a_x, a_y, a_z = a_H_from_specific_force(a_m, phi, theta)
        c, s = math.cos(psi), math.sin(psi)
        x[1] += dt * (c * a_x - s * a_y)
        x[2] += dt * (s * a_x + c * a_y)
        x[3] += dt * a_z
        x[5] += dt * a_m[0]
        x[6] += dt * a_m[1]
        x[PSI] = psi + dt * (math.sin(phi) * w_y + math.cos(phi) * w_z) / math.cos(theta)
