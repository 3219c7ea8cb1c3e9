"""Local obstacle map: a particle filter of obstacle points around the vehicle (Sec. V, eq. 14).

The map extends the camera's field of view over time (the pan-scanning sweeps it) with
a Bayesian filter of obstacle points expressed in the moving horizontal frame H:

Measurement step (camera rate). Space around O_H is cut into cells of azimuth
(atan2(^H y, ^H x), positive to the right of x_H as yaw is) and zenith distance (angle
from the up direction -z_H: 0 up, 90 deg horizontal, 180 deg down). Each measured point
of the current frame (the sector points of ``ObstacleSectors``) enters as
``particles_per_point`` copies spread by an isotropic Gaussian of std ``spread_m``, and
every cell receiving a new particle is cleared of its older ones ("overwrites any other
point possibly present in that cell", for a reactive map; a copy spread into a
neighbouring cell measures that cell too, else copies would pile up there frame after
frame and fill the pool while hovering). Several points of one frame
falling into the same cell all stay (the paper processes points one by one; keeping
only the last would lose the nearest at random). Cells that see nothing keep their
particles: that is what lets the map remember a wall the camera has panned away from.
Given the camera's ``CameraView``, a frame clears only the particles of its cells that
lie inside the frame's field of view: a cell cut by the image border is seen only in
part, and what lies beyond the border is not contradicted by what the frame sees
(without this, an obstacle leaving the view through a panning border cell was replaced
by the far background seen beside it: measured, the arena column approached sideways
after a 45 deg turn was forgotten and hit, 0.27 m).
Cells are judged by the particles' current positions (they move with eq. 14).

Time update (``update_period_s``, faster than the camera), eq. 14 for each particle i:

    p_i^{k+1}   = R_z(psi_{k,k+1})^T (p_i^k - u),
    u           = dT (R_z(psi_{k,k+1}) ^H v^{k+1} + ^H v^k + n_v) / 2,
    psi_{k,k+1} = dT (psi_dot^{k+1} + psi_dot^k + n_psi) / 2

(the R_z in u is ours, see below; the paper's u has none).

The paper prints "v^{k+1} - v^k" and "psi_dot^{k+1} - psi_dot^k": with a minus, a vehicle
flying at constant velocity would not move relative to its obstacles at all (u = dT n_v
/ 2). The displacement over [t_k, t_{k+1}] is the integral of the velocity, whose
trapezoid rule is dT (v^k + v^{k+1}) / 2 — a sum; this module implements the sum (and
tests it); likewise for the yaw. The sign of the rotation checks out: H_{k+1} is H_k
translated by u and yawed by psi_{k,k+1} about z_H, so a fixed point has H_{k+1}
coordinates R_z(psi_{k,k+1})^T (p^k - u) with u in H_k coordinates. For that, v^{k+1}
(an H_{k+1} vector) is first expressed in H_k, R_z(psi_{k,k+1}) v^{k+1}
(``frame_consistent_u``, default); the paper's formula mixes the two frames, an error
of dT^2 psi_dot |v| / 2 per step that does not average out while yawing one way
(0.05 mm per 10 ms step at 1 m/s and 1 rad/s: 5 mm/s, 2 cm over a 4 s particle life).
With ``frame_consistent_u = False`` the update is the paper's formula exactly.

n_v, n_psi are zero-mean Gaussian samples with covariances diag(``n_v_std_mps``^2) and
``n_psi_std_radps``^2, drawn independently for every particle slot at every step (the
spread of the particles then grows like the uncertainty of the dead reckoning), from a
generator seeded with (``seed``, 0, k) for time-update step k and (``seed``, 1, frame)
for the measurement spread: reproducible and independent of the simulator's steps.
With zero noise the update is exact eq. 14. A particle measured between two updates is
moved by the fraction of the step since it was measured (u and psi_{k,k+1} scaled), not
by the whole step. The first update uses the current velocity for both samples.

Particles expire when older than ``max_age_s`` (``blind_max_age_s`` for those in the
camera's blind zone, nearer than ``min_observable_range_m``) or farther than
``max_range_m`` from O_H (points measured beyond ``max_range_m`` do not enter). The
pool has a fixed capacity; when a frame needs more free slots than there are, its
particles replace, oldest first, those beyond the ``particles_per_point`` nearest of
their cell, and only then the oldest of all (measured: memory of partly seen cells can
fill the 4096 slots in ~3 s; replacing the oldest first then erased a remembered
column 3.5 s after it left the view).
"""

from dataclasses import dataclass, field

import numpy as np

from pydrake.systems.framework import BasicVector, LeafSystem

from systems.camera_view import CameraView
from systems.frames import rotate_z
from systems.obstacle_sectors import unpack_points

#: columns of one particle's row in the ``particles`` output
PARTICLE_FIELDS = ("x", "y", "z", "age", "valid")
#: columns of a particle's row in the state: birth time [s] instead of age
_X, _BIRTH, _VALID = slice(0, 3), 3, 4
#: layout of the memory state: ^H v^k (3), psi_dot^k, 1 when they hold a sample; the
#: capture time of the last frame measured (delayed frames)
_V_PREV, _PSI_DOT_PREV, _HAS_PREV, _LAST_FRAME = slice(0, 3), 3, 4, 5


@dataclass
class ObstacleMapParams:
    """Local obstacle map (Sec. V): cells, particles, time update (eq. 14), expiry."""

    n_azimuth: int = 36
    """Cells in azimuth over 360 deg [1] (10 deg each) (Sec. V)."""
    n_zenith: int = 9
    """Cells in zenith distance over 180 deg [1] (20 deg each) (Sec. V)."""
    particles_per_point: int = 10
    """Copies of every measured point entering its cell as particles [1] (Sec. V)."""
    spread_m: float = 0.01
    """Std of the isotropic Gaussian spread of the copies around the point [m]."""
    capacity: int = 4096
    """N: particles in the fixed-size pool [1]; must hold one frame (points x copies)."""
    update_period_s: float = 0.01
    """dT: period of the time update (eq. 14) [s] (100 Hz, faster than the camera)."""
    frame_consistent_u: bool = True
    """Express v^{k+1} (an H_{k+1} vector) in H_k as R_z(psi_{k,k+1}) v^{k+1} before the
    trapezoid of u (eq. 14). False: the paper's literal formula, whose particles drift
    at ~dT psi_dot |v| / 2 [m/s] while yawing (5 mm/s at 1 m/s, 1 rad/s, 100 Hz)."""
    n_v_std_mps: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.05])
    """Std of n_v per H axis [m/s] (eq. 14; covariance diag(std^2)): the noise of the
    velocity estimate ^H v_hat_Q."""
    n_psi_std_radps: float = 0.01
    """Std of n_psi [rad/s] (eq. 14): the noise of the yaw-rate estimate."""
    min_observable_range_m: float = 0.7
    """Particles nearer than this to O_Q [m] lie in the depth camera's blind zone (~0.5 m
    minimum range plus the camera's offset from O_Q): a farther measurement in their cell
    does not replace them, so a close obstacle is remembered until ``blind_max_age_s``."""
    blind_max_age_s: float = 12.0
    """Particles nearer than ``min_observable_range_m`` expire when older than this [s]
    (instead of ``max_age_s``): the camera cannot see them again, so with the shorter
    limit a vehicle held against an obstacle by a steady push would forget it after
    ``max_age_s`` and creep in (measured with a 4 s limit: the arena column, pushed at
    0.37 m/s, forgotten 4 s after it entered the blind zone, 0.34 m and a collision).
    Still finite: it bounds the dead-reckoning drift of what is remembered."""
    max_age_s: float = 10.0
    """Particles older than this expire [s]: the map is limited in time (Sec. V). The
    pan sweep (about +-51 deg around the camera axis) refreshes what lies ahead every
    period (2 pi / omega = 6.3 s at 1 rad/s); what the vehicle has passed (a desk
    beside it, an obstacle behind after a turn) is never seen again, and is kept for
    about one and a half periods. Measured in the office run: with 4 s the estimated
    distance exceeded the true one in 45 % of the flight (sides and behind forgotten),
    with 10 s in 22 %, the rest next to the take-off spot (never in view). The drift
    of a remembered point is that of the velocity estimate's integral (0.015 m/s RMS
    error in flight)."""
    max_range_m: float = 4.0
    """Particles farther than this from O_H expire and farther points do not enter [m]:
    the map is limited in space (Sec. V); the Xtion's useful range."""
    seed: int = 0
    """Seed of the noise generators (spread and n_v, n_psi)."""
    coverage_band_deg: float = 30.0
    """``azimuth_coverage_deg`` counts particles within this angle above or below the
    horizontal plane of H [deg]."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        for name in ("n_azimuth", "n_zenith", "particles_per_point", "capacity"):
            value = getattr(self, name)
            if not (isinstance(value, (int, np.integer)) and value >= 1):
                raise ValueError(f"obstacle_map.{name} must be an integer >= 1, got {value!r}")
        for name in ("update_period_s", "max_age_s", "blind_max_age_s", "max_range_m",
                     "coverage_band_deg"):
            value = getattr(self, name)
            if not (value > 0 and np.isfinite(value)):
                raise ValueError(f"obstacle_map.{name} must be positive and finite, got {value!r}")
        for name in ("spread_m", "n_psi_std_radps"):
            value = getattr(self, name)
            if not (value >= 0 and np.isfinite(value)):
                raise ValueError(f"obstacle_map.{name} must be finite and >= 0, got {value!r}")
        if not (isinstance(self.seed, (int, np.integer)) and self.seed >= 0):
            raise ValueError(f"obstacle_map.seed must be an integer >= 0, got {self.seed!r}")
        std = list(self.n_v_std_mps)
        if len(std) != 3 or not all(np.isfinite(s) and s >= 0 for s in std):
            raise ValueError(f"obstacle_map.n_v_std_mps must be 3 finite numbers >= 0, got {std!r}")


def distance(P: np.ndarray) -> np.ndarray:
    """|p| from O_H of points P (N, 3): sqrt((x^2 + y^2) + z^2), the summation order of
    ``np.linalg.norm(P, axis=1)`` (the same bits) without its per-row reduction."""
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    return np.sqrt(x * x + y * y + z * z)


def azimuth_column(P: np.ndarray, n_azimuth: int) -> np.ndarray:
    """Azimuth cell index i_azimuth of points P (N, 3) in H (Sec. V): atan2(y, x) in
    [-180, 180) deg cut into ``n_azimuth`` equal cells from -180 deg."""
    azimuth = np.arctan2(P[:, 1], P[:, 0])
    return np.floor((azimuth + np.pi) / (2 * np.pi) * n_azimuth).astype(int) % n_azimuth


def cell_of(P: np.ndarray, n_azimuth: int, n_zenith: int,
            r: np.ndarray | None = None) -> np.ndarray:
    """Cell index i_zenith n_azimuth + i_azimuth of points P (N, 3) in H (Sec. V).

    Azimuth as in :func:`azimuth_column`; zenith distance arccos(-z / |p|) in [0, 180]
    deg is cut into ``n_zenith`` equal cells from 0 (up). A point at O_H counts as
    horizontal. ``r``: the points' |p| (:func:`distance`) when already known.
    """
    P = np.asarray(P, dtype=float).reshape(-1, 3)
    r = distance(P) if r is None else r
    cos_zenith = np.divide(-P[:, 2], r, out=np.zeros_like(r), where=r > 0)
    zenith = np.arccos(np.clip(cos_zenith, -1.0, 1.0))
    i_zen = np.minimum(np.floor(zenith / np.pi * n_zenith).astype(int), n_zenith - 1)
    return i_zen * n_azimuth + azimuth_column(P, n_azimuth)


def _run_starts(keys: np.ndarray) -> np.ndarray:
    """Indices where a run of equal values begins in ``keys`` (sorted)."""
    new = np.empty(len(keys), dtype=bool)
    new[:1] = True
    np.not_equal(keys[1:], keys[:-1], out=new[1:])
    return np.flatnonzero(new)


def rank_in_cell(cells: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Rank of points in their cell (``cells``, from :func:`cell_of`) by distance ``r``
    from O_H: 0 for the nearest, 1 for the next, and so on; equal distances by index."""
    order = np.lexsort((r, cells))
    starts = _run_starts(cells[order])
    rank = np.empty(len(cells), dtype=int)
    rank[order] = np.arange(len(cells)) - np.repeat(starts, np.diff(starts, append=len(cells)))
    return rank


def nearest_in_cell(cells: np.ndarray, r: np.ndarray):
    """(occupied, index): the cells holding points (``cells``, from :func:`cell_of`) and the
    index of each one's nearest point to O_H (least ``r``, the first of equals): rank 0
    of :func:`rank_in_cell`, what the map keeps of a cell (Sec. V)."""
    if not len(cells):
        return np.empty(0, dtype=int), np.empty(0, dtype=int)
    # small unsigned keys: numpy's stable sort is then a radix sort; index order is kept
    order = np.argsort(cells.astype(np.min_scalar_type(cells.max())), kind="stable")
    sorted_cells, sorted_r = cells[order], r[order]
    starts = _run_starts(sorted_cells)
    r_min = np.minimum.reduceat(sorted_r, starts)
    hits = np.flatnonzero(sorted_r == np.repeat(r_min, np.diff(starts, append=len(cells))))
    first = hits[_run_starts(sorted_cells[hits])]
    return sorted_cells[first], order[first]


def eq14_motion(v_next, v_prev, psi_dot_next, psi_dot_prev, dT, n_v=0.0, n_psi=0.0,
                fraction=1.0, frame_consistent: bool = True):
    """(u, psi_{k,k+1}) of eq. 14 (with the trapezoid sums): the displacement of H in H_k
    and its yaw over the step. ``n_v`` (N, 3) or (3,), ``n_psi`` (N,) or scalar: noise
    samples; ``fraction`` (N,) or scalar in [0, 1]: share of the step each particle
    undergoes (1: the whole step); ``frame_consistent``: express v^{k+1} in H_k,
    R_z(psi_{k,k+1}) v^{k+1}, before the trapezoid (False: the paper's literal mix of
    H_{k+1} and H_k vectors)."""
    fraction = np.asarray(fraction, dtype=float)
    psi_kk1 = fraction * dT * (psi_dot_next + psi_dot_prev + n_psi) / 2.0
    v_next = np.asarray(v_next, dtype=float)
    if frame_consistent:
        v_next = rotate_z(v_next, psi_kk1)
    return fraction[..., None] * dT * (v_next + np.asarray(v_prev) + n_v) / 2.0, psi_kk1


def eq14_step(P: np.ndarray, v_next, v_prev, psi_dot_next, psi_dot_prev, dT,
              n_v=0.0, n_psi=0.0, fraction=1.0, frame_consistent: bool = True) -> np.ndarray:
    """Eq. 14: P (N, 3) in H_k -> coordinates in H_{k+1}, R_z(psi)^T (p - u) with
    (u, psi) of :func:`eq14_motion` (same arguments)."""
    u, psi_kk1 = eq14_motion(v_next, v_prev, psi_dot_next, psi_dot_prev, dT, n_v, n_psi,
                             fraction, frame_consistent)
    return rotate_z(np.asarray(P, dtype=float) - u, -psi_kk1)


def eq14_velocity_samples(memory: np.ndarray, v_in, psi_dot_in):
    """(^H v^{k+1}, ^H v^k, psi_dot^{k+1}, psi_dot^k) of eq. 14 from this step's inputs
    (a non-finite one replaced by the last finite sample) and the previous samples kept
    in ``memory`` (layout ``_V_PREV``, ``_PSI_DOT_PREV``, ``_HAS_PREV``; the current
    ones at the first step), which then takes the new ones."""
    v_next = np.asarray(v_in, dtype=float)
    psi_dot_next = float(psi_dot_in)
    if not np.all(np.isfinite(v_next)):
        v_next = memory[_V_PREV].copy()
    if not np.isfinite(psi_dot_next):
        psi_dot_next = float(memory[_PSI_DOT_PREV])
    if memory[_HAS_PREV] > 0.5:
        v_prev, psi_dot_prev = memory[_V_PREV].copy(), float(memory[_PSI_DOT_PREV])
    else:
        v_prev, psi_dot_prev = v_next, psi_dot_next
    memory[_V_PREV], memory[_PSI_DOT_PREV], memory[_HAS_PREV] = v_next, psi_dot_next, 1.0
    return v_next, v_prev, psi_dot_next, psi_dot_prev


def unpack_particles(particles: np.ndarray):
    """(P, age, valid) from a ``particles`` vector: P (N, 3) in H [m], age (N,) [s]
    (NaN where invalid), valid (N,) bool."""
    rows = np.asarray(particles, dtype=float).reshape(-1, len(PARTICLE_FIELDS))
    return rows[:, :3], rows[:, 3], rows[:, 4] > 0.5


class ObstacleMap(LeafSystem):
    """Particle map of the obstacles around the vehicle, in H (Sec. V, eq. 14).

    .. pydrake_system::

        name: ObstacleMap
        input_ports:
        - points
        - v_hat
        - psi_dot_hat
        - frame_attitude (optional)
        - frame_time (optional)
        output_ports:
        - particles
        - closest
        - azimuth_coverage_deg
        - n_particles
        - cell_nearest
        - obstacle_points

    Inputs: ``points`` (4 S: x, y, z [m, H], valid per sector; ``ObstacleSectors``),
    read every ``period_s`` from ``offset_s`` (wire it after the sectors' update so a
    frame is read once, fresh); ``v_hat``: ^H v_hat_Q [m/s]; ``psi_dot_hat``: yaw-rate
    estimate [rad/s], both read at every time update. A non-finite velocity or yaw rate
    is replaced by the last finite sample (zero before any). With a ``view``:
    ``frame_attitude`` (phi, theta [rad] of the frame, ``ObstacleSectors``), read with
    ``points``.

    With ``delayed_frames`` (the sectors' results arrive after a processing latency,
    ``systems/frame_pipeline.py``), the measurement is made at the first time update
    at which ``frame_time`` (the capture time of ``points``) is newer than the last
    frame measured, instead of every ``period_s``. The points, measured in H at the
    capture, are first carried to the current H over their age a = t - frame_time by
    eq. 14 with the current v_hat and psi_dot_hat (u = a v, psi = a psi_dot), and the
    frame's field of view is judged on the particles carried back to the capture's H.

    Outputs (all from the state; ages at the context time):

    * ``particles`` (5 N): per slot (x, y, z [m, H], age [s], valid); empty slots have
      valid = 0 and NaN x, y, z, age (:func:`unpack_particles`);
    * ``closest`` (4): the nearest valid particle (x, y, z [m, H]) and its distance
      |p| from O_H [m]; an empty map gives NaN, NaN, NaN, inf;
    * ``azimuth_coverage_deg`` (1): total azimuth angle of the cells' azimuth columns
      holding at least one valid particle within ``coverage_band_deg`` of the horizon
      [deg] (0 to 360): how far the pan-scanning and the map widen the camera's
      horizontal field of view (the floor remembered right below the vehicle lies in
      every azimuth and is left out);
    * ``n_particles`` (1): number of valid particles;
    * ``cell_nearest`` (5 M, M = n_azimuth n_zenith cells): per cell, the row of its
      nearest valid particle in the ``particles`` layout (x, y, z, age, valid; valid = 0
      and NaN for an empty cell): the map reduced to what matters for avoidance and
      display (324 rows instead of the 4096-slot pool). Both updates end by storing each
      cell's nearest slot in the state, from which this output, ``obstacle_points`` and
      ``closest`` are served;
    * ``obstacle_points`` (4 M): the same per-cell nearest particles as (x, y, z [m, H],
      valid) rows, the layout of ``ObstacleSectors``' ``points``, so that a consumer of
      sector points (the obstacle avoidance) can take the map instead.

    The time update is declared before the measurement, so when both fall on the same
    instant the step's motion is applied first and the fresh points are not moved by it.
    """

    def __init__(self, params: ObstacleMapParams, n_points: int, period_s: float, offset_s: float,
                 view: CameraView | None = None, delayed_frames: bool = False):
        super().__init__()
        params.validate()
        if not (period_s > 0 and offset_s >= 0):
            raise ValueError("ObstacleMap: need period_s > 0 and offset_s >= 0")
        if params.capacity < n_points * params.particles_per_point:
            raise ValueError(
                f"obstacle_map.capacity ({params.capacity}) must hold one frame: "
                f"{n_points} points x particles_per_point ({params.particles_per_point})")
        self.params, self.period_s, self.offset_s = params, period_s, offset_s
        self.n_points, self.view, self.delayed_frames = n_points, view, delayed_frames
        self._points = self.DeclareVectorInputPort("points", 4 * n_points)
        if view is not None:
            self._frame_attitude = self.DeclareVectorInputPort("frame_attitude", 2)
        self._v = self.DeclareVectorInputPort("v_hat", 3)
        self._psi_dot = self.DeclareVectorInputPort("psi_dot_hat", 1)
        empty = np.zeros((params.capacity, len(PARTICLE_FIELDS)))
        self._pool = self.DeclareDiscreteState(BasicVector(empty.ravel()))
        self._memory = self.DeclareDiscreteState(BasicVector([0.0] * 5 + [-np.inf]))
        self.n_cells = params.n_azimuth * params.n_zenith
        self._nearest = self.DeclareDiscreteState(BasicVector(np.full(self.n_cells, -1.0)))
        self.DeclarePeriodicDiscreteUpdateEvent(params.update_period_s, 0.0, self._time_update)
        if delayed_frames:
            self._frame_time = self.DeclareVectorInputPort("frame_time", 1)
            self.DeclarePeriodicDiscreteUpdateEvent(params.update_period_s, 0.0, self._delayed_measurement)
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(period_s, offset_s, self._measurement)
        tickets = {self.xd_ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort("particles", len(PARTICLE_FIELDS) * params.capacity,
                                     self._calc_particles, prerequisites_of_calc=tickets)
        self.DeclareVectorOutputPort("closest", 4, self._calc_closest,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("azimuth_coverage_deg", 1, self._calc_coverage,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("n_particles", 1, self._calc_count,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("cell_nearest", len(PARTICLE_FIELDS) * self.n_cells,
                                     self._calc_cell_nearest, prerequisites_of_calc=tickets)
        self.DeclareVectorOutputPort("obstacle_points", 4 * self.n_cells, self._calc_points,
                                     prerequisites_of_calc={self.xd_ticket()})

    # --- state access ----------------------------------------------------------------
    def _pool_rows(self, values) -> np.ndarray:
        """(N, 5) view of a pool vector: x, y, z, birth time, valid."""
        return values.reshape(self.params.capacity, len(PARTICLE_FIELDS))

    def _context_pool(self, context) -> np.ndarray:
        return self._pool_rows(context.get_discrete_state(int(self._pool)).value())

    def _context_nearest(self, context) -> np.ndarray:
        """(M,) slot of each cell's nearest valid particle, -1 for an empty cell."""
        return context.get_discrete_state(int(self._nearest)).value().astype(int)

    def _store_nearest(self, discrete_state, slots: np.ndarray, cells: np.ndarray, r: np.ndarray):
        """Keeps each cell's nearest valid particle in the state, from all the valid
        ``slots`` with their ``cells`` and distances ``r``: both updates end with it, so
        the per-cell outputs are served from the state."""
        occupied, index = nearest_in_cell(cells, r)
        nearest = discrete_state.get_mutable_value(int(self._nearest))
        nearest[:] = -1.0
        nearest[occupied] = slots[index]

    # --- measurement step --------------------------------------------------------------
    def _measurement(self, context, discrete_state):
        frame = int(round((context.get_time() - self.offset_s) / self.period_s))
        self._measure(context, discrete_state, self._points.Eval(context), frame)

    def _delayed_measurement(self, context, discrete_state):
        """The newest released frame, once, carried from its capture to now (class docstring)."""
        t_frame = float(self._frame_time.Eval(context)[0])
        memory = discrete_state.get_mutable_value(int(self._memory))
        if not t_frame > memory[_LAST_FRAME]:
            return
        memory[_LAST_FRAME] = t_frame
        age = max(context.get_time() - t_frame, 0.0)
        v, psi_dot = self._v.Eval(context), float(self._psi_dot.Eval(context)[0])
        if not (np.all(np.isfinite(v)) and np.isfinite(psi_dot)):
            v, psi_dot = memory[_V_PREV], float(memory[_PSI_DOT_PREV])
        u, psi = age * np.asarray(v, dtype=float), age * psi_dot
        points = self._points.Eval(context).reshape(self.n_points, 4).copy()
        points[:, :3] = rotate_z(points[:, :3] - u, -psi)
        self._measure(context, discrete_state, points.ravel(), int(round(t_frame / self.period_s)),
                      lambda P: rotate_z(P, psi) + u)

    def _measure(self, context, discrete_state, points: np.ndarray, frame: int, to_frame_H=None):
        """The measurement step with ``points`` (the ``points`` layout, in the current H) of
        frame number ``frame``; ``to_frame_H`` maps current-H positions into the H the
        frame's attitude refers to (None: the same)."""
        P_meas, valid = unpack_points(points)
        P_meas = P_meas[valid]
        P_meas = P_meas[distance(P_meas) <= self.params.max_range_m]
        if not len(P_meas):
            return
        p = self.params
        rng = np.random.default_rng([p.seed, 1, frame])
        new = np.repeat(P_meas, p.particles_per_point, axis=0)
        if p.spread_m > 0:
            new = new + p.spread_m * rng.standard_normal(new.shape)
        new_r = distance(new)
        new_cells = cell_of(new, p.n_azimuth, p.n_zenith, new_r)
        pool = self._pool_rows(discrete_state.get_mutable_value(int(self._pool)))
        cells, r = self._slot_cells(pool)
        overwritten = self._overwritten(cells, r, new_cells, new_r)
        if self.view is not None:
            phi, theta = self._frame_attitude.Eval(context)
            seen = pool[overwritten, _X] if to_frame_H is None else to_frame_H(pool[overwritten, _X])
            overwritten = overwritten[self.view.contains(seen, phi, theta)]
        pool[overwritten, _VALID] = 0.0
        slots = self._free_slots(pool, len(new), cells, r)
        pool[slots, _X] = new
        pool[slots, _BIRTH] = context.get_time()
        pool[slots, _VALID] = 1.0
        cells[slots], r[slots] = new_cells, new_r
        used = np.flatnonzero(pool[:, _VALID] > 0.5)
        self._store_nearest(discrete_state, used, cells[used], r[used])

    def _slot_cells(self, pool: np.ndarray):
        """(cells, r): the cell and distance |p| of every slot's particle; cell -1 for an
        empty slot."""
        r = distance(pool[:, _X])
        cells = cell_of(pool[:, _X], self.params.n_azimuth, self.params.n_zenith, r)
        return np.where(pool[:, _VALID] > 0.5, cells, -1), r

    def _overwritten(self, cells: np.ndarray, r: np.ndarray, new_cells: np.ndarray,
                     new_r: np.ndarray) -> np.ndarray:
        """Slots a measurement replaces, given each slot's cell and distance (``cells``,
        ``r``, :meth:`_slot_cells`) and those of the new particles: the particles of the
        cells the new particles fall in (a spread copy landing in a neighbouring cell
        measures it too, else copies would pile up there frame after frame), except those
        the camera cannot see any more — nearer than ``min_observable_range_m`` and nearer
        than every new particle of their cell (the depth sensor's blind zone)."""
        measured, index = nearest_in_cell(new_cells, new_r)
        nearest_new = np.full(self.n_cells, np.inf)  # per cell; inf: not measured
        nearest_new[measured] = new_r[index]
        candidates = np.flatnonzero((cells >= 0) & (nearest_new[cells] < np.inf))
        d = r[candidates]
        blind = (d < self.params.min_observable_range_m) & (d < nearest_new[cells[candidates]])
        return candidates[~blind]

    def _free_slots(self, pool: np.ndarray, count: int, cells: np.ndarray,
                    r: np.ndarray) -> np.ndarray:
        """``count`` slot indices: empty ones first; then, oldest first, the particles
        beyond the ``particles_per_point`` nearest of their cell (what the map keeps of a
        cell, e.g. for ``cell_nearest``, is its nearest surface); then the oldest.
        ``cells``, ``r``: each slot's cell and distance (:meth:`_slot_cells`)."""
        valid = pool[:, _VALID] > 0.5
        free = np.flatnonzero(~valid)
        if len(free) >= count:
            return free[:count]
        used = np.flatnonzero(valid)
        redundant = rank_in_cell(cells[used], r[used]) >= self.params.particles_per_point
        victims = used[np.lexsort((pool[used, _BIRTH], ~redundant))][:count - len(free)]
        return np.concatenate([free, victims])

    # --- time update (eq. 14) ----------------------------------------------------------
    def _time_update(self, context, discrete_state):
        """Eq. 14 for every valid particle, then expiry (age, range). Computed over the
        slots up to the last valid one (the noise is drawn for them anyway; the valid
        ones fill nearly all of them), the empty slots' results being discarded."""
        p = self.params
        t, dT = context.get_time(), p.update_period_s
        v_next, v_prev, psi_dot_next, psi_dot_prev = self._velocity_samples(context, discrete_state)
        pool = self._pool_rows(discrete_state.get_mutable_value(int(self._pool)))
        live = np.flatnonzero(pool[:, _VALID] > 0.5)
        if not len(live):
            return  # nothing to move, and the stored per-cell nearest is empty already
        rows = pool[:live[-1] + 1]
        valid = rows[:, _VALID] > 0.5
        n_v, n_psi = self._noise(int(round(t / dT)), len(rows))
        fraction = np.clip((t - rows[:, _BIRTH]) / dT, 0.0, 1.0)
        P = eq14_step(rows[:, _X], v_next, v_prev, psi_dot_next, psi_dot_prev, dT,
                      n_v, n_psi, fraction, p.frame_consistent_u)
        np.copyto(rows[:, _X], P, where=valid[:, None])
        r = distance(P)
        max_age = np.where(r < p.min_observable_range_m, p.blind_max_age_s, p.max_age_s)
        expired = valid & ((t - rows[:, _BIRTH] > max_age) | (r > p.max_range_m))
        rows[expired, _VALID] = 0.0
        kept = np.flatnonzero(valid & ~expired)
        cells = cell_of(P, p.n_azimuth, p.n_zenith, r)
        self._store_nearest(discrete_state, kept, cells[kept], r[kept])

    def _velocity_samples(self, context, discrete_state):
        """Eq. 14's velocity samples (:func:`eq14_velocity_samples`)."""
        return eq14_velocity_samples(discrete_state.get_mutable_value(int(self._memory)),
                                     self._v.Eval(context), self._psi_dot.Eval(context)[0])

    def _noise(self, step: int, slots: int):
        """n_v (slots, 3), n_psi (slots,) of time-update step ``step`` for the first
        ``slots`` slots, one sample per slot (eq. 14). Slot i always gets draws 4i..4i+3
        of the step's stream, however many slots are drawn."""
        p = self.params
        std = np.array([*p.n_v_std_mps, p.n_psi_std_radps], dtype=float)
        if not std.any():
            return np.zeros((slots, 3)), np.zeros(slots)
        noise = np.random.default_rng([p.seed, 0, step]).standard_normal((slots, 4)) * std
        return noise[:, :3], noise[:, 3]

    # --- outputs -----------------------------------------------------------------------
    def _calc_particles(self, context, output):
        pool = self._context_pool(context)
        rows = np.full((self.params.capacity, len(PARTICLE_FIELDS)), np.nan)
        valid = pool[:, _VALID] > 0.5
        rows[valid, :3] = pool[valid, _X]
        rows[valid, 3] = context.get_time() - pool[valid, _BIRTH]
        rows[:, 4] = valid
        output.SetFromVector(rows.ravel())

    def _calc_closest(self, context, output):
        """The nearest valid particle is the nearest of the cells' nearest; taken in slot
        order, so that of equally near ones the first slot wins, as over the whole pool."""
        slots = np.sort(self._context_nearest(context))
        P = self._context_pool(context)[slots[slots >= 0], _X]
        if not len(P):
            output.SetFromVector([np.nan, np.nan, np.nan, np.inf])
            return
        d = distance(P)
        i = int(np.argmin(d))
        output.SetFromVector(np.append(P[i], d[i]))

    def _calc_coverage(self, context, output):
        pool = self._context_pool(context)
        P = np.take(pool, np.flatnonzero(pool[:, _VALID] > 0.5), axis=0)[:, _X]
        elevation = np.degrees(np.arctan2(-P[:, 2], np.hypot(P[:, 0], P[:, 1])))
        n_azimuth = self.params.n_azimuth
        columns = azimuth_column(P[np.abs(elevation) <= self.params.coverage_band_deg], n_azimuth)
        covered = np.count_nonzero(np.bincount(columns, minlength=n_azimuth))
        output.SetFromVector([covered * 360.0 / n_azimuth])

    def _nearest_per_cell(self, context) -> np.ndarray:
        """(M, 5) pool rows (x, y, z, birth, valid) of each cell's nearest valid
        particle (kept in the state by the updates); empty cells: NaN and valid = 0."""
        slots = self._context_nearest(context)
        rows = np.full((self.n_cells, len(PARTICLE_FIELDS)), np.nan)
        rows[:, _VALID] = 0.0
        occupied = slots >= 0
        rows[occupied] = self._context_pool(context)[slots[occupied]]
        return rows

    def _calc_cell_nearest(self, context, output):
        rows = self._nearest_per_cell(context)
        rows[:, _BIRTH] = context.get_time() - rows[:, _BIRTH]
        output.SetFromVector(rows.ravel())

    def _calc_points(self, context, output):
        rows = self._nearest_per_cell(context)
        output.SetFromVector(np.column_stack([rows[:, _X], rows[:, _VALID]]).ravel())

    def _calc_count(self, context, output):
        output.SetFromVector([np.count_nonzero(self._context_pool(context)[:, _VALID] > 0.5)])
