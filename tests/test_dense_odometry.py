"""Dense RGB-D odometry (paper Sec. IV, ref. [19]): systems/dense_odometry.py.

Frame pairs are rendered from our arena with a Drake RgbdSensor at known poses (noise-free
depth); the estimate must match the known relative motion.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from analysis.bench_odometry import ArenaCamera, opencv_depth, opencv_odometry
from systems.depth_noise import DepthNoiseParams, corrupt_depth
from systems.dense_odometry import (
    DenseOdometry,
    DenseOdometryParams,
    downsample_depth,
    downsample_intensity,
    estimate_motion,
    estimate_motion_prepared,
    prepare_frame,
    rotation_angle,
    scale_intrinsics,
    se3_exp,
    student_t_scale,
    student_t_weights,
)

# An untextured grey box (added only for these tests), its -y face at y = -3.0.
PLAIN_BOX = (RigidTransform([2.0, -3.6, 0.6]), (1.2, 1.2, 1.2))


def _camera_pose(p_WC, pitch_deg: float, yaw_deg: float) -> RigidTransform:
    """Camera (x right, y down, z optical axis) at p_WC, heading `yaw`, `pitch` down."""
    pitch, yaw = np.radians(pitch_deg), np.radians(yaw_deg)
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    return RigidTransform(RotationMatrix(np.column_stack([right, np.cross(forward, right), forward])), p_WC)


VIEWS = {
    # 1 m above the floor, 30 deg down: the obstacle column 1.5 m ahead, carpet before it.
    "obstacle": _camera_pose([-1.45, -0.2, 1.0], 30.0, 0.0),
    # 1 m above the floor, 30 deg down: carpet 1.7-3 m ahead and the north wall 2.5 m away.
    "north_wall": _camera_pose([2.5, 1.0, 1.0], 30.0, 0.0),
}
# Motion of the second camera in the first one's frame: a few cm and 1-3 deg.
MOTIONS = {
    "obstacle": RigidTransform(RollPitchYaw(np.radians([1.0, -1.5, 2.0])), [0.03, -0.02, 0.015]),
    "north_wall": RigidTransform(RollPitchYaw(np.radians([-2.0, 1.0, 0.5])), [-0.02, 0.01, 0.04]),
}


@pytest.fixture(scope="module", autouse=True)
def texture_cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("UAVDIAGRAM_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def camera():
    return ArenaCamera(plain_box=PLAIN_BOX)


@pytest.fixture(scope="module")
def pairs(camera):
    """name -> (gray0, depth0, gray1, depth1, T_cur_ref true)."""
    out = {}
    for name, X_WC0 in VIEWS.items():
        X_WC1 = X_WC0 @ MOTIONS[name]
        g0, d0 = camera.render(X_WC0)
        g1, d1 = camera.render(X_WC1)
        out[name] = (g0, d0, g1, d1, (X_WC1.inverse() @ X_WC0).GetAsMatrix4())
    return out


def _errors(T_est, T_true):
    E = np.linalg.inv(T_est) @ T_true
    return np.linalg.norm(E[:3, 3]), np.degrees(rotation_angle(E[:3, :3]))


@pytest.mark.parametrize("name", sorted(VIEWS))
def test_known_motion_recovered(camera, pairs, name):
    g0, d0, g1, d1, T_true = pairs[name]
    assert np.isfinite(d0).mean() > 0.9  # textured surfaces within the camera's range
    result = estimate_motion(g0, d0, g1, camera.K, current_depth=d1)
    assert result.valid, result.reason
    trans, rot = _errors(result.T_cur_ref, T_true)
    # measured: 0.3-0.5 mm, 0.005-0.01 deg
    assert trans < 0.002 and rot < 0.1, (trans, rot)
    assert result.num_pixels > 10000 and result.iterations >= 3
    assert result.covariance.shape == (6, 6) and np.all(np.isfinite(result.covariance))
    assert np.all(np.linalg.eigvalsh(result.covariance) > 0)
    # order (omega, v): the rotational standard deviations are in rad, translational in m
    assert np.sqrt(np.diag(result.covariance)).max() < 0.01


@pytest.mark.parametrize("name", sorted(VIEWS))
def test_an_exposure_step_is_compensated(camera, pairs, name):
    # the current frame 1/2 EV brighter: the auto exposure's step after a 1 EV change of
    # the view (half the error per frame, systems/color_noise.py)
    g0, d0, g1, d1, T_true = pairs[name]
    brighter = np.clip(np.rint(g1 * 2 ** 0.5), 0, 255).astype(np.uint8)
    steady = _errors(estimate_motion(g0, d0, g1, camera.K, current_depth=d1).T_cur_ref, T_true)[0]
    errors = {}
    for compensate in (True, False):
        params = DenseOdometryParams(exposure_compensation=compensate)
        result = estimate_motion(g0, d0, brighter, camera.K, params, current_depth=d1)
        errors[compensate] = _errors(result.T_cur_ref, T_true)[0] if result.valid else np.inf
    # measured: 0.22-0.30 mm with the gain as without the step; 2.2-91 mm without it
    assert errors[True] < 1.5 * steady and errors[True] < 5e-4, (errors, steady)
    assert errors[False] > 5 * errors[True], errors


def test_noisy_depth_still_accurate(camera, pairs):
    """Structured-light depth noise and quantisation (systems/depth_noise.py)."""
    g0, d0, g1, d1, T_true = pairs["north_wall"]
    noise = DepthNoiseParams(seed=3)
    n0 = corrupt_depth(d0, noise, np.random.default_rng([3, 0]))
    n1 = corrupt_depth(d1, noise, np.random.default_rng([3, 1]))
    result = estimate_motion(g0, n0, g1, camera.K, current_depth=n1)
    assert result.valid, result.reason
    trans, rot = _errors(result.T_cur_ref, T_true)
    assert trans < 0.005 and rot < 0.2, (trans, rot)  # measured: 0.2-0.4 mm, 0.006-0.014 deg


def test_same_convention_as_opencv(camera, pairs):
    """T_cur_ref is OpenCV's Rt of compute(src=reference, dst=current)."""
    g0, d0, g1, d1, T_true = pairs["obstacle"]
    odometry = opencv_odometry(camera.K)
    f0 = cv2.OdometryFrame(depth=opencv_depth(d0), image=g0)
    f1 = cv2.OdometryFrame(depth=opencv_depth(d1), image=g1)
    odometry.prepareFrames(f0, f1)
    ok, Rt = odometry.compute(f0, f1)
    assert ok
    ours = estimate_motion(g0, d0, g1, camera.K, current_depth=d1).T_cur_ref
    trans, rot = _errors(ours, np.asarray(Rt))
    assert trans < 0.003 and rot < 0.1


def test_initial_guess_and_prepared_frames(camera, pairs):
    g0, d0, g1, d1, T_true = pairs["north_wall"]
    params = DenseOdometryParams()
    ref, cur = prepare_frame(g0, d0, camera.K, params), prepare_frame(g1, d1, camera.K, params)
    plain = estimate_motion_prepared(ref, cur, params)
    T_init = np.eye(4)
    T_init[:3, :3] = T_true[:3, :3]  # a gyro-like rotation-only guess
    guided = estimate_motion_prepared(ref, cur, params, T_init=T_init)
    assert guided.valid and plain.valid
    for result in (plain, guided):
        trans, rot = _errors(result.T_cur_ref, T_true)
        assert trans < 0.002 and rot < 0.1
    # the reference data are cached and re-used
    assert ref.levels[params.finest_level].reference is not None
    tracker = DenseOdometry(camera.K, params)
    assert tracker.track(g0, d0) is None
    tracked = tracker.track(g1, d1)
    assert tracked.valid and np.allclose(tracked.T_cur_ref, plain.T_cur_ref, atol=1e-9)


def test_full_resolution_with_more_points_than_one_remap(camera, pairs):
    """Input resolution, every pixel above min_gradient: more reference points per level
    than one OpenCV remap call takes."""
    g0, d0, g1, d1, T_true = pairs["north_wall"]
    params = DenseOdometryParams(finest_level=0, max_pixels_per_level=10**6)
    reference = prepare_frame(g0, d0, camera.K, params)
    assert reference.reference_level(0).size > 32766
    result = estimate_motion_prepared(reference, prepare_frame(g1, d1, camera.K, params), params)
    assert result.valid, result.reason
    trans, rot = _errors(result.T_cur_ref, T_true)
    assert trans < 0.002 and rot < 0.1, (trans, rot)


def test_identity_on_identical_frames(camera, pairs):
    g0, d0, *_ = pairs["obstacle"]
    result = estimate_motion(g0, d0, g0, camera.K, current_depth=d0)
    assert result.valid, result.reason
    assert np.abs(result.T_cur_ref - np.eye(4)).max() < 1e-6


def _assert_clean_failure(result, reason):
    assert not result.valid
    assert result.reason == reason
    assert np.all(np.isfinite(result.T_cur_ref))
    assert result.covariance.shape == (6, 6)


def test_textureless_view_fails_cleanly(camera):
    # 0.4 m in front of the plain box's -y face, looking at it (-y), level
    X_WC = _camera_pose([2.0, -2.6, 0.6], 0.0, -90.0)
    gray, depth = camera.render(X_WC)
    assert np.isfinite(depth).all() and abs(np.median(depth) - 0.4) < 0.01
    assert gray.std() < 1.0  # the view is one flat grey face
    gray1, depth1 = camera.render(X_WC @ RigidTransform([0.01, 0.0, 0.0]))
    _assert_clean_failure(estimate_motion(gray, depth, gray1, camera.K, current_depth=depth1), "no texture")


def test_constant_image_fails_cleanly():
    K = np.array([[288.6, 0, 119.5], [0, 288.6, 159.5], [0, 0, 1]])
    gray = np.full((320, 240), 128, np.uint8)
    depth = np.full((320, 240), 2.0, np.float32)
    _assert_clean_failure(estimate_motion(gray, depth, gray, K), "no texture")
    # the check is before the optimisation; with it disabled the singular system is caught
    params = DenseOdometryParams(min_textured_fraction=0.0, min_gradient=0.0)
    _assert_clean_failure(estimate_motion(gray, depth, gray, K, params), "no texture")


@pytest.mark.parametrize("bad", [np.nan, 0.0, np.inf, -1.0])
def test_all_invalid_depth_fails_cleanly(camera, pairs, bad):
    g0, _, g1, _, _ = pairs["obstacle"]
    depth = np.full(g0.shape, bad, np.float32)
    _assert_clean_failure(estimate_motion(g0, depth, g1, camera.K), "too few valid pixels")


def test_mostly_invalid_depth_fails_cleanly(camera, pairs):
    g0, d0, g1, d1, _ = pairs["obstacle"]
    depth = np.full_like(d0, np.nan)
    depth[:20, :20] = d0[:20, :20]  # 400 of 76800 pixels
    _assert_clean_failure(estimate_motion(g0, depth, g1, camera.K, current_depth=d1), "too few valid pixels")


def test_implausible_motion_flagged(camera, pairs):
    g0, d0, g1, d1, _ = pairs["obstacle"]  # 3.9 cm
    result = estimate_motion(g0, d0, g1, camera.K, DenseOdometryParams(max_translation_m=0.01), current_depth=d1)
    _assert_clean_failure(result, "implausible motion")


def test_intensity_pyramid_is_2x2_mean():
    image = np.arange(20, dtype=np.uint8).reshape(4, 5)  # odd column dropped
    expected = np.array([[(0 + 1 + 5 + 6) / 4, (2 + 3 + 7 + 8) / 4],
                         [(10 + 11 + 15 + 16) / 4, (12 + 13 + 17 + 18) / 4]])
    np.testing.assert_allclose(downsample_intensity(image), expected)


def test_depth_pyramid_ignores_invalid_pixels():
    n = np.nan
    depth = np.array([[1.0, 2.0, n, n, 1.0, n, 4.0, 3.0],
                      [3.0, 4.0, n, n, n, n, 2.0, 1.0],
                      [2.0, 9.0, 5.0, n, n, n, n, n],
                      [8.0, 1.0, n, 7.0, n, n, n, n]], np.float32)
    # blocks: {1,2,3,4} -> lower median 2; none -> NaN; {1} -> 1; {4,3,2,1} -> 2;
    #         {2,9,8,1} -> 2; {5,7} -> 5 (the nearer); none; none
    expected = np.array([[2.0, n, 1.0, 2.0], [2.0, 5.0, n, n]], np.float32)
    np.testing.assert_array_equal(downsample_depth(depth), expected)


def test_intrinsics_scaled_per_level():
    K = np.array([[288.0, 0, 119.5], [0, 290.0, 159.5], [0, 0, 1]])
    np.testing.assert_allclose(scale_intrinsics(K), [[144.0, 0, 59.5], [0, 145.0, 79.5], [0, 0, 1]])


def test_student_t_weights_and_scale():
    nu = 5.0
    np.testing.assert_allclose(student_t_weights(np.array([0.0, 2.0, 4.0, -6.0]), 2.0, nu),
                               [6 / 5, 6 / 6, 6 / 9, 6 / 14])
    # |r| = c everywhere: sigma^2 = (nu + 1) c^2 / (nu + c^2 / sigma^2) has the fixed point sigma = c
    assert student_t_scale(np.full(1000, 3.0, np.float32), nu, sigma0=5.0, tol=1e-6, max_iterations=200) \
        == pytest.approx(3.0, rel=1e-4)
    # fixed point: sigma^2 = mean(w r^2)
    r = np.random.default_rng(1).standard_t(nu, 5000) * 4.0
    sigma = student_t_scale(r, nu, sigma0=5.0, tol=1e-9, max_iterations=500)
    assert sigma**2 == pytest.approx(np.mean(student_t_weights(r, sigma, nu) * r**2), rel=1e-6)
    assert sigma == pytest.approx(4.0, rel=0.1)  # the scale of the generating distribution


@pytest.mark.parametrize("start", [0.01, 0.3, 3.0, 100.0])
def test_student_t_scale_from_far_starts(start):
    """The same fixed point from any start (Newton steps, safeguarded), also with
    zero-padded residuals counted by ``count``."""
    nu = 5.0
    r = (np.random.default_rng(2).standard_t(nu, 4000) * 6.0).astype(np.float32)
    sigma = student_t_scale(r, nu, sigma0=6.0, tol=1e-6, max_iterations=200)
    assert student_t_scale(r, nu, sigma0=6.0 * start, tol=1e-6, max_iterations=200) == pytest.approx(sigma, rel=1e-5)
    padded = np.concatenate([r, np.zeros(1000, np.float32)])
    assert student_t_scale(padded, nu, sigma0=6.0 * start, tol=1e-6, max_iterations=200, count=r.size) \
        == pytest.approx(sigma, rel=1e-5)
    assert student_t_scale(np.zeros(100, np.float32), nu, sigma0=6.0 * start) == pytest.approx(1e-3)  # min_scale


def test_se3_exp():
    xi = np.array([0.1, -0.2, 0.3, 0.5, -0.1, 0.2])
    T = se3_exp(xi)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(se3_exp(-xi), np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(se3_exp(np.r_[0, 0, 0, 1.0, 2.0, 3.0])[:3, 3], [1, 2, 3])


@pytest.mark.parametrize("field, value", [("nu", 0.0), ("num_levels", 0), ("max_rotation_rad", 4.0),
                                          ("min_valid_fraction", 1.5), ("occlusion_tolerance_m", -0.1)])
def test_params_validate_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        DenseOdometryParams(**{field: value}).validate()


def test_bad_shapes_raise():
    K = np.eye(3)
    with pytest.raises(ValueError, match="depth shape"):
        prepare_frame(np.zeros((64, 64)), np.zeros((32, 64)), K)
    with pytest.raises(ValueError, match="K"):
        prepare_frame(np.zeros((64, 64)), np.zeros((64, 64)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="2-D"):
        prepare_frame(np.zeros((64, 64, 3)), np.zeros((64, 64)), K)
