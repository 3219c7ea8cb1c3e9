"""Camera motion from depth alone: point-to-plane alignment of two RGB-D frames, the
geometric term of dense RGB-D odometry (Kerl, Sturm, Cremers, "Dense visual SLAM for
RGB-D cameras", IROS 2013, extending ref. [19] of the paper, Sec. IV).

Where the colour image has no texture (a blank view, a failed exposure) the photometric
error of :mod:`systems.dense_odometry` constrains nothing, but the depth camera still
sees the room's shape. For every reference pixel p_i of an even grid (about twice
``max_points_per_level`` of them) with a valid depth and a surface normal n_i (from the cross product of the back-projected neighbours), the residual is
the distance of the current frame's measured point from the reference tangent plane,

    r_i(T) = n_i . (T^-1 Y_i(T) - X_i) = (R n_i) . (Y_i(T) - (R X_i + t)),

X_i = z_i K^-1 [p_i; 1], Y_i(T) the current depth back-projected at the pixel nearest
to pi(T X_i) (projective association, as KinectFusion). In the inverse-compositional
form of ``dense_odometry`` (T = T_true exp(d), the step T <- T exp(d)^-1), T^-1 Y_i is
exp(-d) applied to the reference's surface point, so r_i = n_i . (exp(-d) X_i - X_i):
the Jacobian -(X_i x n_i, n_i) at d = 0 is built once per reference frame and level. The same Student-t weights, Gauss-Newton (``dense_odometry._gauss_newton``),
coarse-to-fine levels, stopping rules and plausibility bounds apply.

A scene that does not fix all six degrees of freedom (a single plane fixes three) is
rejected: J J^T of the finest level's matched points (unweighted: the geometry, not the
robust weights of one iteration), its rotation block scaled by the mean depth to metres,
must have a smallest-to-largest eigenvalue ratio of at least ``min_structure``.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from systems.dense_odometry import (DenseOdometryParams, FrameLevel, OdometryResult, PreparedFrame,
                                    _Evaluation, _invalid, _sample, coarse_to_fine, student_t_scale)


@dataclass
class DepthAlignmentParams:
    """Parameters of :func:`estimate_motion_depth` (the photometric ones, levels,
    iterations, Student-t and plausibility, come from :class:`DenseOdometryParams`)."""

    max_points_per_level: int = 1500
    """Reference pixels per level at most [pixels] (an even subsample of those with a
    normal): six unknowns need few, well-spread points (``analysis/bench_odometry.py``
    with the joint alignment, docs/design.md: 1500 against 3000 points, the same drift
    within 15 % for 6 ms less per frame; 800 raised it by up to 20 %)."""
    max_residual_m: float = 0.1
    """A correspondence farther than this from the tangent plane is not one [m]."""
    max_depth_step: float = 0.05
    """No normal where a neighbour's depth differs by more than this fraction of the
    depth (a depth edge, not a surface)."""
    min_incidence: float = 0.2
    """No normal where the surface is seen more grazing than this |cos| of the angle
    between the viewing ray and the normal (noisy depth)."""
    initial_scale_m: float = 0.01
    """Start of the Student-t scale iteration at the coarsest level [m]."""
    min_scale_m: float = 1e-4
    """Floor of the scale [m]."""
    min_structure: float = 1e-2
    """Least ratio of the smallest to the largest eigenvalue of the (depth-scaled)
    J J^T of the matched points: below it the scene does not fix the motion (a plane, a
    corridor). Measured on the office's noisy depth between two desks (frame pairs at
    30 Hz, against the true motion): at 1.5-1.9e-2 within 1-2.5 mm and 0.1 deg, at
    1.0e-2 6-9 mm and 0.5 deg (which the odometry's recovery gate rejects: 0.2-0.3 m/s),
    at 6-7e-3 5-90 mm."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        for name in ("max_points_per_level", "max_residual_m", "max_depth_step", "initial_scale_m",
                     "min_scale_m", "min_structure"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"DepthAlignmentParams.{name} must be positive, got {value!r}")
        if not 0.0 <= self.min_incidence < 1.0:
            raise ValueError(f"DepthAlignmentParams.min_incidence must be in [0, 1), got {self.min_incidence!r}")
        if self.max_points_per_level < 6:
            raise ValueError("DepthAlignmentParams.max_points_per_level must be >= 6")


@dataclass
class DepthReference:
    """Reference data of one level (built once per frame and level, re-used)."""

    points_h: np.ndarray  # (4, M) float32 homogeneous X_i [m], reference camera frame
    normals: np.ndarray  # (3, M) float32 unit n_i, facing the camera
    jacobian: np.ndarray  # (6, M) float32 -(X_i x n_i, n_i)
    mean_depth: float  # [m]

    @property
    def size(self) -> int:
        return self.normals.shape[1]


def back_project(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(3, h, w) float32 points z K^-1 [x, y, 1] of every pixel (NaN where depth is)."""
    h, w = depth.shape
    x = (np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0])
    y = (np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / np.float32(K[1, 1])
    return np.stack([depth * x[None, :], depth * y[:, None], depth])


def surface_normals(P: np.ndarray, stride: int, params: DepthAlignmentParams) -> tuple[np.ndarray, np.ndarray]:
    """(X, n): the points (3, h', w') of every ``stride``-th interior pixel of the
    back-projected points P (:func:`back_project`) and their unit normals facing the
    camera, from the cross product of the central differences of the neighbours' points;
    NaN at depth edges (a neighbour differing by more than ``max_depth_step`` z) and at
    grazing incidence."""
    grid = (slice(None), slice(1, -1, stride), slice(1, -1, stride))
    X = P[grid]
    tx = P[:, 1:-1:stride, 2::stride][:, :, :X.shape[2]] - P[:, 1:-1:stride, 0:-2:stride][:, :, :X.shape[2]]
    ty = P[:, 2::stride, 1:-1:stride][:, :X.shape[1]] - P[:, 0:-2:stride, 1:-1:stride][:, :X.shape[1]]
    n = np.cross(tx, ty, axis=0)
    norm = np.sqrt(np.sum(n * n, axis=0))
    n /= np.where(norm > 0, norm, np.nan)
    step = np.maximum(np.abs(tx[2]), np.abs(ty[2]))
    ray_cos = np.sum(n * X, axis=0) / np.sqrt(np.sum(X * X, axis=0))
    n *= np.where(ray_cos > 0, -1.0, 1.0).astype(np.float32)  # face the camera
    bad = ~(step <= 2.0 * params.max_depth_step * X[2]) | ~(np.abs(ray_cos) >= params.min_incidence)
    n[:, bad] = np.nan
    return X, n


def depth_reference(level: FrameLevel, params: DepthAlignmentParams) -> DepthReference:
    """The reference data of ``level``: an even grid of its interior pixels, about twice
    ``max_points_per_level`` of them, of which those with a normal (at most
    ``max_points_per_level``, evenly subsampled)."""
    h, w = level.depth.shape
    stride = max(1, int(np.sqrt((h - 2) * (w - 2) / (2.0 * params.max_points_per_level))))
    X, n = surface_normals(back_project(level.depth, level.K), stride, params)
    X, n = X.reshape(3, -1), n.reshape(3, -1)
    keep = np.flatnonzero(np.isfinite(n[0]))
    if keep.size > params.max_points_per_level:
        keep = keep[np.linspace(0, keep.size - 1, params.max_points_per_level).astype(int)]
    X, n = X[:, keep], n[:, keep]
    points_h = np.vstack([X, np.ones((1, keep.size), np.float32)])
    jacobian = -np.vstack([np.cross(X, n, axis=0), n]).astype(np.float32)
    mean_depth = float(np.mean(X[2])) if keep.size else float("nan")
    return DepthReference(points_h.astype(np.float32), n.astype(np.float32), jacobian, mean_depth)


def _depth_residuals(ref: DepthReference, cur: FrameLevel, T: np.ndarray,
                     max_residual: float) -> tuple[np.ndarray, np.ndarray]:
    """(r, valid) over all reference points (module docstring); r = 0 where not valid."""
    K = cur.K
    P = T[:3].astype(np.float32) @ ref.points_h  # R X + t
    z = P[2]
    safe_z = np.maximum(z, np.float32(1e-3))
    u = np.rint(np.float32(K[0, 0]) * P[0] / safe_z + np.float32(K[0, 2]))
    v = np.rint(np.float32(K[1, 1]) * P[1] / safe_z + np.float32(K[1, 2]))
    Z = _sample(cur.depth, u.astype(np.float32), v.astype(np.float32), cv2.INTER_NEAREST)
    Y = np.stack([Z * (u - np.float32(K[0, 2])) / np.float32(K[0, 0]),
                  Z * (v - np.float32(K[1, 2])) / np.float32(K[1, 1]), Z])
    Rn = T[:3, :3].astype(np.float32) @ ref.normals
    r = np.sum(Rn * (Y - P), axis=0)
    valid = np.isfinite(r) & (z > 1e-3) & (np.abs(r) < max_residual)
    r[~valid] = 0.0
    return r.astype(np.float32), valid


def _evaluate_depth(ref: DepthReference, cur: FrameLevel, T: np.ndarray, sigma0: float, min_count: int,
                    dense: DenseOdometryParams, params: DepthAlignmentParams) -> _Evaluation:
    r, valid = _depth_residuals(ref, cur, T, params.max_residual_m)
    count = int(np.count_nonzero(valid))
    sigma = np.inf if count < min_count else student_t_scale(
        r, dense.nu, sigma0, 1e-3 * params.initial_scale_m, dense.max_scale_iterations, params.min_scale_m, count)
    return _Evaluation(T, r, valid, count, sigma)


def structure_ratio(H: np.ndarray, mean_depth: float) -> float:
    """Smallest over largest eigenvalue of a 6 x 6 normal matrix H (e.g. J J^T) with its
    rotation rows and columns divided by the mean depth, so that a rotation and a
    translation that move the points equally weigh equally (scale-free)."""
    S = np.diag([mean_depth] * 3 + [1.0] * 3)
    S_inv = np.linalg.inv(S)
    eigenvalues = np.linalg.eigvalsh(S_inv @ H @ S_inv)
    return float(eigenvalues[0] / eigenvalues[-1]) if eigenvalues[-1] > 0 else 0.0


def depth_usable(frame: PreparedFrame, dense: DenseOdometryParams, params: DepthAlignmentParams) -> bool:
    """Enough surface points at the finest level, in enough directions (the structure
    ratio of their unweighted J J^T), to align other frames to by depth."""
    if not frame.has_depth:
        return False
    level = frame.levels[dense.finest_level]
    ref = _reference(level, params)
    if ref.size < min(dense.min_pixels(level.depth.size), params.max_points_per_level):
        return False
    J = ref.jacobian.astype(np.float64)
    return structure_ratio(J @ J.T, ref.mean_depth) >= params.min_structure


def _reference(level: FrameLevel, params: DepthAlignmentParams) -> DepthReference:
    if level.depth_reference is None:
        level.depth_reference = depth_reference(level, params)
    return level.depth_reference


def estimate_motion_depth(reference: PreparedFrame, current: PreparedFrame, dense: DenseOdometryParams,
                          params: DepthAlignmentParams, T_init: np.ndarray) -> OdometryResult:
    """T_cur_ref by point-to-plane alignment of the depths (module docstring), in the
    conventions of ``dense_odometry.estimate_motion_prepared``; never raises on bad
    content: failures come back as ``valid=False`` ('too few valid pixels', 'no
    structure', 'error increased', 'implausible motion', 'numerical failure')."""
    T0 = np.array(T_init, dtype=float)
    if not (reference.has_depth and current.has_depth):
        return _invalid(T0, "too few valid pixels")
    finest = dense.finest_level
    fine_ref = _reference(reference.levels[finest], params)
    min_points = min(dense.min_pixels(reference.levels[finest].depth.size), params.max_points_per_level)
    if fine_ref.size < min_points:
        return _invalid(T0, "too few valid pixels", fine_ref.size)

    def level_problem(level: int):
        ref, cur = _reference(reference.levels[level], params), current.levels[level]
        level_min = max(6, int(min_points * ref.size / max(fine_ref.size, 1)))
        return (ref.jacobian, lambda T, s: _evaluate_depth(ref, cur, T, s, level_min, dense, params),
                level_min)

    def structure(ev: _Evaluation) -> str:
        J = fine_ref.jacobian[:, ev.valid].astype(np.float64)
        return "" if structure_ratio(J @ J.T, fine_ref.mean_depth) >= params.min_structure else "no structure"

    return coarse_to_fine(level_problem, T0, params.initial_scale_m, min_points, dense, "no structure", structure)
