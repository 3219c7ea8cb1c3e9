"""Point-to-plane alignment of depth frames (systems/depth_alignment.py), on depth maps
ray-cast from a room of planes, with a textureless colour image."""

import numpy as np
import pytest

from systems.dense_odometry import DenseOdometryParams, estimate_motion_prepared, prepare_frame, rotation_angle
from systems.depth_alignment import (DepthAlignmentParams, back_project, depth_usable, estimate_motion_depth,
                                     structure_ratio, surface_normals)

W, H, F = 320, 240, 260.0
K = np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1.0]])
FLOOR, FRONT_WALL, LEFT_WALL = ((0.0, 0.0, 1.0), 0.0), ((1.0, 0.0, 0.0), 3.0), ((0.0, 1.0, 0.0), 1.2)
BLANK = np.full((H, W), 128, np.uint8)
DENSE, DEPTH = DenseOdometryParams(), DepthAlignmentParams()


def camera_pose(yaw: float, x: float) -> np.ndarray:
    """T_WC of a camera 1 m above the floor looking along +x_W, pitched 30 deg down,
    turned by ``yaw`` about z_W and moved ``x`` along x_W."""
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p = np.radians(30.0)
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    looking_along_x = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]])  # x_C, y_C, z_C in W
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rz @ Ry @ looking_along_x, [x, 0.2, 1.0]
    return T


def room_depth(T_WC: np.ndarray, planes) -> np.ndarray:
    """Depth (along the optical axis) of the nearest plane n . p = c hit by each pixel's ray."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([(u - K[0, 2]) / F, (v - K[1, 2]) / F, np.ones((H, W))])  # z_C = 1
    d = np.einsum("ij,jhw->ihw", T_WC[:3, :3], rays)
    depth = np.full((H, W), np.inf)
    for n, c in planes:
        n = np.asarray(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (c - n @ T_WC[:3, 3]) / np.einsum("i,ihw->hw", n, d)
        depth = np.minimum(depth, np.where(np.isfinite(s) & (s > 0), s, np.inf))
    return np.where(np.isfinite(depth), depth, np.nan).astype(np.float32)


def frames(planes, motion=(0.02, 0.03)):
    T0, T1 = camera_pose(0.0, 0.0), camera_pose(*motion)
    reference = prepare_frame(BLANK, room_depth(T0, planes), K, DENSE)
    current = prepare_frame(BLANK, room_depth(T1, planes), K, DENSE)
    return reference, current, np.linalg.inv(T1) @ T0  # T_cur_ref: reference points into current


def test_a_blank_view_of_a_room_is_aligned_by_its_depth():
    reference, current, T_true = frames([FLOOR, FRONT_WALL, LEFT_WALL])
    assert estimate_motion_prepared(reference, current, DENSE).reason == "no texture"
    result = estimate_motion_depth(reference, current, DENSE, DEPTH, np.eye(4))
    assert result.valid, result.reason
    np.testing.assert_allclose(result.T_cur_ref[:3, 3], T_true[:3, 3], atol=1e-3)
    assert rotation_angle(result.T_cur_ref[:3, :3].T @ T_true[:3, :3]) < np.radians(0.02)
    assert np.all(np.isfinite(result.covariance)) and np.all(np.diag(result.covariance) > 0)


@pytest.mark.parametrize("planes", [[FLOOR], [FLOOR, FRONT_WALL]], ids=["plane", "floor_and_wall"])
def test_a_scene_that_does_not_fix_the_motion_is_rejected(planes):
    """A plane fixes 3 degrees of freedom, a floor and one wall 5: no valid estimate
    (here the normal matrix is singular already; the structure ratio's own test is the
    next one)."""
    reference, current, _ = frames(planes)
    result = estimate_motion_depth(reference, current, DENSE, DEPTH, np.eye(4))
    assert not result.valid and result.reason == "no structure"
    assert np.all(np.isinf(np.diag(result.covariance)))


def test_implausible_motion_weak_structure_and_missing_depth_are_failures():
    reference, current, _ = frames([FLOOR, FRONT_WALL, LEFT_WALL])  # 0.03 m and 1.1 deg
    tight = DenseOdometryParams(max_translation_m=0.01)
    assert estimate_motion_depth(reference, current, tight, DEPTH, np.eye(4)).reason == "implausible motion"
    # the room fixes every direction, but not to a ratio of 0.5: the structure test says so
    strict = DepthAlignmentParams(min_structure=0.5)
    assert estimate_motion_depth(reference, current, DENSE, strict, np.eye(4)).reason == "no structure"
    no_depth = prepare_frame(BLANK, None, K, DENSE)
    assert estimate_motion_depth(reference, no_depth, DENSE, DEPTH, np.eye(4)).reason == "too few valid pixels"
    assert not depth_usable(no_depth, DENSE, DEPTH)
    assert depth_usable(reference, DENSE, DEPTH)


def test_normals_by_hand():
    """A fronto-parallel plane at 2 m: every interior normal is -z_C (facing the camera);
    the border and a depth edge have none."""
    depth = np.full((20, 30), 2.0, np.float32)
    depth[:, 15:] = 3.0  # a step of 1 m between columns 14 and 15
    P = back_project(depth, K)
    X, n = surface_normals(P, 1, DEPTH)  # the interior pixels: (row, col) at [:, row - 1, col - 1]
    assert X.shape == n.shape == (3, 18, 28)
    np.testing.assert_allclose(n[:, 4, 4], [0.0, 0.0, -1.0], atol=1e-6)
    assert np.all(np.isnan(n[:, 4, 13])) and np.all(np.isnan(n[:, 4, 14]))  # beside the edge
    np.testing.assert_allclose(X[:, 4, 4], P[:, 5, 5])
    np.testing.assert_allclose(P[:, 0, 0], [2.0 * (0 - K[0, 2]) / F, 2.0 * (0 - K[1, 2]) / F, 2.0], rtol=1e-6)
    # every other pixel: the same normals where the grid meets them
    X2, n2 = surface_normals(P, 2, DEPTH)
    np.testing.assert_array_equal(X2, X[:, ::2, ::2])
    np.testing.assert_array_equal(n2, n[:, ::2, ::2])


def test_structure_ratio_by_hand():
    assert structure_ratio(np.eye(6), 1.0) == pytest.approx(1.0)
    # rotation block in rad^2 scaled by the mean depth squared: 4 m^2 -> 1 against 1
    H = np.diag([4.0, 4.0, 4.0, 1.0, 1.0, 1.0])
    assert structure_ratio(H, 2.0) == pytest.approx(1.0)
    assert structure_ratio(np.diag([1.0, 1, 1, 1, 1, 0]), 1.0) == 0.0


@pytest.mark.parametrize("field, value", [("max_points_per_level", 3), ("max_residual_m", 0.0),
                                          ("min_incidence", 1.0), ("min_structure", float("nan"))])
def test_invalid_params_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        DepthAlignmentParams(**{field: value}).validate()
