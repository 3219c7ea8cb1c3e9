"""Reference frames of the paper (Sec. II, Fig. 2) and every conversion between them.

Frames
------
W  world, North-West-Up (z against gravity); this is Drake's world frame.
B  Drake body frame of the quadrotor model (x forward, y left, z up): the SDF frame.
Q  quadrotor frame, North-East-Down (x forward, y right, z down); R_B^Q = R_x(pi).
H  horizontal frame, origin at O_Q, z_H parallel to -z_W (NED); R_Q^H = R_y(theta) R_x(phi).
C  camera frame, Drake/OpenCV convention (x image right, y image down, z optical axis).
D  haptic-device frame, NED, origin at the handle's rest point (Sec. II, Fig. 3).

Orientation of Q in W (Sec. II):  R_Q^W = R_x(pi) R_z(psi) R_y(theta) R_x(phi).

Naming: ``R_AB`` is R_B^A, the rotation that maps B-coordinates into A-coordinates.
Every function works on floats and on pydrake ``AutoDiffXd`` scalars (numpy ufuncs,
object arrays), so that systems using them stay linearisable. The module lives in
``systems`` because the blocks need it and a block never imports from ``uavdiagram``.
"""


import numpy as np

from pydrake.math import RigidTransform, RotationMatrix


def _rotation(axis: int, angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    dtype = float if isinstance(c, float) else object
    R = np.zeros((3, 3), dtype=dtype)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[axis, axis] = 1.0
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def R_x(angle) -> np.ndarray:
    """Canonical rotation about X."""
    return _rotation(0, angle)


def R_y(angle) -> np.ndarray:
    """Canonical rotation about Y."""
    return _rotation(1, angle)


def R_z(angle) -> np.ndarray:
    """Canonical rotation about Z."""
    return _rotation(2, angle)


def rotate_z(p, angle) -> np.ndarray:
    """R_z(angle) p for stacked points: ``p`` (..., 3), ``angle`` a scalar or one angle
    per point (shape ``p.shape[:-1]``). Vectorised ``(R_z(angle) @ p.T).T`` for many
    points with different angles (e.g. particles, each with its own yaw noise);
    R_z(angle)^T p is ``rotate_z(p, -angle)``. Floats only.
    """
    p = np.asarray(p, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    x, y = p[..., 0], p[..., 1]
    x_new, y_new = c * x - s * y, s * x + c * y
    return np.stack([x_new, y_new, np.broadcast_to(p[..., 2], x_new.shape)], axis=-1)


#: R_B^Q = R_Q^B: Drake body frame (FLU) <-> NED quadrotor frame Q; also NWU <-> NED.
R_NWU_NED = np.diag([1.0, -1.0, -1.0])
R_BQ = R_NWU_NED


def R_WQ(phi, theta, psi) -> np.ndarray:
    """R_Q^W = R_x(pi) R_z(psi) R_y(theta) R_x(phi) (Sec. II)."""
    return R_NWU_NED @ R_z(psi) @ R_y(theta) @ R_x(phi)


def R_HQ(phi, theta) -> np.ndarray:
    """R_Q^H = R_y(theta) R_x(phi) (Sec. II)."""
    return R_y(theta) @ R_x(phi)


def R_WH(psi) -> np.ndarray:
    """R_H^W = R_x(pi) R_z(psi): H is Q with roll and pitch removed."""
    return R_NWU_NED @ R_z(psi)


def euler_from_R_WQ(R_WQ_: np.ndarray) -> tuple:
    """Inverse of :func:`R_WQ`: (phi, theta, psi) with theta in [-pi/2, pi/2]."""
    M = R_NWU_NED @ np.asarray(R_WQ_)  # = R_z(psi) R_y(theta) R_x(phi)
    phi = np.arctan2(M[2, 1], M[2, 2])
    theta = np.arcsin(np.clip(-M[2, 0], -1.0, 1.0))
    psi = np.arctan2(M[1, 0], M[0, 0])
    return phi, theta, psi


def R_WB_from_quaternion(q_WB) -> np.ndarray:
    """R_B^W from a (w, x, y, z) quaternion, normalised first (a plant state's layout)."""
    w, x, y, z = np.asarray(q_WB) / np.sqrt(q_WB[0] ** 2 + q_WB[1] ** 2 + q_WB[2] ** 2 + q_WB[3] ** 2)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def psi_from_quaternion_WB(q_WB):
    """Yaw psi of the paper from the Drake body quaternion (w, x, y, z) of R_B^W.

    With R_Q^W = R_B^W R_x(pi): R_x(pi) R_Q^W = R_z(psi) R_y(theta) R_x(phi) has
    (0,0) entry R_WB[0,0] and (1,0) entry -R_WB[1,0], so psi = atan2(-R_WB[1,0], R_WB[0,0]).
    """
    w, x, y, z = q_WB[0], q_WB[1], q_WB[2], q_WB[3]
    return np.arctan2(-2.0 * (x * y + w * z), w * w + x * x - y * y - z * z)


def R_WQ_from_R_WB(R_WB: np.ndarray) -> np.ndarray:
    """Orientation of Q in W from the Drake body orientation (R_Q^W = R_B^W R_Q^B)."""
    return np.asarray(R_WB) @ R_BQ


def euler_from_body_pose(X_WB: RigidTransform) -> tuple:
    """(phi, theta, psi) of the paper from a Drake body pose."""
    return euler_from_R_WQ(R_WQ_from_R_WB(X_WB.rotation().matrix()))


def v_H_from_v_W(v_W, psi) -> np.ndarray:
    """^H v = R_W^H ^W v = R_z(psi)^T R_x(pi) ^W v: a world-frame vector in H (NED, yaw psi).

    Written out (no matrix products): it runs in the estimators' inner loops.
    """
    c, s = np.cos(psi), np.sin(psi)
    x, y, z = v_W[0], -v_W[1], -v_W[2]
    return np.array([c * x + s * y, -s * x + c * y, z])


def v_W_from_v_H(v_H, psi) -> np.ndarray:
    """^W v = R_H^W ^H v."""
    return R_WH(psi) @ np.asarray(v_H)


def v_H_from_v_Q(v_Q, phi, theta) -> np.ndarray:
    """^H v = R_Q^H ^Q v, R_Q^H = R_y(theta) R_x(phi) (eq. 13 with the estimates
    phi_hat, theta_hat)."""
    return R_HQ(phi, theta) @ np.asarray(v_Q)


def v_Q_from_v_H(v_H, phi, theta) -> np.ndarray:
    """^Q v = (R_Q^H)^T ^H v."""
    return R_HQ(phi, theta).T @ np.asarray(v_H)


def euler_rates_from_omega_Q(omega_Q, phi, theta) -> tuple:
    """(phi_dot, theta_dot, psi_dot) from the body rate ^Q omega_Q (ZYX Euler kinematics)."""
    p, q, r = omega_Q[0], omega_Q[1], omega_Q[2]
    s_phi, c_phi = np.sin(phi), np.cos(phi)
    c_theta, t_theta = np.cos(theta), np.tan(theta)
    phi_dot = p + (s_phi * q + c_phi * r) * t_theta
    theta_dot = c_phi * q - s_phi * r
    psi_dot = (s_phi * q + c_phi * r) / c_theta
    return phi_dot, theta_dot, psi_dot


def R_QC(yaw_right, pitch_down) -> np.ndarray:
    """Camera mounting R_C^Q: optical axis yawed ``yaw_right`` to the right of x_Q and
    pitched ``pitch_down`` below the horizontal plane of Q; image x stays horizontal.

    Columns are the camera axes in Q: x_C (image right), y_C (image down), z_C (optical).
    """
    R_yaw = R_z(yaw_right)  # NED: positive yaw turns x towards +y (right)
    z_C = R_yaw @ np.array([np.cos(pitch_down), 0.0, np.sin(pitch_down)])
    x_C = R_yaw @ np.array([0.0, 1.0, 0.0])
    y_C = np.cross(z_C, x_C)
    return np.column_stack([x_C, y_C, z_C])


def camera_yaw_in_Q(R_QC_: np.ndarray):
    """alpha_0 = atan2(r21, r11) of R_C^Q as written in the paper (Sec. III).

    The paper's camera x axis is its optical axis; in the Drake camera convention the
    optical axis is z_C, so r11, r21 are read from the third column (the direction the
    camera looks in the horizontal plane of Q).
    """
    return np.arctan2(R_QC_[1, 2], R_QC_[0, 2])


def X_BC(R_QC_: np.ndarray, p_QC) -> RigidTransform:
    """Pose of the camera frame C in the Drake body frame B."""
    R_BC = R_BQ @ R_QC_
    return RigidTransform(RotationMatrix(R_BC), R_BQ @ np.asarray(p_QC, dtype=float))


def p_Q_from_p_C(p_C, R_QC_: np.ndarray, p_QC) -> np.ndarray:
    """^Q p = R_C^Q ^C p + ^Q p_C (points seen by the camera, e.g. obstacle sectors)."""
    return np.asarray(R_QC_) @ np.asarray(p_C) + np.asarray(p_QC)


#: R_D^W for display of the haptic device: D is NED.
R_WD = R_NWU_NED


# --- SO(3) exponential and logarithm (rotation vectors) ------------------------------
# Generic Lie-group helpers: the 1-euro filter on rotations (systems/one_euro_filter.py)
# interpolates along geodesics with them. Like the rest of this module they accept
# floats and AutoDiffXd (the small-angle branches avoid sqrt at 0).

def skew(w) -> np.ndarray:
    """[w]_x, the cross-product matrix: skew(w) @ u == np.cross(w, u)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w) -> np.ndarray:
    """Exp: rotation vector w (axis * angle, rad) -> rotation matrix (Rodrigues).

    R = I + (sin t / t) [w]_x + ((1 - cos t) / t^2) [w]_x^2 with t = |w|; Taylor series
    of both coefficients for t < 1e-4 (truncation error < 1e-24).
    """
    t2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    if t2 < 1e-8:
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    else:
        t = np.sqrt(t2)
        a = np.sin(t) / t
        b = (1.0 - np.cos(t)) / t2
    K = skew(w)
    return np.eye(3) + a * K + b * (K @ K)


def so3_log(R) -> np.ndarray:
    """Log: rotation matrix -> rotation vector w with |w| in [0, pi] (inverse of so3_exp).

    Robust on all of SO(3), including angles at and near pi: the unit quaternion is
    extracted with Shepperd's method (largest of trace and diagonal, so no division by a
    small number), its sign is chosen with w >= 0 (the shorter of the two rotations, so
    no quaternion sign ambiguity leaks out), and the angle is 2 atan2(|v|, w). At an
    angle of exactly pi both axis signs are valid; one of them is returned.
    """
    R = np.asarray(R)
    r00, r11, r22 = R[0, 0], R[1, 1], R[2, 2]
    trace = r00 + r11 + r22
    largest = max(float(_value(trace)), float(_value(r00)), float(_value(r11)),
                  float(_value(r22)))
    if largest == float(_value(trace)):
        qw = 0.5 * np.sqrt(1.0 + trace)
        f = 0.25 / qw
        qx, qy, qz = (R[2, 1] - R[1, 2]) * f, (R[0, 2] - R[2, 0]) * f, (R[1, 0] - R[0, 1]) * f
    elif largest == float(_value(r00)):
        qx = 0.5 * np.sqrt(1.0 + r00 - r11 - r22)
        f = 0.25 / qx
        qw, qy, qz = (R[2, 1] - R[1, 2]) * f, (R[0, 1] + R[1, 0]) * f, (R[0, 2] + R[2, 0]) * f
    elif largest == float(_value(r11)):
        qy = 0.5 * np.sqrt(1.0 - r00 + r11 - r22)
        f = 0.25 / qy
        qw, qx, qz = (R[0, 2] - R[2, 0]) * f, (R[0, 1] + R[1, 0]) * f, (R[1, 2] + R[2, 1]) * f
    else:
        qz = 0.5 * np.sqrt(1.0 - r00 - r11 + r22)
        f = 0.25 / qz
        qw, qx, qy = (R[1, 0] - R[0, 1]) * f, (R[0, 2] + R[2, 0]) * f, (R[1, 2] + R[2, 1]) * f
    if qw < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    s2 = qx * qx + qy * qy + qz * qz
    if s2 < 1e-12:
        # 2 atan2(s, w) / s = (2 / w) (1 - s^2 / (3 w^2) + O(s^4)), w ~ 1 here.
        factor = (2.0 / qw) * (1.0 - s2 / (3.0 * qw * qw))
    else:
        s = np.sqrt(s2)
        factor = 2.0 * np.arctan2(s, qw) / s
    return np.array([factor * qx, factor * qy, factor * qz])


def _value(x):
    return x.value() if hasattr(x, "value") else x
