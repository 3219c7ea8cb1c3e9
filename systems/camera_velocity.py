"""Quadrotor velocity from filtered camera poses (paper Sec. IV, eqs. 10-13).

Pure functions; the RGB-D odometry block calls them after 1-euro filtering the poses
(:mod:`systems.one_euro_filter`). Frames and rotations come from :mod:`systems.frames`,
eq. 13 (^H v_hat_Q = R_hat_Q^H ^Q v_hat_Q) is its ``v_H_from_v_Q``.

Conventions (``R_AB`` is R_B^A, mapping B-coordinates into A-coordinates; ``p_AB`` is
^A p_B, the position of O_B expressed in A):

* camera pose at step k w.r.t. the first camera frame C_0:  ``R_C0Ck`` = R_{C_k}^{C_0}
  and ``p_C0Ck`` = ^{C_0} p_{C_k} (so a point with camera coordinates c_k has C_0
  coordinates R_C0Ck c_k + p_C0Ck);
* camera mount: ``R_QC`` = R_C^Q (:func:`systems.frames.R_QC`), ``p_QC`` = ^Q p_C;
* ``omega_Q`` = ^Q omega_Q, rad/s; velocities in m/s; angles phi, theta in rad.

Accuracy of the first-order difference (eq. 10). For a constant body twist over dT the
result is exactly the mean over [k-1, k] of the camera velocity expressed in C_k,
V(-dT omega_C) ^C v_C with V(a) = int_0^1 Exp(s a) ds, i.e. (1 - (dT/2)[omega_C]_x + O(dT^2))
applied to ^C v_C. After eqs. 12-13 the error in Q is
(V(-dT omega) - I)(^Q v_Q + omega x ^Q p_C) ~ -(dT/2) omega x (^Q v_Q + omega x ^Q p_C):
about 8 mm/s at 30 Hz for 0.5 m/s and 0.8 rad/s (tests/test_camera_velocity.py).

The functions accept floats and AutoDiffXd (numpy object arrays) alike.
"""

import math

import numpy as np

from systems import frames
from systems.frames import v_H_from_v_Q  # eq. 13, with the filter's phi_hat, theta_hat


def _check_delta_T(delta_T) -> None:
    value = delta_T.value() if hasattr(delta_T, "value") else float(delta_T)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"camera velocity: Delta T must be finite and > 0 s, got {value}")


def v_Ck_from_camera_poses(R_C0Ck, p_C0Ck, p_C0Ckm1, delta_T) -> np.ndarray:
    """Eq. 10: ^{C_k} v_hat_{C_k} = R_hat_{C_0}^{C_k} (^{C_0} p_hat_{C_k}
    - ^{C_0} p_hat_{C_{k-1}}) / Delta T.

    Args:
        R_C0Ck: R_hat_{C_k}^{C_0} (3x3), filtered orientation of C_k in C_0; its
            transpose R_{C_0}^{C_k} expresses the displacement in C_k.
        p_C0Ck, p_C0Ckm1: ^{C_0} p_hat_{C_k} and ^{C_0} p_hat_{C_{k-1}} (3,), m.
        delta_T: elapsed time between steps k-1 and k, s (> 0).

    Returns the velocity of O_C expressed in C_k, m/s (eq. 9 when fed unfiltered poses).
    """
    _check_delta_T(delta_T)
    d = np.asarray(p_C0Ck) - np.asarray(p_C0Ckm1)
    return np.asarray(R_C0Ck).T @ d / delta_T


def v_C_from_v_Q(v_Q, omega_Q, R_QC, p_QC) -> np.ndarray:
    """Eq. 11 (the model): ^C v_C = R_Q^C (^Q v_Q + ^Q omega_Q x ^Q p_C)."""
    lever = np.cross(np.asarray(omega_Q), np.asarray(p_QC))
    return np.asarray(R_QC).T @ (np.asarray(v_Q) + lever)


def v_Q_from_v_C(v_Ck, omega_Q, R_QC, p_QC) -> np.ndarray:
    """Eq. 12: ^Q v_hat_Q = R_C^Q ^{C_k} v_hat_{C_k} - ^Q omega_hat_Q x ^Q p_C.

    Args:
        v_Ck: ^{C_k} v_hat_{C_k} (3,), m/s, from eq. 10.
        omega_Q: ^Q omega_hat_Q (3,), rad/s, the low-passed gyro (Sec. IV).
        R_QC: R_C^Q, camera mount; p_QC: ^Q p_C, m (constant extrinsics, Sec. II).

    The subtracted lever-arm term removes the camera velocity caused by rotation alone.
    """
    lever = np.cross(np.asarray(omega_Q), np.asarray(p_QC))
    return np.asarray(R_QC) @ np.asarray(v_Ck) - lever


def v_H_from_camera_poses(R_C0Ck, p_C0Ck, p_C0Ckm1, delta_T, omega_Q, phi, theta,
                          R_QC, p_QC) -> np.ndarray:
    """Eqs. 10 -> 12 -> 13: ^H v_hat_Q from two consecutive filtered camera poses in C_0,
    the filtered body rate ^Q omega_hat_Q and the attitude estimates phi_hat, theta_hat
    (all at step k). Arguments as in the three functions it chains."""
    v_Ck = v_Ck_from_camera_poses(R_C0Ck, p_C0Ck, p_C0Ckm1, delta_T)
    v_Q = v_Q_from_v_C(v_Ck, omega_Q, R_QC, p_QC)
    return v_H_from_v_Q(v_Q, phi, theta)


def yaw_change_from_camera_poses(R_C0Ckm1, R_C0Ck, R_QC, tilt_km1, tilt_k):
    """psi_k - psi_{k-1}: the yaw of H between two camera poses in C_0 [rad], given the
    attitude estimates ``tilt_km1`` = (phi, theta) at k-1 and ``tilt_k`` at k.

    With R_Q^W = R_x(pi) R_z(psi) R_HQ(phi, theta) (Sec. II), the body's rotation between
    the frames, R_{Q_k}^{Q_{k-1}} = R_C^Q R_{C_k}^{C_{k-1}} R_C^Q^T, equals
    R_HQ_{k-1}^T R_z(psi_k - psi_{k-1}) R_HQ_k: the yaw change is read from
    R_HQ_{k-1} R_{Q_k}^{Q_{k-1}} R_HQ_k^T."""
    R_Q = R_QC @ (np.asarray(R_C0Ckm1).T @ R_C0Ck) @ R_QC.T
    M = frames.R_HQ(*tilt_km1) @ R_Q @ frames.R_HQ(*tilt_k).T
    return math.atan2(M[1, 0], M[0, 0])
