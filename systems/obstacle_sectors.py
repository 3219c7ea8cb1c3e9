"""Obstacle sectors: the closest point of each of n x m depth-image sectors, in H (Sec. III).

The paper's obstacle-avoidance module "divides the depth camera images ... into n x m
sectors, and extracts the closest point in each sector", ^C p_ij, then maps it with the
extrinsics (^Q p_C, R_C^Q) and the roll and pitch estimates into the horizontal frame:

    ^H p_ij = R_Q^H(phi_hat, theta_hat) (R_C^Q ^C p_ij + ^Q p_C)          (Sec. III)

(O_H = O_Q, so the last step is a pure rotation.) Here:

* the image (``width`` x ``height`` pixels; portrait, 240 x 320 by default) is cut into
  ``n_sectors`` columns and ``m_sectors`` rows of (nearly) equal size; sector s = j n + i
  is column i (left to right) of row j (top to bottom);
* invalid depth (NaN from ``DepthNoiseModel``; also 0 and inf, Drake's own too-near /
  too-far markers, and negatives) is skipped: it never yields a point at 0 m;
* a sector needs ``min_valid_pixels`` valid pixels, otherwise it has no point;
* "closest" is robust: the pixel whose depth is the ``closest_percentile``-th percentile
  of the sector's valid depths (numpy's "higher" method: the order statistic of rank
  ceil(q/100 (N - 1)), N valid pixels), not the single minimum. For any q > 0 and
  N >= 2 that rank is at least 1, so one outlier pixel nearer than everything else can
  never become the sector's point; with the default 2 % and a full 40 x 40 sector the
  nearest 32 pixels are passed over. The price: an obstacle covering less than q % of
  the sector's valid pixels is seen through. q = 0 is the paper's literal minimum;
* the chosen pixel (u, v) with its depth z (Drake depth is along the optical axis) is
  back-projected with the intrinsics, ^C p = z K^-1 (u, v, 1)^T (Drake/OpenCV pixel
  centres at integer coordinates).
"""

from dataclasses import dataclass

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from systems.frame_pipeline import ProcessingLatencyParams, ReleaseQueue, pipeline_step, released_output
from systems.frames import p_Q_from_p_C, v_H_from_v_Q
from systems.shared_value import SharedValue

#: columns of one sector's row in the ``points`` output
POINT_FIELDS = ("x", "y", "z", "valid")


@dataclass
class ObstacleSectorsParams:
    """Sectors of the depth image and the choice of their closest point (Sec. III)."""

    n_sectors: int = 6
    """n: sectors across the image width (columns) [1]; 240 px / 6 = 40 px (Sec. III)."""
    m_sectors: int = 8
    """m: sectors along the image height (rows) [1]; 320 px / 8 = 40 px, so the sectors
    of the portrait image are square (Sec. III)."""
    min_valid_pixels: int = 30
    """Valid depth pixels a sector needs to yield a point [1]; fewer: no point."""
    closest_percentile: float = 2.0
    """q: percentile [%] of a sector's valid depths taken as its "closest" point (the
    pixel of rank ceil(q/100 (N-1)) in depth order), robust to outlier pixels; 0 gives
    the paper's single minimum."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        for name in ("n_sectors", "m_sectors", "min_valid_pixels"):
            value = getattr(self, name)
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ValueError(f"obstacle_sectors.{name} must be an integer >= 1, got {value!r}")
        if not 0.0 <= self.closest_percentile < 100.0:
            raise ValueError("obstacle_sectors.closest_percentile must be in [0, 100), "
                             f"got {self.closest_percentile!r}")


def sector_labels(width: int, height: int, n_sectors: int, m_sectors: int) -> np.ndarray:
    """(height, width) array: the sector index j n + i of every pixel."""
    columns = (np.arange(width) * n_sectors) // width
    rows = (np.arange(height) * m_sectors) // height
    return rows[:, None] * n_sectors + columns[None, :]


def sector_table(labels: np.ndarray, n_labels: int) -> np.ndarray:
    """(n_labels, P) flat pixel indices of every sector (P: the largest sector's size),
    padded with ``labels.size``, an index past the image (read as invalid depth)."""
    flat = labels.ravel()
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=n_labels)
    table = np.full((n_labels, counts.max()), flat.size)
    sorted_labels = flat[order]
    table[sorted_labels, np.arange(flat.size) - (np.cumsum(counts) - counts)[sorted_labels]] = order
    return table


def closest_pixels(depth: np.ndarray, table: np.ndarray, params: ObstacleSectorsParams):
    """The robust closest pixel of every sector (vectorised over sectors).

    ``depth``: (height, width) [m]; ``table``: :func:`sector_table`. Returns
    (index, z, valid): per sector the flat pixel index and depth of its chosen pixel and
    whether it has one (index -1 and z NaN where not). The pixel of rank
    r = ceil(q/100 (N - 1)) in depth order among the N valid pixels is found with a
    partial sort (argpartition) of each sector at the largest rank, then a sort of only
    those few nearest pixels.
    """
    z = np.append(np.asarray(depth, dtype=np.float64).ravel(), np.inf)
    z[~(np.isfinite(z) & (z > 0.0))] = np.inf  # invalid: never chosen below rank N - 1
    Z = z[table]  # (sectors, P)
    counts = np.count_nonzero(np.isfinite(Z), axis=1)
    valid = counts >= params.min_valid_pixels
    rank = np.ceil(params.closest_percentile / 100.0 * (counts - 1) - 1e-9).astype(int)
    rank = np.clip(rank, 0, np.maximum(counts - 1, 0))
    k = int(rank.max())
    nearest = np.argpartition(Z, k, axis=1)[:, :k + 1]  # the k + 1 nearest, unordered
    by_depth = np.argsort(np.take_along_axis(Z, nearest, axis=1), axis=1)
    sectors = np.arange(len(table))
    chosen = table[sectors, nearest[sectors, by_depth[sectors, rank]]]
    index = np.where(valid, chosen, -1)
    z_chosen = np.where(valid, z[chosen], np.nan)
    return index, z_chosen, valid


def pixel_rays(K: np.ndarray, width: int, height: int, stride: int = 1) -> np.ndarray:
    """Rays K^-1 (u, v, 1)^T at unit depth (3, P) of every ``stride``-th pixel column and
    row, in the row-major order of ``depth[::stride, ::stride].ravel()``."""
    v, u = np.mgrid[0:height:stride, 0:width:stride]
    return np.linalg.solve(np.asarray(K, dtype=float),
                           np.vstack([u.ravel(), v.ravel(), np.ones(u.size)]))


def camera_points_H(rays_C: np.ndarray, z: np.ndarray, R_QC: np.ndarray, p_QC: np.ndarray,
                    phi: float, theta: float) -> np.ndarray:
    """Points (3, k) in H of pixels with rays ``rays_C`` (3, k) at depths ``z`` (k,) [m]:
    ^H p = R_Q^H (R_C^Q z ray + ^Q p_C) (O_H = O_Q: rotation only). ``p_QC`` (3, 1)."""
    return v_H_from_v_Q(p_Q_from_p_C(rays_C * z, R_QC, p_QC), phi, theta)


def unpack_points(points: np.ndarray):
    """(P, valid) from a ``points`` vector: P (S, 3) in H [m] (NaN rows where invalid),
    valid (S,) bool. Rows with valid = 1 but non-finite coordinates count as invalid."""
    rows = np.asarray(points, dtype=float).reshape(-1, len(POINT_FIELDS))
    P = rows[:, :3]
    valid = (rows[:, 3] > 0.5) & np.all(np.isfinite(P), axis=1)
    return P, valid


class ObstacleSectors(LeafSystem):
    """Closest point of each of the n x m depth-image sectors, expressed in H (Sec. III).

    .. pydrake_system::

        name: ObstacleSectors
        input_ports:
        - depth_image
        - phi_theta_hat
        output_ports:
        - points
        - frame_attitude
        - frame_time
        - missing_frames

    ``depth_image``: ImageDepth32F in metres, NaN (or 0 / inf) = invalid, as from
    ``DepthNoiseModel``; ``phi_theta_hat``: roll and pitch estimates [rad]; when either
    is not finite the frame is mapped as if the vehicle were level (the points are then
    tilted by the true attitude, a few degrees in flight, rather than lost).

    ``points`` (size 4 n m): row s = j n + i of sector (column i, row j) is
    (^H x, ^H y, ^H z [m], valid); a sector without a point has valid = 0 and NaN
    coordinates, so a consumer that ignores the flag fails loudly instead of seeing an
    obstacle at O_H. :func:`unpack_points` splits the vector. The output is discrete
    state sampled every ``period_s`` from ``offset_s`` (wire the offset after the depth
    source's sample time); before the first frame no sector has a point.
    ``frame_attitude`` (2): the phi, theta [rad] the current points were rotated with
    (0, 0 for a non-finite estimate), so that a consumer can tell what the frame saw
    (``systems/camera_view.py``). ``frame_time`` (1): the capture time of the current
    points [s] (-1 before the first frame). ``missing_frames`` (1): count of frames that
    did not arrive (an image of the wrong size, e.g. empty): they give no points.

    With ``latency`` (``ProcessingLatencyParams``), each frame's ``points``,
    ``frame_attitude`` and ``frame_time`` appear after the transfer, the sectors' compute
    time and the link (``systems/frame_pipeline.py``), computed at the capture with the
    attitude of that instant; a frame that finds the worker busy is dropped.
    """

    def __init__(self, params: ObstacleSectorsParams, K: np.ndarray, width: int, height: int,
                 period_s: float, offset_s: float, R_QC: np.ndarray, p_QC: np.ndarray,
                 latency: ProcessingLatencyParams | None = None):
        super().__init__()
        params.validate()
        if latency is not None:
            latency.validate()
        if not (period_s > 0 and offset_s >= 0):
            raise ValueError("ObstacleSectors: need period_s > 0 and offset_s >= 0")
        if params.n_sectors > width or params.m_sectors > height:
            raise ValueError(f"obstacle_sectors: {params.n_sectors} x {params.m_sectors} sectors "
                             f"do not fit a {width} x {height} image")
        self.params, self.period_s, self._offset_s, self._latency = params, period_s, offset_s, latency
        self.n_points = params.n_sectors * params.m_sectors
        self._table = sector_table(
            sector_labels(width, height, params.n_sectors, params.m_sectors), self.n_points)
        self._rays_C = pixel_rays(K, width, height)  # every pixel's ray in C, (3, width height)
        self._R_QC = np.asarray(R_QC, dtype=float)
        self._p_QC = np.asarray(p_QC, dtype=float).reshape(3, 1)  # column: broadcasts over points
        self._depth = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self._attitude = self.DeclareVectorInputPort("phi_theta_hat", 2)
        self._points = self.DeclareDiscreteState(BasicVector(self._no_points()))
        self._frame_attitude = self.DeclareDiscreteState(2)
        self._frame_time = self.DeclareDiscreteState(BasicVector([-1.0]))
        self._missing = self.DeclareDiscreteState(1)
        self._image_shape = (height, width)
        self.DeclareStateOutputPort("missing_frames", self._missing)
        if latency is None:
            self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._on_frame)
            for name, state in (("points", self._points), ("frame_attitude", self._frame_attitude),
                                ("frame_time", self._frame_time)):
                self.DeclareStateOutputPort(name, state)
            return
        self._busy_until = self.DeclareDiscreteState(BasicVector([-np.inf]))
        self._released = self.DeclareAbstractState(AbstractValue.Make(SharedValue(
            ReleaseQueue.start(np.concatenate([self._no_points(), [0.0, 0.0, -1.0]])))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, offset_s, self._on_delayed_frame)
        rows = 4 * self.n_points
        for name, part in (("points", slice(0, rows)), ("frame_attitude", slice(rows, rows + 2)),
                           ("frame_time", slice(rows + 2, rows + 3))):
            self.DeclareVectorOutputPort(name, part.stop - part.start, released_output(self._released, part),
                                         prerequisites_of_calc={self.time_ticket(),
                                                                self.abstract_state_ticket(self._released)})

    def _no_points(self) -> np.ndarray:
        rows = np.full((self.n_points, len(POINT_FIELDS)), np.nan)
        rows[:, 3] = 0.0
        return rows.ravel()

    def points_H(self, depth: np.ndarray, phi: float, theta: float) -> np.ndarray:
        """The ``points`` vector of one depth image (height, width) [m] at roll ``phi`` and
        pitch ``theta`` [rad]."""
        index, z, valid = closest_pixels(depth, self._table, self.params)
        rows = self._no_points().reshape(self.n_points, len(POINT_FIELDS))
        if valid.any():
            rows[valid, :3] = camera_points_H(self._rays_C[:, index[valid]], z[valid], self._R_QC,
                                              self._p_QC, phi, theta).T
            rows[valid, 3] = 1.0
        return rows.ravel()

    def _on_delayed_frame(self, context, state):
        """The frame through the pipeline (latency): processed unless the worker is busy,
        its result queued for release."""
        lat, t = self._latency, context.get_time()
        busy = state.get_mutable_discrete_state(int(self._busy_until))
        processed, busy_until, release = pipeline_step(busy.GetAtIndex(0), t - self._offset_s,
                                                       lat.sectors_compute_s, lat.transfer_s, lat.link_s)
        if not processed:
            return
        busy.SetAtIndex(0, busy_until)
        discrete = state.get_mutable_discrete_state()
        self._on_frame(context, discrete)
        result = np.concatenate([discrete.get_value(int(self._points)),
                                 discrete.get_value(int(self._frame_attitude)),
                                 discrete.get_value(int(self._frame_time))])
        queue = context.get_abstract_state(int(self._released)).get_value().value
        state.get_mutable_abstract_state(int(self._released)).set_value(
            SharedValue(queue.push(release, result, t)))

    def _on_frame(self, context, discrete_state):
        phi, theta = self._attitude.Eval(context)
        if not (np.isfinite(phi) and np.isfinite(theta)):
            phi, theta = 0.0, 0.0
        depth = self._depth.Eval(context).data[:, :, 0]
        if depth.shape != self._image_shape:  # no frame arrived: no points, counted
            discrete_state.get_mutable_vector(int(self._points)).SetFromVector(self._no_points())
            discrete_state.get_mutable_vector(int(self._missing)).SetAtIndex(
                0, discrete_state.get_vector(int(self._missing)).GetAtIndex(0) + 1)
            return
        discrete_state.get_mutable_vector(int(self._points)).SetFromVector(
            self.points_H(depth, phi, theta))
        discrete_state.get_mutable_vector(int(self._frame_attitude)).SetFromVector([phi, theta])
        discrete_state.get_mutable_vector(int(self._frame_time)).SetAtIndex(
            0, context.get_time() - self._offset_s)
