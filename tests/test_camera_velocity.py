"""Eqs. 10-13 (paper Sec. IV): quadrotor velocity in H from consecutive camera poses.

The rigid-motion tests generate the true camera poses at k-1 and k by integrating a
constant body twist of Q exactly (matrix exponential of the twist) and check the
recovered ^H v_Q against the exact value of the first-order difference of eq. 10:

    eq. 10 output = V(-dT omega_C) ^C v_C,   V(a) = int_0^1 Exp(s a) ds
                  = (I - (dT/2)[omega_C]_x + (dT^2/6)[omega_C]_x^2 - ...) ^C v_C

(the mean camera velocity over [k-1, k], expressed in C_k), so after eq. 12 the error in
Q is e_Q = (V(-dT omega) - I) u with u = ^Q v_Q + omega x ^Q p_C, i.e.
e_Q = -(dT/2) omega x u + r, |r| <= (dT^2/6) |omega|^2 |u|.
"""

import math

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from scipy.linalg import expm

from systems import frames as F
from systems.camera_velocity import (yaw_change_from_camera_poses, v_C_from_v_Q, v_Ck_from_camera_poses,
                                     v_H_from_camera_poses, v_Q_from_v_C)
from systems.frames import v_H_from_v_Q

DEG = math.pi / 180.0
PHI, THETA, PSI = 5.0 * DEG, -3.0 * DEG, 20.0 * DEG  # attitude of Q at step k
V_H = np.array([0.5, -0.2, 0.1])  # ^H v_Q at step k, m/s
OMEGA = np.array([0.1, -0.2, 0.8])  # ^Q omega_Q, rad/s (constant)
R_QC = F.R_QC(45.0 * DEG, 30.0 * DEG)  # default mount: 45 deg right, 30 deg down
P_QC = np.array([0.11, 0.11, 0.03])
DT = 1.0 / 30.0


def _pose(R, p):
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


def _twist(omega, v):
    """4x4 matrix of the body twist (omega, v): X(t) = X(0) expm(t * twist)."""
    T = np.zeros((4, 4))
    T[:3, :3], T[:3, 3] = F.skew(omega), v
    return T


def _camera_poses(dT, v_Q, omega, phi=PHI, theta=THETA):
    """(R_C0Ck, p_C0Ck, p_C0Ckm1) for a constant body twist of Q over [k-1, k]."""
    X_WQk = _pose(F.R_WQ(phi, theta, PSI), [1.0, 2.0, 1.5])
    X_WQkm1 = X_WQk @ expm(-dT * _twist(omega, v_Q))
    X_QC = _pose(R_QC, P_QC)
    X_WC0 = _pose(F.R_WQ(0.2, -0.1, 1.0) @ R_QC, [0.3, -0.4, 1.2])  # an earlier frame
    X_C0W = np.linalg.inv(X_WC0)
    X_C0Ck, X_C0Ckm1 = X_C0W @ X_WQk @ X_QC, X_C0W @ X_WQkm1 @ X_QC
    return X_C0Ck[:3, :3], X_C0Ck[:3, 3], X_C0Ckm1[:3, 3]


def _estimate_H(dT, v_Q=None, omega=OMEGA):
    v_Q = F.v_Q_from_v_H(V_H, PHI, THETA) if v_Q is None else v_Q
    R_C0Ck, p_k, p_km1 = _camera_poses(dT, v_Q, omega)
    return v_H_from_camera_poses(R_C0Ck, p_k, p_km1, dT, omega, PHI, THETA, R_QC, P_QC)


def test_default_mount_columns_by_hand():
    # z_C = (cos30 cos45, cos30 sin45, sin30), x_C = (-sin45, cos45, 0), y_C = z_C x x_C.
    s2, s6 = math.sqrt(2.0), math.sqrt(6.0)
    np.testing.assert_allclose(R_QC[:, 2], [s6 / 4, s6 / 4, 0.5], atol=1e-15)
    np.testing.assert_allclose(R_QC[:, 0], [-s2 / 2, s2 / 2, 0.0], atol=1e-15)
    np.testing.assert_allclose(R_QC[:, 1], [-s2 / 4, -s2 / 4, math.sqrt(3.0) / 2], atol=1e-15)


def test_eq10_direction_convention_by_hand():
    # C_k is C_0 turned by +90 deg about z: x_Ck = y_C0. Moving 0.1 m along y_C0 in
    # 0.1 s is 1 m/s along x_Ck.
    v = v_Ck_from_camera_poses(F.R_z(math.pi / 2), [0.5, 0.1, 0.2], [0.5, 0.0, 0.2], 0.1)
    np.testing.assert_allclose(v, [1.0, 0.0, 0.0], atol=1e-15)


def test_pure_translation_by_hand():
    # ^Q v_Q = (1, 0, 0) m/s, omega = 0: in C the camera moves along the first row of
    # R_C^Q = (x_C[0], y_C[0], z_C[0]) = (-sqrt2/2, -sqrt2/4, sqrt6/4) (exact for any dT).
    s2, s6 = math.sqrt(2.0), math.sqrt(6.0)
    v_C = np.array([-s2 / 2, -s2 / 4, s6 / 4])
    np.testing.assert_allclose(v_C_from_v_Q([1.0, 0.0, 0.0], np.zeros(3), R_QC, P_QC), v_C,
                               atol=1e-15)
    # Poses with C_0 = C_{k-1}: R = I, p_k = dT v_C.
    v_Ck = v_Ck_from_camera_poses(np.eye(3), DT * v_C, np.zeros(3), DT)
    np.testing.assert_allclose(v_Ck, v_C, atol=1e-14)
    np.testing.assert_allclose(v_Q_from_v_C(v_Ck, np.zeros(3), R_QC, P_QC), [1, 0, 0],
                               atol=1e-14)
    # Pitched 10 deg nose-up: forward body motion climbs (-z in NED H).
    theta = 10.0 * DEG
    v_H = v_H_from_camera_poses(np.eye(3), DT * v_C, np.zeros(3), DT, np.zeros(3), 0.0,
                                theta, R_QC, P_QC)
    np.testing.assert_allclose(v_H, [math.cos(theta), 0.0, -math.sin(theta)], atol=1e-14)


def test_pure_rotation_about_z_Q_by_hand():
    # omega = (0, 0, 1) rad/s, ^Q v_Q = 0: the camera moves only through the lever arm,
    # omega x p_C = (-0.11, 0.11, 0), which is sqrt2 * 0.11 along x_C (image right).
    r = 1.0
    omega = np.array([0.0, 0.0, r])
    v_C = v_C_from_v_Q(np.zeros(3), omega, R_QC, P_QC)
    np.testing.assert_allclose(v_C, [0.11 * math.sqrt(2.0), 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(v_Q_from_v_C(v_C, omega, R_QC, P_QC), np.zeros(3), atol=1e-15)
    # Without the lever-arm term the rotation would read as a translation:
    np.testing.assert_allclose(R_QC @ v_C, [-0.11, 0.11, 0.0], atol=1e-15)
    # Finite dT, poses by hand (C_0 = C_{k-1}, d = r dT): the camera turns by R_z(d) about
    # z_Q, R_{C_k}^{C_0} = R_C^Q R_z(d) R_Q^C and ^{C_0}p_{C_k} = R_C^Q (R_z(d) - I) p_C.
    # Then eq. 12 gives (I - R_z(-d)) p_C / dT - omega x p_C
    # = 0.11 ((1 - cos d - sin d)/dT + r, (1 - cos d + sin d)/dT - r, 0).
    d = r * DT
    R_C0Ck = R_QC.T @ F.R_z(d) @ R_QC
    p_C0Ck = R_QC.T @ (F.R_z(d) - np.eye(3)) @ P_QC
    v_Ck = v_Ck_from_camera_poses(R_C0Ck, p_C0Ck, np.zeros(3), DT)
    v_Q = v_Q_from_v_C(v_Ck, omega, R_QC, P_QC)
    c, s = math.cos(d), math.sin(d)
    expected = 0.11 * np.array([(1 - c - s) / DT + r, (1 - c + s) / DT - r, 0.0])
    np.testing.assert_allclose(v_Q, expected, atol=1e-14)
    # = (V(-dT w) - I)(w x p) = -(dT/2) w x (w x p) + (dT^2/6) w x (w x (w x p)) + O(dT^3)
    # = (dT/2) r^2 (p_x, p_y, 0) + (dT^2/6) r^3 (p_y, -p_x, 0): 1.8 mm/s + 20 um/s.
    series = DT / 2 * r ** 2 * np.array([0.11, 0.11, 0.0]) \
        + DT ** 2 / 6 * r ** 3 * np.array([0.11, -0.11, 0.0])
    np.testing.assert_allclose(v_Q, series, atol=1e-6)


def test_eq11_and_eq12_are_inverse():
    v_Q = np.array([0.3, -0.7, 0.2])
    v_C = v_C_from_v_Q(v_Q, OMEGA, R_QC, P_QC)
    np.testing.assert_allclose(v_Q_from_v_C(v_C, OMEGA, R_QC, P_QC), v_Q, atol=1e-15)


def test_eq13_is_R_HQ():
    v_Q = np.array([0.3, -0.7, 0.2])
    np.testing.assert_allclose(v_H_from_v_Q(v_Q, PHI, THETA), F.R_HQ(PHI, THETA) @ v_Q,
                               atol=1e-15)


def _expected_error_Q(dT, v_Q, omega):
    u = v_Q + np.cross(omega, P_QC)
    V = expm(np.block([[-dT * F.skew(omega), u[:, None]], [np.zeros((1, 4))]]))[:3, 3]
    return V - u, u  # (V(-dT omega) - I) u


def test_rigid_motion_recovers_v_H_with_the_predicted_first_order_error():
    v_Q = F.v_Q_from_v_H(V_H, PHI, THETA)
    v_H_hat = _estimate_H(DT)
    err_H = v_H_hat - V_H
    # Exact value of the first-order difference:
    e_Q, u = _expected_error_Q(DT, v_Q, OMEGA)
    np.testing.assert_allclose(err_H, F.R_HQ(PHI, THETA) @ e_Q, atol=1e-12)
    # Its first-order term -(dT/2) omega x u, with the bound on the remainder:
    first_order = -DT / 2 * np.cross(OMEGA, u)
    bound = DT ** 2 / 6 * (OMEGA @ OMEGA) * np.linalg.norm(u)
    assert np.linalg.norm(e_Q - first_order) <= bound  # ~8e-5 m/s
    # At 30 Hz: < 1 cm/s for these 0.55 m/s and 0.83 rad/s.
    assert 0.005 < np.linalg.norm(err_H) < 0.01
    # First-order convergence: halving dT halves the error; tiny dT recovers v_H.
    assert np.linalg.norm(_estimate_H(DT / 2) - V_H) == pytest.approx(
        np.linalg.norm(err_H) / 2, rel=0.02)
    np.testing.assert_allclose(_estimate_H(1e-5), V_H, atol=5e-6)


def test_omitting_the_lever_arm_errs_by_omega_x_p_C():
    v_Q = F.v_Q_from_v_H(V_H, PHI, THETA)
    lever_Q = np.cross(OMEGA, P_QC)  # (-0.094, 0.085, 0.033) m/s
    np.testing.assert_allclose(lever_Q, [-0.094, 0.085, 0.033], atol=1e-15)
    for dT, tol in [(1e-5, 5e-6), (DT, 0.01)]:
        R_C0Ck, p_k, p_km1 = _camera_poses(dT, v_Q, OMEGA)
        v_Ck = v_Ck_from_camera_poses(R_C0Ck, p_k, p_km1, dT)
        without = F.R_HQ(PHI, THETA) @ (R_QC @ v_Ck)  # eq. 12 without - omega x p_C
        np.testing.assert_allclose(without - V_H, F.R_HQ(PHI, THETA) @ lever_Q, atol=tol)
        with_lever = v_H_from_camera_poses(R_C0Ck, p_k, p_km1, dT, OMEGA, PHI, THETA,
                                           R_QC, P_QC)
        np.testing.assert_allclose(without - with_lever, F.R_HQ(PHI, THETA) @ lever_Q,
                                   atol=1e-12)
    # The lever-arm error (0.13 m/s) is much larger than the discretisation error (8 mm/s).
    assert np.linalg.norm(lever_Q) > 10 * np.linalg.norm(_estimate_H(DT) - V_H)


def test_bad_delta_T_raises():
    for dT in (0.0, -DT, math.nan, math.inf):
        with pytest.raises(ValueError, match="Delta T"):
            v_Ck_from_camera_poses(np.eye(3), np.zeros(3), np.zeros(3), dT)


def test_autodiff_passes_through():
    a = AutoDiffXd(0.5, [1.0])
    v_Q = np.array([a, 0.0 * a, 0.0 * a])
    v_C = v_C_from_v_Q(v_Q, OMEGA, R_QC, P_QC)
    back = v_Q_from_v_C(v_C, OMEGA, R_QC, P_QC)
    v_H = v_H_from_v_Q(back, PHI, THETA)
    assert v_H.dtype == object
    np.testing.assert_allclose([x.derivatives()[0] for x in v_H],
                               F.R_HQ(PHI, THETA)[:, 0], atol=1e-15)


def test_yaw_change_from_camera_poses_recovers_the_yaw_between_tilted_poses():
    """Two body attitudes (phi, theta, psi) -> camera poses in C_0 -> psi_k - psi_{k-1}."""
    R_QC = F.R_QC(math.radians(45.0), math.radians(30.0))
    a, b = (0.1, -0.05, 0.3), (0.12, -0.02, 0.3 + 0.04)
    R_C0 = (F.R_WQ(*a) @ R_QC).T  # world -> C_0 at attitude a
    R_C0Ckm1, R_C0Ck = R_C0 @ F.R_WQ(*a) @ R_QC, R_C0 @ F.R_WQ(*b) @ R_QC
    d_psi = yaw_change_from_camera_poses(R_C0Ckm1, R_C0Ck, R_QC, a[:2], b[:2])
    assert d_psi == pytest.approx(0.04, abs=1e-12)
    assert yaw_change_from_camera_poses(R_C0Ck, R_C0Ckm1, R_QC, b[:2], a[:2]) == pytest.approx(-0.04, abs=1e-12)
