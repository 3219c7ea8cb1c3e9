"""What bounds the velocity of frames the odometry could not track (extends Sec. IV):
the rotor drag the accelerometer measures (ref. [18]) and the floor's depth below.

Pure functions, one step per camera frame; ``systems/rgbd_odometry.py`` keeps their
state (the offset b_drag, the floor filter's d_hat and b_f) and calls them.

Drag. The thrust is along z_Q, so the specific force's x and y in Q are the rotor drag,
-(k_drag / m) ^Q v_Q, plus the accelerometer's offset b_drag. With the mean f of those
two components over a frame interval,

    v_drag = -(f - b_drag) / (k_drag / m),      b_drag ~ f + (k_drag / m) ^Q v_xy,

the second while the odometry measures ^Q v. v_drag is noisy (0.2 m/s per frame from the
accelerometer's 0.2 m/s^2 at 500 Hz) but does not drift; it pulls the propagated
velocity in a first-order complementary filter, ^Q v_xy += (dT / tau) (v_drag - ^Q v_xy).

Floor. With d the floor's depth below O_Q (NED, from ``systems/floor_below.py``), a
third-order complementary filter of the height, the vertical velocity and its residual
acceleration bias b_f (a triple pole at -w, so that a constant bias leaves no velocity
error) removes the bias from the propagated velocity, v_z <- v_z - dT b_f, predicts
d_hat <- d_hat - dT v_z and corrects with e = d - d_hat:

    d_hat <- d_hat + 3 w dT e,   b_f <- b_f + w^3 dT e,   v_z <- v_z - 3 w^2 dT e.

A jump of d beyond a gate (another surface became the deepest in view) re-references
d_hat without a correction.
"""

import math

import numpy as np


def drag_velocity(mean_force_xy, b_drag, drag_per_mass: float) -> np.ndarray:
    """v_drag [m/s, x and y of Q] from the mean specific force f [m/s^2] over a frame."""
    return -(np.asarray(mean_force_xy, dtype=float) - b_drag) / drag_per_mass


def drag_offset(mean_force_xy, v_Q, drag_per_mass: float) -> np.ndarray:
    """The accelerometer's x, y offset the odometry's ^Q v implies: f + (k/m) ^Q v_xy."""
    return np.asarray(mean_force_xy, dtype=float) + drag_per_mass * np.asarray(v_Q, dtype=float)[:2]


def drag_aided(v_Q, v_drag, dt: float, tau: float) -> np.ndarray:
    """^Q v with x, y pulled towards v_drag by dT / tau (at most all the way)."""
    aided = np.array(v_Q, dtype=float)
    aided[:2] += min(1.0, dt / tau) * (np.asarray(v_drag) - aided[:2])
    return aided


def floor_aided(v_z: float, d: float, d_hat: float, b_f: float, dt: float, w: float,
                gate: float) -> tuple[float, float, float]:
    """One frame of the floor filter: (v_z, d_hat, b_f) after the measurement d [m].
    A non-finite d leaves everything; a non-finite d_hat (not referenced yet) or an
    innovation beyond ``gate`` [m] only (re-)references d_hat to d."""
    if not math.isfinite(d):
        return v_z, d_hat, b_f
    v_z = v_z - dt * b_f
    predicted = d_hat - dt * v_z  # NED: descending shortens the depth below
    e = d - predicted
    if not math.isfinite(predicted) or abs(e) > gate:
        return v_z, d, b_f
    return v_z - 3.0 * w * w * dt * e, predicted + 3.0 * w * dt * e, b_f + w ** 3 * dt * e
