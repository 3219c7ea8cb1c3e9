"""Photometric and geometric alignment together: dense RGB-D odometry with both error
terms of Kerl, Sturm, Cremers, "Dense visual SLAM for RGB-D cameras" (IROS 2013), the
extension of ref. [19] of the paper (Sec. IV).

Per reference pixel the photometric residual of :mod:`systems.dense_odometry`,
r_I = g I_cur(pi(T X_i)) - I_ref(p_i) [grey levels], and per reference surface point the
point-to-plane residual of :mod:`systems.depth_alignment`, r_Z = n_i . (T^-1 Y_i - X_i) [m],
are stacked into one vector with the depth residual scaled to grey levels,

    r = [r_I ; lambda r_Z],      lambda = ``depth_weight_dn_per_m``,

and minimised by the same inverse-compositional Gauss-Newton with Student-t weights of
one scale over the stack (both Jacobians are built once per reference frame and level).
lambda is the ratio of the two noise levels: a few grey levels of image noise against a
few millimetres of depth noise at 1-3 m (Kerl et al. estimate a 2 x 2 scale matrix
instead; one fixed ratio keeps the one-scale machinery). Where the image has no texture
the depth term still fixes the motion the room's shape fixes, and where the depth shows
one plane the texture fixes the rest: a plain wall over a textured floor is tracked by
both together.

Validity, as :func:`dense_odometry.coarse_to_fine` checks it, on the stacked residuals;
where either frame lacks the texture the photometric term needs (:func:`textured_pair`),
the depth term must fix all six degrees of freedom alone, as in the depth fallback
(``depth_alignment.structure_ratio`` >= ``min_structure``; else 'no structure').
"""

import numpy as np

from systems.dense_odometry import (DenseOdometryParams, OdometryResult, PreparedFrame, _Evaluation,
                                    _invalid, _residuals, coarse_to_fine, estimate_motion_prepared,
                                    student_t_scale)
from systems.depth_alignment import (DepthAlignmentParams, _depth_residuals, _reference,
                                     estimate_motion_depth, structure_ratio)


def textured_pair(reference: PreparedFrame, current: PreparedFrame, dense: DenseOdometryParams) -> bool:
    """Both frames have the texture the photometric alignment needs: its 'no texture'
    tests (``dense_odometry.estimate_motion_prepared``), the reference's pixels above
    ``min_gradient`` included (image noise alone passes ``texture_gradient``)."""
    finest = dense.finest_level
    pixels = reference.levels[finest].intensity.size
    return (reference.usable_as_reference() and reference.reference_level(finest).size >= dense.min_pixels(pixels)
            and current.textured_fraction(finest) >= dense.min_textured_fraction)


def estimate_motion_joint(reference: PreparedFrame, current: PreparedFrame, dense: DenseOdometryParams,
                          depth: DepthAlignmentParams, depth_weight_dn_per_m: float,
                          T_init: np.ndarray) -> OdometryResult:
    """T_cur_ref from both residuals (module docstring), in the conventions of
    ``dense_odometry.estimate_motion_prepared``; failures come back as ``valid=False``."""
    T0 = np.array(T_init, dtype=float)
    if not (reference.has_depth and current.has_depth):
        return _invalid(T0, "too few valid pixels")
    finest = dense.finest_level
    min_pixels = dense.min_pixels(reference.levels[finest].intensity.size)
    occlusion = dense.use_current_depth and current.stencil_depth_ready
    weight = np.float32(depth_weight_dn_per_m)
    fine_size = reference.reference_level(finest).size + _reference(reference.levels[finest], depth).size

    def level_problem(level: int):
        photometric = reference.reference_level(level)
        surface = _reference(reference.levels[level], depth)
        cur = current.levels[level]
        jacobian = np.hstack([photometric.jacobian, weight * surface.jacobian])
        level_min = max(6, int(min_pixels * jacobian.shape[1] / max(fine_size, 1)))

        def evaluate(T: np.ndarray, sigma0: float) -> _Evaluation:
            r_I, valid_I = _residuals(photometric, cur, T, dense.occlusion_tolerance_m if occlusion else None,
                                      dense.exposure_compensation)
            r_Z, valid_Z = _depth_residuals(surface, cur, T, depth.max_residual_m)
            r, valid = np.concatenate([r_I, weight * r_Z]), np.concatenate([valid_I, valid_Z])
            count = int(np.count_nonzero(valid))
            sigma = np.inf if count < level_min else student_t_scale(
                r, dense.nu, sigma0, dense.scale_tolerance, dense.max_scale_iterations, dense.min_scale, count)
            return _Evaluation(T, r, valid, count, sigma)

        return jacobian, evaluate, level_min

    fine_surface = _reference(reference.levels[finest], depth)
    n_photometric = reference.reference_level(finest).size

    def structure(ev: _Evaluation) -> str:
        """Without texture, the depth term's matched points must fix the motion."""
        J = fine_surface.jacobian[:, ev.valid[n_photometric:]].astype(np.float64)
        return "" if structure_ratio(J @ J.T, fine_surface.mean_depth) >= depth.min_structure else "no structure"

    return coarse_to_fine(level_problem, T0, dense.initial_scale, min_pixels, dense, "no structure",
                          None if textured_pair(reference, current, dense) else structure)


def align_frames(reference: PreparedFrame, current: PreparedFrame, dense: DenseOdometryParams,
                 depth: DepthAlignmentParams, depth_fallback: bool, depth_weight_dn_per_m: float | None,
                 T_init: np.ndarray) -> tuple[OdometryResult, bool]:
    """(result, aligned by depth alone) of the odometry's alignment of ``current`` to
    ``reference``: both residuals together with a ``depth_weight_dn_per_m`` (by depth
    alone where either frame lacks the texture the photometric term needs); else the
    photometric one, and where it finds no texture the depths alone (``depth_fallback``)."""
    if depth_weight_dn_per_m is not None:
        return (estimate_motion_joint(reference, current, dense, depth, depth_weight_dn_per_m, T_init),
                not textured_pair(reference, current, dense))
    result = estimate_motion_prepared(reference, current, dense, T_init)
    if result.reason == "no texture" and depth_fallback:
        return estimate_motion_depth(reference, current, dense, depth, T_init), True
    return result, False
