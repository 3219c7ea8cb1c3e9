"""Free-space evidence: how far each horizontal direction around the vehicle was seen to
be free, and how long ago (the map's counterpart of "no data", Sec. V; PX4's collision
prevention treats a direction without distance data as blocked, ``CP_GO_NO_DATA``).

The obstacle map (``systems/obstacle_map.py``) holds what was seen; a direction the
camera never looked at holds nothing, which the avoidance alone cannot tell from free
space. This block keeps, per azimuth bin b of the horizontal plane (``n_bins`` equal
bins from -180 deg), a free distance F_b [m] and the time it was last measured:

Measurement (each depth frame, every ``stride``-th pixel of each row and column). A
valid pixel's return p (in H, O_H = O_Q, mapped as ``ObstacleSectors`` maps its
points) ends a ray that is free up to p, and the frame proves its azimuth bin free up
to the return's horizontal distance,

    h_free(p) = |p_xy|,      F_b = max of h_free over the frame's returns in bin b,

by the floor-standing argument the avoidance's vertical band (A0) also makes: the ray
runs below the vehicle's height all the way (the camera looks 30 deg down), so an
obstacle standing on the floor and reaching the vehicle's height anywhere nearer in
that azimuth would have blocked it; a return on the floor 3 m away proves 3 m. (An
overhang at the vehicle's height with nothing below it, a shelf, is what it cannot
prove; the obstacle map's particles, not this, keep the vehicle off what is seen.) A
bin the frame gives a return in is replaced (the newest evidence wins: a door that
closed is no longer free); a bin without one keeps its evidence. Invalid pixels (no
depth: out of range, or nearer than the sensor's minimum) prove nothing.

Time update (``update_period_s``, eq. 14's trapezoid without noise): the evidence is
stored in a frame S that does not yaw (S = H rotated by the accumulated yaw psi_S), so
a rotation only moves psi_S, and a displacement u (H_k, eq. 14) moves every bin's
frontier point F_b e_b to F_b e_b - u_S, i.e. to first order

    F_b <- max(0, F_b - e_b . u_S),      u_S = R_z(psi_S) u

(nearer when moving towards it, farther when moving away, by what was just flown).
Evidence older than ``max_age_s`` is dropped (F = 0: unknown), as the map's particles.

Output ``free_distance`` (n_bins): F at the centres of the bins of *H* (from -180 deg +
half a bin, positive to the right of x_H), read from S at psi_S; 0 where unknown.
Served from the state, refreshed by both updates. Non-finite velocity or yaw-rate
inputs are replaced by their last finite samples (zero before any), as in the map.
"""

import math
from dataclasses import dataclass

import numpy as np

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.sensors import ImageDepth32F

from systems.frames import rotate_z
from systems.obstacle_map import azimuth_column, eq14_motion, eq14_velocity_samples
from systems.obstacle_sectors import camera_points_H, pixel_rays

#: the memory state: eq. 14's samples (``eq14_velocity_samples``' layout), then psi_S
_PSI_S = 5


@dataclass
class FreeSpaceParams:
    """Free-space evidence per horizontal direction (module docstring)."""

    n_bins: int = 36
    """Azimuth bins over 360 deg [1] (10 deg each, the obstacle map's azimuth cells)."""
    max_age_s: float = 10.0
    """Evidence older than this is dropped [s] (the map's ``max_age_s``)."""
    update_period_s: float = 0.01
    """Period of the time update [s] (the map's eq. 14 rate)."""
    stride: int = 2
    """Every stride-th pixel of each image row and column is used [1] (2: a quarter of
    the 240 x 320 pixels, ~1 ms a frame)."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        if not (isinstance(self.n_bins, (int, np.integer)) and self.n_bins >= 4):
            raise ValueError(f"free_space.n_bins must be an integer >= 4, got {self.n_bins!r}")
        if not (isinstance(self.stride, (int, np.integer)) and self.stride >= 1):
            raise ValueError(f"free_space.stride must be an integer >= 1, got {self.stride!r}")
        for name in ("max_age_s", "update_period_s"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"free_space.{name} must be positive and finite, got {value!r}")


def bins_in_S(azimuth_H: np.ndarray, psi_S: float, n_bins: int) -> np.ndarray:
    """Bin of S holding H-azimuths ``azimuth_H`` [rad], S being H rotated by psi_S."""
    return azimuth_column(np.column_stack([np.cos(azimuth_H + psi_S), np.sin(azimuth_H + psi_S)]), n_bins)


def frame_evidence(P: np.ndarray, psi_S: float, n_bins: int):
    """(bins, F): the bins of S that returns P (N, 3) in H fall in, and each one's
    h_free, the farthest horizontal distance of its returns (module docstring)."""
    bins = bins_in_S(np.arctan2(P[:, 1], P[:, 0]), psi_S, n_bins)
    measured = np.zeros(n_bins)
    np.maximum.at(measured, bins, np.hypot(P[:, 0], P[:, 1]))
    hit = np.unique(bins)
    return hit, measured[hit]


def bin_centres(n_bins: int) -> np.ndarray:
    """Azimuths [rad] of the bin centres, from -pi + half a bin."""
    return -math.pi + (np.arange(n_bins) + 0.5) * (2 * math.pi / n_bins)


class FreeSpaceMap(LeafSystem):
    """Free distance per horizontal direction, moved with the vehicle (module docstring).

    .. pydrake_system::

        name: FreeSpaceMap
        input_ports:
        - depth_image
        - phi_theta_hat
        - v_hat
        - psi_dot_hat
        output_ports:
        - free_distance

    ``depth_image``: ImageDepth32F [m], NaN (or 0 / inf) invalid, as from
    ``DepthNoiseModel``, with the camera's intrinsics ``K`` and mounting (R_C^Q,
    ^Q p_C); ``phi_theta_hat``: roll and pitch estimates [rad] (non-finite: level),
    both read every ``period_s`` from ``offset_s``. An image of another size gives no
    evidence.
    """

    def __init__(self, params: FreeSpaceParams, K: np.ndarray, width: int, height: int,
                 R_QC: np.ndarray, p_QC, period_s: float, offset_s: float):
        super().__init__()
        params.validate()
        if not (period_s > 0 and offset_s >= 0):
            raise ValueError("FreeSpaceMap: need period_s > 0 and offset_s >= 0")
        self.params, self.period_s = params, period_s
        n = params.n_bins
        self._centres = bin_centres(n)
        self._e = np.column_stack([np.cos(self._centres), np.sin(self._centres)])
        self._rays_C = pixel_rays(K, width, height, params.stride)
        self._R_QC = np.asarray(R_QC, dtype=float)
        self._p_QC = np.asarray(p_QC, dtype=float).reshape(3, 1)
        self._image_shape = (height, width)
        self._depth = self.DeclareAbstractInputPort(
            "depth_image", AbstractValue.Make(ImageDepth32F(width, height)))
        self._attitude = self.DeclareVectorInputPort("phi_theta_hat", 2)
        self._v = self.DeclareVectorInputPort("v_hat", 3)
        self._psi_dot = self.DeclareVectorInputPort("psi_dot_hat", 1)
        self._free = self.DeclareDiscreteState(n)                  # F_b in S [m]
        self._seen = self.DeclareDiscreteState(BasicVector(np.full(n, -np.inf)))  # time [s]
        self._memory = self.DeclareDiscreteState(6)
        self._out = self.DeclareDiscreteState(n)                   # F at H's bin centres
        self.DeclarePeriodicDiscreteUpdateEvent(params.update_period_s, 0.0, self._time_update)
        self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._measurement)
        self.DeclareStateOutputPort("free_distance", self._out)

    def _publish(self, discrete_state, t: float) -> None:
        """The output: F (unknown when too old) at H's bin centres."""
        free = discrete_state.get_value(int(self._free)).copy()
        free[t - discrete_state.get_value(int(self._seen)) > self.params.max_age_s] = 0.0
        psi_S = discrete_state.get_value(int(self._memory))[_PSI_S]
        in_S = bins_in_S(self._centres, psi_S, self.params.n_bins)
        discrete_state.get_mutable_value(int(self._out))[:] = free[in_S]

    def returns_H(self, depth: np.ndarray, phi: float, theta: float) -> np.ndarray:
        """The valid returns (N, 3) in H of a depth image (height, width) [m]."""
        stride = self.params.stride
        z = depth[::stride, ::stride].ravel()
        with np.errstate(invalid="ignore"):
            valid = np.flatnonzero(np.isfinite(z) & (z > 0))
        return camera_points_H(self._rays_C[:, valid], z[valid], self._R_QC, self._p_QC, phi, theta).T

    def _measurement(self, context, discrete_state):
        depth = self._depth.Eval(context).data[:, :, 0]
        phi, theta = self._attitude.Eval(context)
        if not (np.isfinite(phi) and np.isfinite(theta)):
            phi, theta = 0.0, 0.0
        P = self.returns_H(depth, phi, theta) if depth.shape == self._image_shape else np.zeros((0, 3))
        psi_S = discrete_state.get_value(int(self._memory))[_PSI_S]
        hit, free = frame_evidence(P, psi_S, self.params.n_bins)
        discrete_state.get_mutable_value(int(self._free))[hit] = free
        discrete_state.get_mutable_value(int(self._seen))[hit] = context.get_time()
        self._publish(discrete_state, context.get_time())

    def _time_update(self, context, discrete_state):
        memory = discrete_state.get_mutable_value(int(self._memory))
        samples = eq14_velocity_samples(memory, self._v.Eval(context), self._psi_dot.Eval(context)[0])
        u, psi_step = eq14_motion(*samples, self.params.update_period_s)  # u in H_k
        psi_S = float(memory[_PSI_S])
        free = discrete_state.get_mutable_value(int(self._free))
        free[:] = np.maximum(free - self._e @ rotate_z(u, psi_S)[:2], 0.0)
        memory[_PSI_S] = math.remainder(psi_S + float(psi_step), 2 * math.pi)
        self._publish(discrete_state, context.get_time())
