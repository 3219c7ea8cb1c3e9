"""Dense, robust, coarse-to-fine RGB-D visual odometry (paper Sec. IV, ref. [19]).

Kerl, Sturm, Cremers, "Robust odometry estimation for RGB-D cameras", ICRA 2013: the
camera motion between a reference RGB-D frame and the current grey image is the SE(3)
transform that minimises the robustly weighted photometric error

    r_i(T) = I_cur(pi(T X_i)) - I_ref(p_i),   X_i = z_i K^-1 [p_i; 1]

over every reference pixel p_i with a valid depth z_i (NaN, 0, inf, negative skipped)
and a defined image gradient. This module is a vectorised numpy/OpenCV implementation
written for this project (no Drake, no per-pixel Python loops); the Drake ``LeafSystem``,
the 1-euro filter and eqs. 10-13 are built on top of it elsewhere.

Algorithm
---------
* Pyramid: intensity by 2x2 mean, depth by the lower median of the valid pixels of each
  2x2 block (always one measured depth, never an average across a depth edge; a block
  with no valid pixel is invalid), intrinsics scaled per level with the pixel-centre
  convention (f/2, (c + 0.5)/2 - 0.5).
* Gauss-Newton on se(3), **inverse compositional**: the Jacobian of I_ref(pi(exp(d) X_i))
  at d = 0 is built once per reference frame and level from the reference image
  gradient (central differences), so it is re-used by every iteration and by every
  current frame tracked against the same reference; each iteration re-weights it,
  solves (J^T W J) d = J^T W r (LU; 6x6) and updates T <- T exp(d)^-1. Residuals,
  weights and Jacobians stay aligned over all reference points of the level (invalid
  residuals are zero with zero weight), so J is never gathered per iteration.
* Robust IRLS weights of the Student-t distribution, w = (nu + 1) / (nu + (r/sigma)^2),
  with sigma^2 = mean(w r^2) solved by safeguarded Newton steps (started at
  ``initial_scale``, then at the previous scale). The per-level error is that sigma^2
  (the solution makes the weighted mean squared residual equal to sigma^2).
* Per level: stop when the error rises (the step is undone), when it improves by less
  than ``convergence_threshold`` (relative), or after ``max_iterations``.
* Reference pixels: every pixel with a valid depth, a gradient (not on the border) of
  at least ``min_gradient``; at most ``max_pixels_per_level`` per level (strongest
  gradients kept), which only matters when the input resolution is used.
* Exposure: with ``exposure_compensation`` the residual is g I_cur(pi(T X_i)) - I_ref(p_i),
  g = sum I_ref / sum I_cur over the valid correspondences at each evaluation (the gain
  of a camera whose exposure changed between the frames, as a ratio of the means; Kerl's
  model assumes constant brightness). The inverse-
  compositional Jacobian, from the reference side, is unchanged.
* Bilinear sampling of the current image (OpenCV's remap, exact in float32); warped
  points whose stencil leaves the image, or behind the camera, are dropped. Occlusions
  (when the current depth is given): a correspondence is trusted
  only if the warped depth z lies within ``occlusion_tolerance_m`` of the current
  depth, i.e. the [min, max] range of the valid current depths of its bilinear stencil
  meets [z - tol, z + tol]; otherwise (an occluder in front, a surface missing or much
  farther, no depth there) the point is dropped. This differs from Kerl's public code,
  which re-weights the stencil's neighbours individually (keeps a neighbour if its
  depth > z - tol); testing the stencil's range keeps two lookups per point (min and
  max tables, read at the stencil's top-left pixel) and accepts the large depth steps
  between neighbours on slanted surfaces at coarse levels.
  Without the current depth, no occlusion test is made.
* Validity: 'too few valid pixels' (reference depth or residuals below the minimum),
  'no texture' (too few textured pixels, or a singular normal matrix), 'error increased'
  (the final finest-level error exceeds that of the initial guess on the same level;
  the finest level starts from the guess when it is the better start, so this flags a
  numerical breakdown only),
  'implausible motion' (beyond max_translation_m / max_rotation_rad),
  'numerical failure'. Failed results still carry finite outputs (T = the estimate or
  the initial guess, covariance with infinite diagonal).

Conventions
-----------
* Camera frame: x right, y down, z optical axis (Drake/OpenCV). K = [[fx,0,cx],[0,fy,cy],
  [0,0,1]] with pixel centres at integer coordinates.
* Result ``T_cur_ref`` (4x4): maps points from the reference camera frame into the
  current camera frame, X_cur = T_cur_ref X_ref (the same as OpenCV's ``Rt`` from
  ``Odometry.compute(src=reference, dst=current)``); the current camera's pose in the
  reference frame is its inverse. ``T_init`` uses the same convention.
* Twists are ordered (omega, v) as in Drake's SpatialVelocity: rotation [rad] first,
  translation [m] second. ``covariance`` is that of xi in T_true = T_est exp(xi^),
  xi in the reference camera frame.
* Intensities are grey levels on a 0-255 scale (uint8 or float input).
"""


import math
import threading
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class DenseOdometryParams:
    """Parameters of :func:`estimate_motion` (defaults: ours at 240x320, Kerl et al. 2013)."""

    finest_level: int = 1
    """Finest pyramid level used (0 = input resolution, each level halves both sides).
    Default: levels 1-3 (30x40 -> 60x80 -> 120x160 from our 240x320 input), i.e. Kerl's
    3 levels that never reach full resolution. Measured with analysis/bench_odometry.py
    (360 frames at 30 Hz, noisy depth, 2 shared cores; median over the frames of the
    best of 3 runs of ms per frame incl. prepare_frame, TUM RPE over 1 s):
      levels 1-3, all pixels >= min_gradient:      3.2 ms, 0.0094 m/s, 0.36 deg/s
      levels 1-2 / levels 1-4:               3.0 / 3.4 ms, 0.0100 / 0.0092 m/s
      levels 2-4 (15x20 -> 60x80):                 1.7 ms, 0.027 m/s,  1.0 deg/s
      levels 0-2 (60x80 -> 240x320), all pixels:   8.5 ms, 0.0031 m/s, 0.11 deg/s
      levels 0-2, max_pixels_per_level=8000:       4.3 ms, 0.0042 m/s, 0.12 deg/s
      OpenCV RGB_DEPTH on the same frames:          23 ms, 0.019 m/s,  0.89 deg/s
    Levels 1-3 are the default; finest_level=0 with max_pixels_per_level=8000 is the
    option when 2x lower drift is worth 1 ms per frame."""
    num_levels: int = 3
    """Number of pyramid levels used, from finest_level up (Kerl: 3)."""
    max_iterations: int = 30
    """Gauss-Newton iterations per level at most (Kerl: 100; measured on the benchmark:
    the levels stop on the rising-error / small-improvement tests after 3.3-3.7
    iterations on average, 90th percentile 5-6)."""
    convergence_threshold: float = 1e-3
    """Stop a level when the error (sigma^2) improves by less than this fraction of it [1]
    (Kerl's 5e-7 is absolute on their scale; relative is scale-free). Measured: 3e-3
    saves 0.3 ms per frame for +7 % RPE, 1e-2 saves 0.6 ms for +21 %."""
    nu: float = 5.0
    """Degrees of freedom of the Student-t residual model [1] (Kerl: 5)."""
    initial_scale: float = 5.0
    """Start of the iteration for sigma at the coarsest level [grey levels, 0-255] (Kerl: 5)."""
    scale_tolerance: float = 1e-3
    """Stop the sigma iteration when sigma changes by less than this [grey levels]
    (Kerl: 1e-3)."""
    max_scale_iterations: int = 30
    """Iterations for sigma at most [1]."""
    min_scale: float = 1e-3
    """Floor of sigma [grey levels]: noise-free identical images give zero residuals."""
    min_valid_fraction: float = 0.05
    """Fewest pixels with a valid residual at the finest level used, as a fraction of
    that level's pixel count [1] ..."""
    min_valid_count: int = 300
    """... and as an absolute count [pixels]; the larger of the two applies."""
    max_translation_m: float = 0.15
    """Largest plausible translation between two frames [m] (4.5 m/s at 30 Hz)."""
    max_rotation_rad: float = 0.26
    """Largest plausible rotation between two frames [rad] (15 deg, 7.8 rad/s at 30 Hz)."""
    use_current_depth: bool = True
    """Use the current frame's depth for the occlusion test (see the module docstring)."""
    occlusion_tolerance_m: float = 0.05
    """A correspondence is trusted only if its warped depth is within this of the current
    depth at the sample point [m] (Kerl: 0.05; see the module docstring)."""
    min_gradient: float = 6.0
    """Reference pixels whose gradient magnitude is below this are not used [grey levels
    per pixel of their level] (Kerl: 0, every pixel is used). Measured: 6 drops the
    flattest ~15 % of pixels, saves 0.1 ms per frame and leaves the RPE unchanged."""
    max_pixels_per_level: int = 20000
    """At most this many reference pixels per level [pixels]: where more pixels have a
    valid depth, those of strongest gradient are kept (semi-dense selection; bounds the
    cost per iteration whatever the resolution)."""
    texture_gradient: float = 2.0
    """A pixel is 'textured' if its gradient magnitude is at least this [grey levels/px] ..."""
    min_textured_fraction: float = 0.01
    """... and the reference needs this fraction of textured valid-depth pixels at the
    finest level used [1], otherwise the result is invalid with reason 'no texture'."""
    exposure_compensation: bool = True
    """Scale the current image by the gain g = sum I_ref / sum I_cur over the valid
    correspondences at every evaluation (module docstring): an auto-exposure step between
    two frames (``systems/color_noise.py``) then leaves the photometric error unbiased."""

    def min_pixels(self, pixels: int) -> int:
        """Fewest valid pixels an image of ``pixels`` pixels needs at the finest level."""
        return max(self.min_valid_count, int(np.ceil(self.min_valid_fraction * pixels)))

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        checks = [
            ("finest_level", self.finest_level >= 0),
            ("num_levels", self.num_levels >= 1),
            ("max_iterations", self.max_iterations >= 1),
            ("convergence_threshold", self.convergence_threshold >= 0),
            ("nu", self.nu > 0),
            ("initial_scale", self.initial_scale > 0),
            ("scale_tolerance", self.scale_tolerance > 0),
            ("max_scale_iterations", self.max_scale_iterations >= 1),
            ("min_scale", self.min_scale > 0),
            ("min_valid_fraction", 0 <= self.min_valid_fraction <= 1),
            ("min_valid_count", self.min_valid_count >= 6),
            ("max_translation_m", self.max_translation_m > 0),
            ("max_rotation_rad", 0 < self.max_rotation_rad <= np.pi),
            ("occlusion_tolerance_m", self.occlusion_tolerance_m > 0),
            ("min_gradient", self.min_gradient >= 0),
            ("max_pixels_per_level", self.max_pixels_per_level >= 6),
            ("texture_gradient", self.texture_gradient >= 0),
            ("min_textured_fraction", 0 <= self.min_textured_fraction <= 1),
        ]
        for name, ok in checks:
            value = getattr(self, name)
            if not ok or not math.isfinite(float(value)):
                raise ValueError(f"DenseOdometryParams.{name}: invalid value {value!r}")

    @property
    def levels(self) -> list[int]:
        """Pyramid levels used, coarsest first."""
        return list(range(self.finest_level + self.num_levels - 1, self.finest_level - 1, -1))


@dataclass
class OdometryResult:
    """Estimate of :func:`estimate_motion`; conventions in the module docstring."""

    T_cur_ref: np.ndarray
    """4x4 transform mapping reference-camera points into the current camera frame."""
    covariance: np.ndarray
    """6x6 covariance of xi = (omega [rad], v [m]) with T_true = T_cur_ref exp(xi^):
    sigma^2 (J^T W J)^-1 of the finest level (pixels treated as independent, so it is
    optimistic; useful for relative weighting). Infinite diagonal when invalid."""
    valid: bool
    reason: str
    """'' when valid; otherwise why: 'too few valid pixels', 'no texture',
    'error increased', 'implausible motion', 'numerical failure'."""
    num_pixels: int
    """Pixels with a valid residual at the finest level, at the estimate."""
    iterations: int
    """Gauss-Newton iterations over all levels (undone steps included)."""
    final_error: float
    """Final sigma^2 of the finest level [grey levels^2] (nan if none)."""
    iterations_per_level: list[int] = field(default_factory=list)

    @property
    def T_ref_cur(self) -> np.ndarray:
        """Pose of the current camera in the reference camera frame."""
        return invert_transform(self.T_cur_ref)


# --------------------------------------------------------------------------- SE(3)


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """exp of the twist xi = (omega, v) as a 4x4 transform (scalar code: it runs per
    iteration on a 6-vector, where numpy's per-call overhead dominates)."""
    wx, wy, wz, vx, vy, vz = np.asarray(xi, dtype=float).tolist()
    theta2 = wx * wx + wy * wy + wz * wz
    if theta2 < 1e-16:
        a, b, c = 1.0, 0.5, 1.0 / 6.0
    else:
        theta = math.sqrt(theta2)
        a = math.sin(theta) / theta
        b = (1.0 - math.cos(theta)) / theta2
        c = (1.0 - a) / theta2
    # W^2 = w w^T - theta^2 I
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    R = [[1.0 - b * (yy + zz), -a * wz + b * xy, a * wy + b * xz],
         [a * wz + b * xy, 1.0 - b * (xx + zz), -a * wx + b * yz],
         [-a * wy + b * xz, a * wx + b * yz, 1.0 - b * (xx + yy)]]
    V = [[1.0 - c * (yy + zz), -b * wz + c * xy, b * wy + c * xz],
         [b * wz + c * xy, 1.0 - c * (xx + zz), -b * wx + c * yz],
         [-b * wy + c * xz, b * wx + c * yz, 1.0 - c * (xx + yy)]]
    t = [V[i][0] * vx + V[i][1] * vy + V[i][2] * vz for i in range(3)]
    return np.array([R[0] + [t[0]], R[1] + [t[1]], R[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]])


def invert_transform(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R.T, -R.T @ t
    return out


def rotation_angle(R: np.ndarray) -> float:
    """Angle of a rotation matrix [rad]."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


# --------------------------------------------------------------------------- pyramid


def downsample_intensity(image: np.ndarray) -> np.ndarray:
    """2x2 block mean (odd last row/column dropped), float32 (OpenCV's area resize by
    exactly 2, which is that mean)."""
    h, w = image.shape[0] // 2 * 2, image.shape[1] // 2 * 2
    return cv2.resize(image[:h, :w].astype(np.float32, copy=False), (w // 2, h // 2),
                      interpolation=cv2.INTER_AREA)


def downsample_depth(depth: np.ndarray) -> np.ndarray:
    """Lower median of the valid depths of each 2x2 block; NaN if none is valid.

    The result is always one of the block's measured depths: no blending across depth
    edges and no influence of invalid pixels (1 or 2 valid: the nearer one; 3 or 4:
    the second nearest). A 4-element sorting network in which an invalid pixel (NaN, as
    from :func:`sanitize_depth`) sorts last: minima by ``np.fmin`` (skips NaN), maxima
    by ``np.maximum`` (keeps NaN).
    """
    h, w = depth.shape[0] // 2 * 2, depth.shape[1] // 2 * 2
    d = depth[:h, :w]
    row_lo, row_hi = np.fmin(d[:, 0::2], d[:, 1::2]), np.maximum(d[:, 0::2], d[:, 1::2])  # horizontal pairs
    lo1, hi1, lo2, hi2 = row_lo[0::2], row_hi[0::2], row_lo[1::2], row_hi[1::2]
    first, middle_lo, middle_hi = np.fmin(lo1, lo2), np.maximum(lo1, lo2), np.fmin(hi1, hi2)
    second, third = np.fmin(middle_lo, middle_hi), np.maximum(middle_lo, middle_hi)
    np.copyto(first, second, where=third == third)  # 3 or 4 valid (third is not NaN): the second nearest
    return first


def stencil_depth_range(depth: np.ndarray) -> np.ndarray:
    """(2, h, w) float32 planes min, max of the valid depths of the bilinear stencil
    {(y, x), (y, x+1), (y+1, x), (y+1, x+1)} of each pixel, for the occlusion test; NaN
    if none is valid (and in the last row and column, never read)."""
    h, w = depth.shape
    out = np.full((2, h, w), np.nan, np.float32)
    for bound, op in zip(out, (np.fmin, np.fmax)):  # fmin/fmax skip NaN
        pairs = op(depth[:, :-1], depth[:, 1:])
        op(pairs[:-1], pairs[1:], out=bound[:-1, :-1])
    return out


def scale_intrinsics(K: np.ndarray) -> np.ndarray:
    """Intrinsics of the 2x2-downsampled image (pixel centres at integer coordinates)."""
    K2 = np.array(K, dtype=float)
    K2[0, 0] *= 0.5
    K2[1, 1] *= 0.5
    K2[0, 2] = (K[0, 2] + 0.5) * 0.5 - 0.5
    K2[1, 2] = (K[1, 2] + 0.5) * 0.5 - 0.5
    return K2


def sanitize_depth(depth: np.ndarray) -> np.ndarray:
    """float32 depth [m] with NaN for every invalid pixel (NaN, inf, <= 0)."""
    d = np.asarray(depth, dtype=np.float32)
    valid = d > 0
    valid &= d < np.inf
    return np.where(valid, d, np.float32(np.nan))


# --------------------------------------------------------------------------- frames


@dataclass
class ReferenceLevel:
    """Data of one pyramid level of a frame used as reference (built once, re-used).

    Stored structure-of-arrays (one contiguous row per coordinate): numpy's small
    (N, 3) @ (3, 3) products are ~10x slower than (3, 3) @ (3, N) ones.
    """

    points_h: np.ndarray  # (4, N) float32 homogeneous X_i in the reference camera frame [m]
    intensity: np.ndarray  # (N,) float32 I_ref(p_i) [grey levels]
    jacobian: np.ndarray  # (6, N) float32 d I_ref(pi(exp(d) X_i)) / d(omega, v)
    textured: int  # valid-depth pixels with gradient >= texture_gradient
    with_depth: int  # pixels with valid depth (and a gradient, i.e. off the border)

    @property
    def points(self) -> np.ndarray:
        """(3, N) X_i [m]."""
        return self.points_h[:3]

    @property
    def size(self) -> int:
        return self.intensity.shape[0]


@dataclass
class Gradient:
    """Central-difference image gradient of one level; the one-pixel border is zero."""

    gx: np.ndarray  # (h, w) float32 dI/dx [grey levels per pixel]
    gy: np.ndarray  # (h, w) float32 dI/dy
    magnitude2: np.ndarray  # (h, w) float32 gx^2 + gy^2


def central_gradient(image: np.ndarray) -> Gradient:
    """Central differences (I(x+1) - I(x-1)) / 2 of the interior pixels."""
    h, w = image.shape
    gx = np.zeros((h, w), np.float32)
    gy = np.zeros((h, w), np.float32)
    np.subtract(image[1:-1, 2:], image[1:-1, :-2], out=gx[1:-1, 1:-1])
    np.subtract(image[2:, 1:-1], image[:-2, 1:-1], out=gy[1:-1, 1:-1])
    gx *= np.float32(0.5)
    gy *= np.float32(0.5)
    magnitude2 = gx * gx
    magnitude2 += gy * gy
    return Gradient(gx, gy, magnitude2)


@dataclass
class FrameLevel:
    intensity: np.ndarray  # (h, w) float32
    depth: np.ndarray  # (h, w) float32, NaN invalid
    K: np.ndarray  # (3, 3) float64
    stencil_depth: np.ndarray | None = None  # (2, h, w) stencil_depth_range(depth), occlusion test
    gradient: Gradient | None = None  # central_gradient(intensity), on first use
    reference: ReferenceLevel | None = None  # on first use as reference
    depth_reference: object = None  # systems.depth_alignment's reference data, on first use

    def image_gradient(self) -> Gradient:
        """The intensity gradient, computed on first use."""
        if self.gradient is None:
            self.gradient = central_gradient(self.intensity)
        return self.gradient


@dataclass
class PreparedFrame:
    """A frame's pyramid (and, lazily, its reference data); see :func:`prepare_frame`.

    Never changed after :func:`prepare_frame` except for those caches, which are pure
    functions of the frame (so a frame may be shared, e.g. between copies of a state).
    """

    levels: list[FrameLevel]
    params: DenseOdometryParams
    has_depth: bool

    @property
    def stencil_depth_ready(self) -> bool:
        return self.has_depth and self.levels[-1].stencil_depth is not None

    def usable_as_reference(self) -> bool:
        """Enough valid depth and texture at the finest level to align other frames to."""
        p = self.params
        if not self.has_depth:
            return False
        fine = self.reference_level(p.finest_level)
        pixels = self.levels[p.finest_level].intensity.size
        return fine.with_depth >= p.min_pixels(pixels) and fine.textured >= p.min_textured_fraction * pixels

    def textured_fraction(self, level: int) -> float:
        """Fraction of pixels whose intensity gradient reaches ``texture_gradient``."""
        data = self.levels[level]
        interior = data.image_gradient().magnitude2[1:-1, 1:-1]
        textured = np.count_nonzero(interior >= np.float32(self.params.texture_gradient) ** 2)
        return textured / data.intensity.size

    def reference_level(self, level: int) -> ReferenceLevel:
        data = self.levels[level]
        if data.reference is None:
            data.reference = _reference_level(data, self.params)
        return data.reference


def _reference_pixels(data: FrameLevel, params: DenseOdometryParams) -> tuple[np.ndarray, int, int]:
    """(flat indices of the reference pixels p_i, textured count, with-depth count)."""
    magnitude2 = data.image_gradient().magnitude2
    valid = np.isfinite(data.depth)
    valid[0, :] = valid[-1, :] = valid[:, 0] = valid[:, -1] = False  # no gradient on the border
    textured = int(np.count_nonzero(valid & (magnitude2 >= np.float32(params.texture_gradient) ** 2)))
    with_depth = int(np.count_nonzero(valid))
    if params.min_gradient > 0:
        valid &= magnitude2 >= np.float32(params.min_gradient) ** 2
    count = int(np.count_nonzero(valid))
    if count > params.max_pixels_per_level:
        # keep the max_pixels_per_level pixels of strongest gradient (adapts to contrast)
        candidates = magnitude2[valid]
        threshold = np.partition(candidates, count - params.max_pixels_per_level)[count - params.max_pixels_per_level]
        valid &= magnitude2 >= threshold
    return np.flatnonzero(valid), textured, with_depth


def _reference_level(data: FrameLevel, params: DenseOdometryParams) -> ReferenceLevel:
    """3-D points X_i = z_i K^-1 [p_i; 1], intensities and inverse-compositional
    Jacobians of the reference pixels of one level (written in place: few temporaries)."""
    flat, textured, with_depth = _reference_pixels(data, params)
    (h, w), K, gradient = data.intensity.shape, data.K, data.image_gradient()
    fx, fy = np.float32(K[0, 0]), np.float32(K[1, 1])
    # normalised coordinates X / z of the pixels, from one row and one column
    xn = np.tile((np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / fx, h).take(flat)
    yn = np.repeat((np.arange(h, dtype=np.float32) - np.float32(K[1, 2])) / fy, w).take(flat)
    z = data.depth.ravel().take(flat)
    points_h = np.empty((4, flat.size), np.float32)
    np.multiply(xn, z, out=points_h[0])
    np.multiply(yn, z, out=points_h[1])
    points_h[2], points_h[3] = z, 1.0
    # dI/dX = grad I . d pi / dX = (a, b, c) / z with a = fx gx, b = fy gy,
    # c = -(a xn + b yn); exp(d) X ~ X + omega x X + v, so dI/dv = (a, b, c) / z and
    # dI/domega = X x (a, b, c) / z = (xn, yn, 1) x (a, b, c)
    jacobian = np.empty((6, flat.size), np.float32)
    a, b, c = jacobian[3], jacobian[4], jacobian[5]
    tmp = np.empty_like(z)
    gradient.gx.ravel().take(flat, out=a)
    a *= fx
    gradient.gy.ravel().take(flat, out=b)
    b *= fy
    np.multiply(a, xn, out=c)
    c += np.multiply(b, yn, out=tmp)
    np.negative(c, out=c)
    np.multiply(yn, c, out=jacobian[0])
    jacobian[0] -= b
    np.multiply(xn, c, out=jacobian[1])
    np.subtract(a, jacobian[1], out=jacobian[1])
    np.multiply(xn, b, out=jacobian[2])
    jacobian[2] -= np.multiply(yn, a, out=tmp)
    jacobian[3:] /= z
    return ReferenceLevel(points_h=points_h, intensity=data.intensity.ravel().take(flat), jacobian=jacobian,
                          textured=textured, with_depth=with_depth)


def prepare_frame(gray: np.ndarray, depth: np.ndarray | None, K: np.ndarray,
                  params: DenseOdometryParams | None = None) -> PreparedFrame:
    """Pyramid of one RGB-D frame, re-usable as current frame and then as reference.

    gray: (h, w) grey image, 0-255 (uint8 or float); depth: (h, w) metres with invalid
    pixels as NaN/0/inf (None: a current-only frame without occlusion test); K: 3x3.
    The reference data (3-D points, intensities, Jacobians) are computed on first use
    and cached in the returned object.
    """
    params = params or DenseOdometryParams()
    params.validate()
    gray = np.asarray(gray)
    if gray.ndim != 2:
        raise ValueError(f"prepare_frame: gray must be a 2-D image, got shape {gray.shape}")
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError("prepare_frame: K must be a finite 3x3 camera matrix with fx, fy > 0")
    coarsest = params.finest_level + params.num_levels - 1
    if min(gray.shape) >> coarsest < 8:
        raise ValueError(f"prepare_frame: image {gray.shape} too small for pyramid level {coarsest}")
    has_depth = depth is not None
    if has_depth:
        depth = sanitize_depth(depth)
        if depth.shape != gray.shape:
            raise ValueError(f"prepare_frame: depth shape {depth.shape} != gray shape {gray.shape}")
    else:
        depth = np.full(gray.shape, np.nan, np.float32)
    intensity = np.ascontiguousarray(gray, dtype=np.float32)
    levels = [FrameLevel(intensity, depth, K)]
    for _ in range(coarsest):
        last = levels[-1]
        levels.append(FrameLevel(downsample_intensity(last.intensity),
                                 downsample_depth(last.depth) if has_depth else
                                 np.full(np.array(last.depth.shape) // 2, np.nan, np.float32),
                                 scale_intrinsics(last.K)))
    if has_depth and params.use_current_depth:
        for level in levels[params.finest_level:]:
            level.stencil_depth = stencil_depth_range(level.depth)
    return PreparedFrame(levels=levels, params=params, has_depth=has_depth)


# --------------------------------------------------------------------------- core


def student_t_weights(r: np.ndarray, sigma: float, nu: float) -> np.ndarray:
    """w = (nu + 1) / (nu + (r / sigma)^2), computed as (nu + 1) sigma^2 / (nu sigma^2 + r^2)."""
    s = sigma * sigma
    w = np.square(r)
    w += nu * s
    return np.divide((nu + 1.0) * s, w, out=w)


def student_t_scale(r: np.ndarray, nu: float, sigma0: float, tol: float = 1e-3,
                    max_iterations: int = 30, min_scale: float = 1e-3, count: int | None = None) -> float:
    """sigma with sigma^2 = mean(w(r; sigma) r^2): the fixed point of Kerl's iteration
    sigma^2 <- mean(w r^2), searched from sigma0.

    In s = sigma^2 and b_i = r_i^2 / (r_i^2 + nu s) it is the root of g(s) = (nu + 1)
    mean(b) - 1 (unique: g decreases). Newton steps on s, g'(s) = -(nu + 1)
    mean(b (1 - b)) / s, converge quadratically (two dot products over b per step);
    where a step would not stay positive, the fixed-point step s <- (nu + 1) s mean(b)
    is taken. Stops when sigma changes by less than ``tol``; never below ``min_scale``.
    ``count``: number of residuals when ``r`` is zero-padded (zeros add nothing to the
    sums); default r.size.
    """
    n = r.size if count is None else count
    if n == 0:
        return float("nan")
    r2 = np.square(r, dtype=np.float64 if r.dtype != np.float32 else np.float32)
    b = np.empty_like(r2)
    ones = np.ones(r2.size, r2.dtype)
    sigma = max(float(sigma0), min_scale)
    for _ in range(max_iterations):
        s = sigma * sigma
        np.add(r2, nu * s, out=b)
        np.divide(r2, b, out=b)
        mean_b = float(np.dot(b, ones)) / n
        spread = mean_b - float(np.dot(b, b)) / n  # mean(b (1 - b))
        fixed_point = (nu + 1.0) * s * mean_b
        newton = s + s * ((nu + 1.0) * mean_b - 1.0) / ((nu + 1.0) * spread) if spread > 0 else 0.0
        new = max(math.sqrt(newton if newton > 0 else fixed_point), min_scale)
        if abs(new - sigma) < tol:
            return new
        sigma = new
    return sigma


_scratch = threading.local()


def _scratch_array(name: str, rows: int, cols: int) -> np.ndarray:
    """A (rows, cols) float32 work array kept per thread and re-used by later calls
    (contents undefined; never returned or stored). The large temporaries of every
    iteration would otherwise each be fresh, page-faulting memory."""
    buffer = getattr(_scratch, name, None)
    if buffer is None or buffer.size < rows * cols:
        buffer = np.empty(rows * cols, np.float32)
        setattr(_scratch, name, buffer)
    return buffer[:rows * cols].reshape(rows, cols)


_REMAP_POINTS = 32766  # cv2.remap takes maps of fewer than SHRT_MAX columns


def _sample(image: np.ndarray, x: np.ndarray, y: np.ndarray, interpolation: int) -> np.ndarray:
    """(N,) float32 values of the (h, w) float32 ``image`` at the points (x, y) (1-D
    float32 pixel coordinates), NaN where the interpolation stencil leaves the image."""
    if 0 < x.size <= _REMAP_POINTS:
        return cv2.remap(image, x[None], y[None], interpolation, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=np.nan)[0]
    chunks = [_sample(image, x[i:i + _REMAP_POINTS], y[i:i + _REMAP_POINTS], interpolation)
              for i in range(0, x.size, _REMAP_POINTS)]
    return np.concatenate([np.empty(0, np.float32), *chunks])


def _residuals(ref: ReferenceLevel, cur: FrameLevel, T: np.ndarray,
               occlusion_tolerance: float | None, exposure_compensation: bool = False
               ) -> tuple[np.ndarray, np.ndarray]:
    """(r, valid), both (N,) over all reference points: r_i = I_cur(pi(T X_i)) - I_ref(p_i)
    where the point warps in front of the camera and its bilinear stencil lies in the
    image (and, with an ``occlusion_tolerance`` [m], it passes the occlusion test), 0
    elsewhere. Full-length arrays (no compaction) keep the Jacobians aligned with r.
    With ``exposure_compensation``, r_i = g I_cur(pi(T X_i)) - I_ref(p_i) with the gain
    g = sum I_ref / sum I_cur over the valid points (module docstring).

    OpenCV's remap interpolates (exactly, in float32); the stencil's depth range is
    read at the nearest 2x2 block centre, (u - 1/2, v - 1/2) rounded, i.e. the stencil's
    top-left pixel (at an exact integer coordinate, either block containing the point).
    """
    # K (R X + t), homogeneous pixel coordinates; divided by z >= 1e-3 (nearer points are dropped)
    q = np.matmul((cur.K @ T[:3]).astype(np.float32), ref.points_h, out=_scratch_array("q", 3, ref.size))
    z = q[2]
    uv = np.divide(q[:2], np.maximum(z, np.float32(1e-3)), out=q[:2])
    r = _sample(cur.intensity, uv[0], uv[1], cv2.INTER_LINEAR)  # I_cur at the warped points
    valid = np.isfinite(r)
    valid &= z > 1e-3
    if occlusion_tolerance is not None:
        # trusted only if the warped depth z is within the tolerance of the current depth:
        # [min, max] of the stencil's valid depths meets [z - tol, z + tol]
        uv -= np.float32(0.5)
        z_min = _sample(cur.stencil_depth[0], uv[0], uv[1], cv2.INTER_NEAREST)
        z_max = _sample(cur.stencil_depth[1], uv[0], uv[1], cv2.INTER_NEAREST)
        tol = np.float32(occlusion_tolerance)
        valid &= z_max > z - tol
        valid &= z_min < z + tol
    r[~valid] = 0.0
    if exposure_compensation:
        warped = float(np.sum(r, dtype=np.float64))  # sum of I_cur over the valid points
        if warped > 0:
            r *= np.float32(np.sum(ref.intensity, where=valid, dtype=np.float64) / warped)
    r -= ref.intensity
    r[~valid] = 0.0
    return r, valid


@dataclass
class _Evaluation:
    """Residuals of one level at one T with their Student-t scale (error = sigma^2)."""

    T: np.ndarray
    r: np.ndarray  # (N,) zero where not valid
    valid: np.ndarray  # (N,) bool
    count: int  # valid residuals
    sigma: float  # inf when fewer than the level's minimum

    @property
    def error(self) -> float:
        return self.sigma * self.sigma


def _evaluate(ref: ReferenceLevel, cur: FrameLevel, T: np.ndarray, sigma0: float, min_count: int,
              params: DenseOdometryParams, occlusion: bool) -> _Evaluation:
    """Residuals at T and, if at least ``min_count`` are valid, their scale from sigma0."""
    r, valid = _residuals(ref, cur, T, params.occlusion_tolerance_m if occlusion else None,
                          params.exposure_compensation)
    count = int(np.count_nonzero(valid))
    sigma = np.inf if count < min_count else student_t_scale(
        r, params.nu, sigma0, params.scale_tolerance, params.max_scale_iterations, params.min_scale, count)
    return _Evaluation(T, r, valid, count, sigma)


def _normal_equations(jacobian: np.ndarray, ev: _Evaluation, nu: float) -> tuple[np.ndarray, np.ndarray]:
    """(J^T W J, J^T W r) in float64, W the Student-t weights of the valid residuals."""
    wgt = student_t_weights(ev.r, np.float32(ev.sigma), np.float32(nu))
    wgt *= ev.valid
    Jw = np.multiply(jacobian, wgt, out=_scratch_array("Jw", *jacobian.shape))
    return (Jw @ jacobian.T).astype(np.float64), (Jw @ ev.r).astype(np.float64)


def _gauss_newton(jacobian: np.ndarray, evaluate, ev: _Evaluation, params: DenseOdometryParams):
    """Gauss-Newton iterations of one level from ``ev`` (see the module docstring), for
    any residual of the inverse-compositional form: ``jacobian`` (6, N) of the
    reference side, ``evaluate(T, sigma0) -> _Evaluation`` the residuals at T.

    Returns (the last accepted evaluation, iterations, the last J^T W J, failure reason
    or '')."""
    H = None
    for iteration in range(1, params.max_iterations + 1):
        H, g = _normal_equations(jacobian, ev, params.nu)
        solved, delta = cv2.solve(H, g[:, None], flags=cv2.DECOMP_LU)
        if not solved:  # singular: no gradient constrains the motion
            return ev, iteration, H, "no texture"
        delta = delta.ravel()
        if not np.isfinite(delta).all():
            return ev, iteration, H, "numerical failure"
        new = evaluate(ev.T @ se3_exp(-delta), ev.sigma)  # T exp(d)^-1
        if new.error > ev.error:
            return ev, iteration, H, ""  # undo (also when too few residuals are left)
        improvement = (ev.error - new.error) / ev.error
        ev = new
        if improvement < params.convergence_threshold:
            return ev, iteration, H, ""
    return ev, params.max_iterations, H, ""


def _invalid(T, reason, num_pixels=0, iterations=0, error=float("nan"), per_level=None):
    cov = np.diag(np.full(6, np.inf))
    T = T if np.all(np.isfinite(T)) else np.eye(4)
    return OdometryResult(T_cur_ref=T, covariance=cov, valid=False, reason=reason, num_pixels=int(num_pixels),
                          iterations=int(iterations), final_error=float(error),
                          iterations_per_level=per_level or [])


def estimate_motion_prepared(reference: PreparedFrame, current: PreparedFrame,
                             params: DenseOdometryParams | None = None,
                             T_init: np.ndarray | None = None) -> OdometryResult:
    """T_cur_ref between two prepared frames (reference needs depth); never raises on
    bad image content: failures come back as ``valid=False`` with a ``reason``.

    ``params`` defaults to the reference's; the pixel selection (min_gradient,
    max_pixels_per_level, texture fields) and the current frame's occlusion tables are
    fixed by the params given to :func:`prepare_frame`. ``T_init``: initial guess of
    T_cur_ref (e.g. the gyro's rotation with zero translation); identity if None.
    """
    params = params or reference.params
    params.validate()
    if not reference.has_depth:
        raise ValueError("estimate_motion: the reference frame needs a depth image")
    if reference.levels[0].intensity.shape != current.levels[0].intensity.shape:
        raise ValueError("estimate_motion: reference and current images differ in size")
    coarsest = params.finest_level + params.num_levels - 1
    if len(reference.levels) <= coarsest or len(current.levels) <= coarsest:
        raise ValueError("estimate_motion: frames prepared with fewer pyramid levels than params use")
    T0 = np.eye(4) if T_init is None else np.array(T_init, dtype=float)
    if T0.shape != (4, 4) or not np.all(np.isfinite(T0)):
        raise ValueError("estimate_motion: T_init must be a finite 4x4 transform")
    occlusion = params.use_current_depth and current.stencil_depth_ready

    finest = params.finest_level
    fine_ref = reference.reference_level(finest)
    fine_pixels = reference.levels[finest].intensity.size
    min_pixels = params.min_pixels(fine_pixels)
    if fine_ref.with_depth < min_pixels:
        return _invalid(T0, "too few valid pixels", fine_ref.size)
    if fine_ref.textured < params.min_textured_fraction * fine_pixels or fine_ref.size < min_pixels:
        return _invalid(T0, "no texture", fine_ref.size)  # (too few pixels above min_gradient)
    if current.textured_fraction(finest) < params.min_textured_fraction:
        return _invalid(T0, "no texture", 0)  # a blank current view matches nothing

    def level_problem(level: int):
        ref = reference.reference_level(level)
        cur = current.levels[level]
        level_min = max(6, int(min_pixels * ref.size / max(fine_ref.size, 1)))
        return ref.jacobian, lambda T, s: _evaluate(ref, cur, T, s, level_min, params, occlusion), level_min

    return coarse_to_fine(level_problem, T0, params.initial_scale, min_pixels, params, "no texture")


def coarse_to_fine(level_problem, T0: np.ndarray, sigma0: float, min_pixels: int,
                   params: DenseOdometryParams, singular_reason: str, extra_check=None) -> OdometryResult:
    """Gauss-Newton over ``params.levels``, coarsest first, from ``T0`` (module
    docstring), for any inverse-compositional residual: ``level_problem(level)`` gives
    (jacobian (6, N), evaluate(T, sigma0) -> _Evaluation, fewest valid residuals). The
    finest level starts from T0 when that is the better start. The result is checked
    for enough residuals (``min_pixels``), a finite covariance sigma^2 (J^T W J)^-1
    (``singular_reason`` when J^T W J is singular), ``extra_check(final evaluation)`` (a
    failure reason or ''), an error not above the one at T0, and a plausible motion."""
    finest = params.finest_level
    T, sigma = T0, sigma0
    total_iterations, per_level = 0, []
    H = ev = None
    initial_error = np.inf
    for level in params.levels:
        jacobian, evaluate, level_min = level_problem(level)
        ev = evaluate(T, sigma)
        if ev.count < level_min:
            if level == finest:
                return _invalid(T, "too few valid pixels", ev.count, total_iterations, per_level=per_level)
            per_level.append(0)
            continue
        if level == finest:
            # error at the initial guess: when the coarse levels led astray from a better
            # guess (e.g. an accurate prediction), the finest level starts from the guess
            at_guess = ev if len(params.levels) == 1 else evaluate(T0, ev.sigma)
            initial_error = at_guess.error
            ev = at_guess if at_guess.error < ev.error else ev
        ev, iterations, H, reason = _gauss_newton(jacobian, evaluate, ev, params)
        total_iterations += iterations
        if reason:
            reason = singular_reason if reason == "no texture" else reason
            return _invalid(ev.T, reason, ev.count, total_iterations, ev.error, per_level)
        per_level.append(iterations)
        T, sigma = ev.T, ev.sigma

    num_pixels, error = ev.count, ev.error
    if not np.all(np.isfinite(T)) or H is None:
        return _invalid(T, "numerical failure", num_pixels, total_iterations, error, per_level)
    try:
        covariance = sigma * sigma * np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return _invalid(T, singular_reason, num_pixels, total_iterations, error, per_level)
    result = OdometryResult(T_cur_ref=T, covariance=covariance, valid=True, reason="", num_pixels=int(num_pixels),
                            iterations=total_iterations, final_error=float(error), iterations_per_level=per_level)
    extra = extra_check(ev) if extra_check is not None else ""
    if num_pixels < min_pixels:
        result.valid, result.reason = False, "too few valid pixels"
    elif not np.all(np.isfinite(covariance)):
        result.valid, result.reason = False, "numerical failure"
    elif extra:
        result.valid, result.reason = False, extra
    elif error > initial_error * (1.0 + 1e-6):
        result.valid, result.reason = False, "error increased"
    elif (np.linalg.norm(T[:3, 3]) > params.max_translation_m
          or rotation_angle(T[:3, :3]) > params.max_rotation_rad):
        result.valid, result.reason = False, "implausible motion"
    return result


def estimate_motion(reference_gray: np.ndarray, reference_depth: np.ndarray, current_gray: np.ndarray,
                    K: np.ndarray, params: DenseOdometryParams | None = None, T_init: np.ndarray | None = None,
                    current_depth: np.ndarray | None = None) -> OdometryResult:
    """T_cur_ref from raw images (prepares both frames; use :func:`prepare_frame` and
    :func:`estimate_motion_prepared`, or :class:`DenseOdometry`, to re-use a reference).
    ``current_depth`` enables the occlusion test."""
    params = params or DenseOdometryParams()
    reference = prepare_frame(reference_gray, reference_depth, K, params)
    current = prepare_frame(current_gray, current_depth, K, params)
    return estimate_motion_prepared(reference, current, params, T_init)


class DenseOdometry:
    """Frame-to-frame tracker: each frame is prepared once, tracked as the current frame,
    then kept as the next reference (its reference data are built on that first use).

    Holds the last frame as state; a Drake system should keep a ``PreparedFrame`` in
    its Context instead and call :func:`estimate_motion_prepared`.
    """

    def __init__(self, K: np.ndarray, params: DenseOdometryParams | None = None):
        self.K = np.asarray(K, dtype=float)
        self.params = params or DenseOdometryParams()
        self.params.validate()
        self.reference: PreparedFrame | None = None

    def track(self, gray: np.ndarray, depth: np.ndarray, T_init: np.ndarray | None = None) -> OdometryResult | None:
        """T_cur_ref of this frame w.r.t. the previous one (None for the first frame)."""
        frame = prepare_frame(gray, depth, self.K, self.params)
        result = None if self.reference is None else estimate_motion_prepared(
            self.reference, frame, self.params, T_init)
        self.reference = frame
        return result
