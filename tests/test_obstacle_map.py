"""Local obstacle map (paper Sec. V): cells, overwriting measurements, eq. 14, expiry, noise."""

import numpy as np
import pytest

from pydrake.systems.analysis import Simulator

from systems import frames as F
from systems.obstacle_map import (ObstacleMap, ObstacleMapParams, azimuth_column, cell_of,
                                  distance, eq14_step, nearest_in_cell, rank_in_cell,
                                  unpack_particles)

N_POINTS = 48
CAMERA_PERIOD = 1.0 / 30.0
CAMERA_OFFSET = 0.004
DT = 0.01


def quiet(**overrides):
    """No noise, no spread: the time update is exact eq. 14."""
    fields = dict(n_v_std_mps=[0.0, 0.0, 0.0], n_psi_std_radps=0.0, spread_m=0.0)
    fields.update(overrides)
    return ObstacleMapParams(**fields)


def points_vector(*points):
    """A ``points`` input: the given H points first (valid), the other sectors empty."""
    rows = np.full((N_POINTS, 4), np.nan)
    rows[:, 3] = 0.0
    for s, p in enumerate(points):
        rows[s] = [*p, 1.0]
    return rows.ravel()


class MapRig:
    """An ObstacleMap in a Simulator with inputs set by the test."""

    def __init__(self, params, offset=CAMERA_OFFSET, view=None):
        self.map = ObstacleMap(params, N_POINTS, CAMERA_PERIOD, offset, view)
        self.simulator = Simulator(self.map)
        self.context = self.simulator.get_mutable_context()
        self.set(points=points_vector(), v=[0.0, 0.0, 0.0], psi_dot=0.0)
        if view is not None:
            self.map.GetInputPort("frame_attitude").FixValue(self.context, [0.0, 0.0])

    def set(self, points=None, v=None, psi_dot=None):
        if points is not None:
            self.map.GetInputPort("points").FixValue(self.context, points)
        if v is not None:
            self.map.GetInputPort("v_hat").FixValue(self.context, np.asarray(v, float))
        if psi_dot is not None:
            self.map.GetInputPort("psi_dot_hat").FixValue(self.context, [psi_dot])

    def advance(self, t):
        self.simulator.AdvanceTo(t)

    def measure_once(self, *points):
        """Feeds ``points`` to the next camera frame only (empty frames afterwards)."""
        t = self.context.get_time()
        frame = np.ceil((t - CAMERA_OFFSET) / CAMERA_PERIOD + 1e-9)
        t_frame = CAMERA_OFFSET + frame * CAMERA_PERIOD
        self.set(points=points_vector(*points))
        self.advance(t_frame + 1e-6)
        self.set(points=points_vector())
        return t_frame

    def particles(self):
        P, age, valid = unpack_particles(self.map.GetOutputPort("particles").Eval(self.context))
        return P[valid], age[valid]

    def output(self, name):
        return self.map.GetOutputPort(name).Eval(self.context)


# --- parameters -------------------------------------------------------------------------

@pytest.mark.parametrize("field, value", [
    ("n_azimuth", 0), ("n_zenith", 1.5), ("particles_per_point", 0), ("capacity", 0),
    ("update_period_s", 0.0), ("max_age_s", -1.0), ("blind_max_age_s", 0.0),
    ("max_range_m", np.inf),
    ("spread_m", -0.1), ("n_psi_std_radps", np.nan), ("n_v_std_mps", [0.1, 0.1]), ("seed", -1)])
def test_invalid_params_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ObstacleMapParams(**{field: value}).validate()


def test_capacity_must_hold_one_frame():
    with pytest.raises(ValueError, match="capacity"):
        ObstacleMap(ObstacleMapParams(capacity=479), N_POINTS, CAMERA_PERIOD, CAMERA_OFFSET)


def test_rotate_z_helper_matches_R_z():
    """frames.rotate_z: R_z(angle) p for stacked points, one angle each or shared."""
    rng = np.random.default_rng(0)
    P, angles = rng.normal(size=(7, 3)), rng.uniform(-np.pi, np.pi, 7)
    expected = np.array([F.R_z(a) @ p for a, p in zip(angles, P)])
    np.testing.assert_allclose(F.rotate_z(P, angles), expected, atol=1e-15)
    np.testing.assert_allclose(F.rotate_z(P, 0.3), (F.R_z(0.3) @ P.T).T, atol=1e-15)
    np.testing.assert_allclose(F.rotate_z(P[0], 0.3), F.R_z(0.3) @ P[0], atol=1e-15)


# --- cells ------------------------------------------------------------------------------

def test_cells_over_azimuth_and_zenith_distance():
    """36 x 9 cells: azimuth from -180 deg in 10 deg steps (positive to the right, as yaw),
    zenith distance from straight up (-z_H, NED) in 20 deg steps."""
    ahead, right = [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]
    up, down = [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]
    cells = cell_of(np.array([ahead, right, up, down, [1.0, -0.01, 0.0]]), 36, 9)
    assert cells.tolist() == [4 * 36 + 18, 4 * 36 + 27, 0 * 36 + 18, 8 * 36 + 18, 4 * 36 + 17]


def test_azimuth_column_is_the_azimuth_part_of_the_cell():
    P = np.random.default_rng(0).normal(size=(500, 3))
    np.testing.assert_array_equal(azimuth_column(P, 36), cell_of(P, 36, 9) % 36)
    assert azimuth_column(np.array([[-2.0, -1e-9, 0.0], [-2.0, 0.0, 0.0]]), 36).tolist() == [0, 0]


def test_distance_has_the_bits_of_numpy_norm():
    """The map's |p| must not change a single bit of what np.linalg.norm gives (cells,
    expiry and the nearest particles depend on it), also on strided rows of the pool."""
    rng = np.random.default_rng(1)
    for n in (1, 2, 7, 4096):
        rows = rng.normal(size=(n, 5)) * rng.uniform(1e-3, 5.0, size=(n, 1))
        np.testing.assert_array_equal(distance(rows[:, :3]), np.linalg.norm(rows[:, :3], axis=1))


def test_nearest_in_cell_is_rank_zero_with_ties_to_the_first():
    """Per occupied cell the index of its least r, of equal ones the first: rank 0 of
    rank_in_cell, which ranks by r and then index."""
    rng = np.random.default_rng(2)
    cells = rng.integers(0, 40, size=600)
    r = rng.integers(1, 6, size=600) * 0.5  # many equal distances within a cell
    occupied, index = nearest_in_cell(cells, r)
    expected = {c: np.flatnonzero(cells == c)[np.argmin(r[cells == c])] for c in np.unique(cells)}
    assert dict(zip(occupied.tolist(), index.tolist())) == expected
    rank = rank_in_cell(cells, r)
    assert sorted(index.tolist()) == np.flatnonzero(rank == 0).tolist()
    for c in np.unique(cells):
        members = np.flatnonzero(cells == c)
        order = members[np.lexsort((members, r[members]))]
        np.testing.assert_array_equal(rank[order], np.arange(len(members)))
    empty = nearest_in_cell(np.empty(0, dtype=int), np.empty(0))
    assert [len(a) for a in empty] == [0, 0]


# --- eq. 14 by hand -----------------------------------------------------------------------

def test_eq14_translation_is_the_trapezoid_of_the_velocities():
    """u = dT (v^{k+1} + v^k) / 2 = 0.01 (0.6 + 0.4, 0.2 + 0, 0) / 2 = (5, 1, 0) mm;
    p^{k+1} = p^k - u with no yaw. (The printed v^{k+1} - v^k would give (1, 1, 0) mm.)"""
    p = np.array([[2.0, 1.0, 0.5]])
    out = eq14_step(p, [0.6, 0.2, 0.0], [0.4, 0.0, 0.0], 0.0, 0.0, 0.01)
    np.testing.assert_allclose(out, [[1.995, 0.999, 0.5]], atol=1e-15)


def test_eq14_rotation_is_R_z_transposed_of_the_trapezoid_yaw():
    """psi = dT (1.5 + 0.5) / 2 = 0.01 rad, yawing right (NED): a point straight ahead
    moves to the left, R_z(0.01)^T (2, 0, 0) = (2 cos 0.01, -2 sin 0.01, 0)."""
    out = eq14_step(np.array([[2.0, 0.0, -0.3]]), [0.0] * 3, [0.0] * 3, 1.5, 0.5, 0.01)
    np.testing.assert_allclose(out, [[2 * np.cos(0.01), -2 * np.sin(0.01), -0.3]], atol=1e-15)


@pytest.mark.parametrize("frame_consistent", [False, True])
def test_eq14_translation_then_rotation_and_noise_enter_as_printed(frame_consistent):
    """p^{k+1} = R_z(psi)^T (p - u), psi = dT (r' + r + n_psi) / 2 and
    u = dT (v' + v + n_v) / 2 as printed (with the sum), or, frame-consistent (default),
    with v' (an H_{k+1} vector) first rotated into H_k: R_z(psi) v'."""
    p, v1, v0, n_v = np.array([1.0, 2.0, 0.0]), np.array([1.0, 0.0, 0.2]), np.array([0.8, 0.0, 0.0]), \
        np.array([0.1, -0.2, 0.0])
    dT, r1, r0, n_psi = 0.02, 2.0, 1.0, 0.5
    psi = dT * (r1 + r0 + n_psi) / 2
    c, s = np.cos(psi), np.sin(psi)
    R_z_psi = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    u = dT * ((R_z_psi @ v1 if frame_consistent else v1) + v0 + n_v) / 2
    expected = R_z_psi.T @ (p - u)
    out = eq14_step(p[None], v1, v0, r1, r0, dT, n_v, np.array([n_psi]),
                    frame_consistent=frame_consistent)
    np.testing.assert_allclose(out, [expected], atol=1e-15)


def test_map_time_update_is_exact_eq14_with_zero_noise():
    """In the system: a point measured at t_m, then 50 updates at 100 Hz with the
    velocity and yaw rate changing every step. The particle follows the hand-iterated
    eq. 14 exactly (the first update moves it by the share of the step since t_m)."""
    rig = MapRig(quiet())
    t_m = rig.measure_once([2.5, 0.5, -0.2])
    assert t_m == pytest.approx(CAMERA_OFFSET)
    expected = np.array([2.5, 0.5, -0.2])
    v_prev, r_prev = np.zeros(3), 0.0  # the inputs during the update at t = 0
    for k in range(1, 51):
        v, r = np.array([0.3 + 0.01 * k, -0.2, 0.05]), 0.8 * np.sin(0.1 * k)
        rig.set(v=v, psi_dot=r)
        rig.advance(k * DT + 1e-6)
        f = (k * DT - t_m) / DT if k == 1 else 1.0
        psi = f * DT * (r + r_prev) / 2
        u = f * DT * (F.R_z(psi) @ v + v_prev) / 2
        expected = F.R_z(psi).T @ (expected - u)
        v_prev, r_prev = v, r
    P, _ = rig.particles()
    assert len(P) == 10
    np.testing.assert_allclose(P, np.tile(expected, (10, 1)), atol=1e-12)


def test_constant_velocity_closes_the_distance():
    """Flying at 1 m/s toward a point 3 m ahead for 1 s leaves it 2 m ahead: the sum in
    u. (With the printed difference v^{k+1} - v^k = 0 it would stay at 3 m.)"""
    rig = MapRig(quiet(), offset=0.0)
    rig.set(points=points_vector([3.0, 0.0, 0.0]), v=[1.0, 0.0, 0.0])
    rig.advance(1e-6)
    rig.set(points=points_vector())
    rig.advance(1.0 + 1e-6)
    np.testing.assert_allclose(rig.particles()[0], [[2.0, 0.0, 0.0]] * 10, atol=1e-12)


@pytest.mark.parametrize("frame_consistent, bound", [(True, 1e-9), (False, 1e-2)])
def test_map_tracks_a_world_fixed_point_while_flying_and_yawing(frame_consistent, bound):
    """Vehicle flying at 1.04 m/s (world) while yawing at 1 rad/s for 1.5 s, fed its true
    ^H v: the particle stays on the true H coordinates of the world-fixed point (to float
    precision: in H_k the velocity is constant, so the trapezoid is exact). The paper's literal u (v^{k+1} in H_{k+1} mixed with v^k in H_k) drifts by
    ~dT psi_dot |v| / 2 = 5 mm/s here: 7.6 mm after 1.5 s."""
    rig = MapRig(quiet(frame_consistent_u=frame_consistent), offset=0.0)
    psi_dot, v_W = 1.0, np.array([1.0, 0.3, 0.0])
    p_W = np.array([3.0, -1.0, 0.4])  # obstacle in W (NWU), vehicle starts at O_W, psi = 0

    def truth(t):
        return F.v_H_from_v_W(p_W - v_W * t, psi_dot * t)

    rig.set(points=points_vector(truth(0.0)), v=F.v_H_from_v_W(v_W, 0.0), psi_dot=psi_dot)
    rig.advance(1e-6)
    rig.set(points=points_vector())
    for k in range(1, 151):
        rig.set(v=F.v_H_from_v_W(v_W, psi_dot * k * DT))
        rig.advance(k * DT + 1e-6)
    P, _ = rig.particles()
    error = np.abs(P - truth(1.5)).max()
    assert error < bound
    if not frame_consistent:
        assert error > 5e-3


def test_time_update_before_measurement_at_the_same_instant():
    """Camera frames at offset 0 coincide with time updates every 0.1 s: the fresh
    particles are not moved by the step that ends at their measurement time."""
    rig = MapRig(quiet(), offset=0.0)
    rig.set(v=[1.0, 0.0, 0.0], psi_dot=2.0)
    rig.advance(0.09)  # after the frame at 0.0667 s
    rig.set(points=points_vector([2.0, 0.0, 0.0]))
    rig.advance(0.1 + 1e-6)  # frame 3 at t = 0.1 = update 10
    np.testing.assert_allclose(rig.particles()[0], [[2.0, 0.0, 0.0]] * 10, atol=1e-12)


# --- measurement: cells are overwritten, others kept ---------------------------------------

def test_measurement_overwrites_its_cell_and_keeps_the_others():
    rig = MapRig(quiet())
    rig.measure_once([2.0, 0.0, 0.0], [0.0, -1.5, 0.0])
    assert rig.output("n_particles")[0] == 20
    rig.measure_once([1.2, 0.05, 0.0])  # same cell as (2, 0, 0)
    P, _ = rig.particles()
    assert len(P) == 20
    assert not np.any(np.all(np.isclose(P, [2.0, 0.0, 0.0]), axis=1))
    assert np.sum(np.all(np.isclose(P, [1.2, 0.05, 0.0]), axis=1)) == 10
    assert np.sum(np.all(np.isclose(P, [0.0, -1.5, 0.0]), axis=1)) == 10
    np.testing.assert_allclose(rig.output("closest"), [1.2, 0.05, 0.0, np.hypot(1.2, 0.05)])


def test_particles_in_the_cameras_blind_zone_are_not_replaced_by_farther_points():
    """A close obstacle below the sensor's minimum range stays in the map while the
    camera only sees farther surfaces in its cell; a nearer measurement replaces it."""
    rig = MapRig(quiet(min_observable_range_m=0.7))
    rig.measure_once([0.5, 0.0, 0.0])
    rig.measure_once([1.5, 0.02, 0.0])  # same cell, farther: the close particles stay
    P, _ = rig.particles()
    assert np.sum(np.all(np.isclose(P, [0.5, 0.0, 0.0]), axis=1)) == 10
    np.testing.assert_allclose(rig.output("closest")[3], 0.5)
    rig.measure_once([0.4, 0.01, 0.0])  # nearer: replaces them
    P, _ = rig.particles()
    assert not np.any(np.all(np.isclose(P, [0.5, 0.0, 0.0]), axis=1))
    np.testing.assert_allclose(rig.output("closest")[3], np.hypot(0.4, 0.01))


def test_particles_in_the_blind_zone_live_until_blind_max_age():
    """The camera cannot see a close obstacle again: its particles expire after
    ``blind_max_age_s``, farther ones after ``max_age_s``."""
    rig = MapRig(quiet(min_observable_range_m=0.7, max_age_s=1.0, blind_max_age_s=3.0))
    t_m = rig.measure_once([0.5, 0.0, 0.0], [0.0, 2.0, 0.0])

    def count(x):
        P, _ = rig.particles()
        return int(np.sum(np.isclose(np.linalg.norm(P, axis=1), x)))

    rig.advance(t_m + 1.5)
    assert count(0.5) == 10 and count(2.0) == 0
    rig.advance(t_m + 2.9)
    assert count(0.5) == 10
    rig.advance(t_m + 3.1)
    assert count(0.5) == 0


def test_cell_nearest_keeps_the_nearest_particle_of_each_cell():
    """``cell_nearest``: one row per cell, the cell's nearest particle (with its age);
    ``obstacle_points``: the same rows in ObstacleSectors' (x, y, z, valid) layout."""
    from systems.obstacle_sectors import unpack_points

    rig = MapRig(quiet(spread_m=0.02))
    rig.measure_once([2.0, 0.0, 0.0], [0.0, -1.5, 0.0])  # on cell edges: copies straddle
    P_all, _ = rig.particles()
    P, age, valid = unpack_particles(rig.output("cell_nearest"))
    assert len(P) == 36 * 9 and 2 < valid.sum() <= 8
    cells_all = cell_of(P_all, 36, 9)
    for cell in np.flatnonzero(valid):
        members = P_all[cells_all == cell]
        np.testing.assert_array_equal(P[cell], members[np.argmin(np.linalg.norm(members, axis=1))])
    assert set(np.flatnonzero(valid)) == set(cells_all)
    assert np.all(age[valid] >= 0) and np.isnan(P[~valid]).all()
    P4, valid4 = unpack_points(rig.output("obstacle_points"))
    np.testing.assert_array_equal(valid4, valid)
    np.testing.assert_array_equal(P4[valid4], P[valid])


def test_per_cell_outputs_follow_the_particles_through_both_updates():
    """``cell_nearest`` and ``closest`` are kept in the state by the time update and the
    measurement: through motion with noise (eq. 14), expiry and a full pool they equal
    each cell's nearest, and the overall nearest, found in ``particles``."""
    rig = MapRig(ObstacleMapParams(capacity=480, max_age_s=0.3, blind_max_age_s=0.3, seed=4))
    rig.set(v=[0.4, 0.1, 0.0], psi_dot=0.5)

    def check():
        P, _ = rig.particles()
        d = np.linalg.norm(P, axis=1)
        cells = cell_of(P, 36, 9)
        expected = np.full((36 * 9, 3), np.nan)
        for cell in np.unique(cells):
            members = np.flatnonzero(cells == cell)
            expected[cell] = P[members[np.argmin(d[members])]]
        np.testing.assert_array_equal(unpack_particles(rig.output("cell_nearest"))[0], expected)
        i = np.argmin(d)
        np.testing.assert_array_equal(rig.output("closest"), [*P[i], d[i]])

    rng = np.random.default_rng(5)
    for _ in range(8):  # full frames in random directions: the pool is full from the second
        directions = rng.normal(size=(N_POINTS, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        rig.measure_once(*(directions * rng.uniform(0.5, 3.5, (N_POINTS, 1))))
        check()
        rig.advance(rig.context.get_time() + 0.05)
        check()
    rig.advance(rig.context.get_time() + 0.5)  # all expired
    assert rig.output("n_particles")[0] == 0
    assert not unpack_particles(rig.output("cell_nearest"))[2].any()
    assert rig.output("closest")[3] == np.inf


def test_points_of_one_frame_in_the_same_cell_all_stay():
    rig = MapRig(quiet())
    rig.measure_once([2.0, 0.0, 0.0], [2.0, 0.05, 0.1])
    assert rig.output("n_particles")[0] == 20


def test_spread_copies_around_the_point():
    rig = MapRig(quiet(spread_m=0.01, particles_per_point=200, capacity=48 * 200))
    rig.measure_once([2.0, 1.0, 0.0])
    P, _ = rig.particles()
    assert len(P) == 200
    np.testing.assert_allclose(P.mean(axis=0), [2.0, 1.0, 0.0], atol=0.003)
    np.testing.assert_allclose(P.std(axis=0), 0.01, rtol=0.2)


def test_points_beyond_max_range_do_not_enter():
    rig = MapRig(quiet(max_range_m=3.0))
    rig.measure_once([3.5, 0.0, 0.0])
    assert rig.output("n_particles")[0] == 0
    np.testing.assert_array_equal(rig.output("closest")[3], np.inf)
    assert np.isnan(rig.output("closest")[:3]).all()


def test_full_pool_replaces_the_oldest_particles():
    rig = MapRig(quiet(capacity=480))
    rig.measure_once(*[[2.0, 0.0, 0.0]] * 47, [0.0, 2.0, 0.0])  # fills the pool
    rig.measure_once([-2.0, 0.0, 0.0])  # a new cell: needs 10 slots
    P, age = rig.particles()
    assert len(P) == 480
    assert np.sum(np.all(np.isclose(P, [-2.0, 0.0, 0.0]), axis=1)) == 10


# --- pan sweep and expiry -------------------------------------------------------------------

def test_particles_survive_a_pan_sweep_and_then_expire():
    """A wall point measured once at 45 deg azimuth; then the vehicle yaws +40 deg and
    back to -40 deg with no new measurement in that cell (only the floor straight below,
    which yawing does not move, is measured every frame). The wall particles are rotated
    by the yaw, R_z(psi)^T p (azimuth 45 -> ~5 -> ~85 deg), are still there, and expire
    only once older than max_age_s."""
    rig = MapRig(quiet(max_age_s=3.0))
    wall = 2.0 * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])
    floor = [0.0, 0.0, 1.0]
    t_m = rig.measure_once(wall)
    rig.set(points=points_vector(floor))
    state = dict(k=0, yaw=0.0, rate=0.0)  # last update index, hand-summed yaw, its rate

    def sweep(t_end, rate):
        """Updates up to t_end at yaw rate ``rate``; sums the trapezoids of eq. 14 by hand."""
        rig.set(psi_dot=rate)
        for k in range(state["k"] + 1, int(round(t_end / DT)) + 1):
            rig.advance(k * DT + 1e-6)
            f = min((k * DT - t_m) / DT, 1.0)
            state["yaw"] += f * DT * (rate + state["rate"]) / 2
            state["k"], state["rate"] = k, rate

    def wall_particles():
        P, age = rig.particles()
        on_wall = np.abs(np.linalg.norm(P, axis=1) - 2.0) < 1e-6
        return P[on_wall], age[on_wall]

    def azimuth_deg(P):
        return np.degrees(np.arctan2(P[:, 1], P[:, 0]))

    sweep(1.0, np.radians(40.0))
    P, _ = wall_particles()
    assert len(P) == 10
    np.testing.assert_allclose(P, [F.R_z(state["yaw"]).T @ wall] * 10, atol=1e-9)
    np.testing.assert_allclose(azimuth_deg(P), 5.0, atol=0.5)

    sweep(3.0, -np.radians(40.0))
    P, age = wall_particles()
    assert len(P) == 10 and age.max() < 3.0
    np.testing.assert_allclose(P, [F.R_z(state["yaw"]).T @ wall] * 10, atol=1e-9)
    np.testing.assert_allclose(azimuth_deg(P), 85.0, atol=0.5)
    # the wall's azimuth column (80-90 deg); the floor straight below is no horizon
    assert rig.output("azimuth_coverage_deg")[0] == pytest.approx(10.0)

    sweep(t_m + 3.0, 0.0)  # the last update not later than max_age_s after the measurement
    assert len(wall_particles()[0]) == 10
    sweep(t_m + 3.0 + DT, 0.0)
    assert len(wall_particles()[0]) == 0
    assert rig.output("n_particles")[0] == 10  # the floor, measured every frame, remains
    assert rig.output("azimuth_coverage_deg")[0] == pytest.approx(0.0)


def test_particles_expire_beyond_max_range():
    rig = MapRig(quiet(max_range_m=3.0))
    rig.measure_once([2.9, 0.0, 0.0])
    rig.set(v=[-1.0, 0.0, 0.0])  # flying away
    rig.advance(0.1)
    assert rig.output("n_particles")[0] == 10
    rig.advance(0.2)
    assert rig.output("n_particles")[0] == 0


def test_non_finite_velocity_holds_the_last_sample():
    rig = MapRig(quiet(), offset=0.0)
    rig.set(points=points_vector([3.0, 0.0, 0.0]), v=[1.0, 0.0, 0.0])
    rig.advance(1e-6)
    rig.set(points=points_vector())
    rig.advance(0.5 + 1e-6)
    rig.set(v=[np.nan, 0.0, 0.0], psi_dot=np.inf)
    rig.advance(1.0 + 1e-6)
    P, _ = rig.particles()
    assert np.isfinite(P).all()
    np.testing.assert_allclose(P, [[2.0, 0.0, 0.0]] * 10, atol=1e-12)


# --- noise ------------------------------------------------------------------------------------

def _noisy_run(seed, steps=None):
    rig = MapRig(ObstacleMapParams(seed=seed, n_v_std_mps=[0.2, 0.2, 0.1], n_psi_std_radps=0.1))
    rig.set(v=[0.5, 0.0, 0.0], psi_dot=0.3)
    rig.measure_once([2.0, 0.5, 0.0], [0.5, -2.0, 0.2])
    for t in ([1.0] if steps is None else steps):
        rig.advance(t)
    return rig


def test_noise_is_reproducible_with_the_seed_and_independent_of_the_stepping():
    P_a = _noisy_run(7).particles()[0]
    P_b = _noisy_run(7, steps=np.linspace(0.1, 1.0, 13)).particles()[0]
    P_c = _noisy_run(8).particles()[0]
    np.testing.assert_array_equal(P_a, P_b)
    assert len(P_a) == len(P_c) == 20
    assert np.abs(P_a - P_c).max() > 1e-3


def test_noise_spreads_the_particles_about_the_noise_free_motion():
    """With n_v and n_psi the particles of one point diffuse around where the noise-free
    map puts them: the mean stays close, the spread grows beyond the initial copies'."""
    noisy = _noisy_run(3).particles()[0][:10]
    rig = MapRig(quiet())
    rig.set(v=[0.5, 0.0, 0.0], psi_dot=0.3)
    rig.measure_once([2.0, 0.5, 0.0])
    rig.advance(1.0)
    exact = rig.particles()[0][0]
    assert np.linalg.norm(noisy.mean(axis=0) - exact) < 0.02
    assert noisy.std(axis=0)[:2].max() > 0.0


# --- in a diagram --------------------------------------------------------------------------

def test_sectors_feed_the_map_in_a_diagram():
    """ObstacleSectors -> ObstacleMap wired (the map reads each frame after the sectors'
    update): a fronto-parallel surface 2 m in front of the camera gives the map a frame's
    worth of particles whose nearest is ~2 m from O_H."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
    from pydrake.systems.sensors import ImageDepth32F

    from systems.obstacle_sectors import ObstacleSectors, ObstacleSectorsParams

    width, height = 240, 320
    K = np.array([[288.6, 0.0, 119.5], [0.0, 288.6, 159.5], [0.0, 0.0, 1.0]])
    builder = DiagramBuilder()
    sectors = builder.AddSystem(ObstacleSectors(
        ObstacleSectorsParams(), K, width, height, CAMERA_PERIOD, 0.002,
        F.R_QC(np.radians(45.0), np.radians(30.0)), [0.11, 0.11, 0.03]))
    obstacle_map = builder.AddSystem(ObstacleMap(ObstacleMapParams(), sectors.n_points,
                                                 CAMERA_PERIOD, 0.004))
    image = ImageDepth32F(width, height)
    image.mutable_data[:] = 2.0
    depth = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    builder.Connect(depth.get_output_port(), sectors.GetInputPort("depth_image"))
    for system, port, value in ((sectors, "phi_theta_hat", [0.0, 0.0]),
                                (obstacle_map, "v_hat", [0.0, 0.0, 0.0]),
                                (obstacle_map, "psi_dot_hat", [0.0])):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), system.GetInputPort(port))
    builder.Connect(sectors.GetOutputPort("points"), obstacle_map.GetInputPort("points"))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.2)
    context = obstacle_map.GetMyContextFromRoot(simulator.get_context())
    # the latest frame's 48 x 10, plus a few spread copies that fell into a neighbouring
    # cell no later frame measured (kept until max_age_s, as any unseen cell)
    assert 480 <= obstacle_map.GetOutputPort("n_particles").Eval(context)[0] < 600
    d = obstacle_map.GetOutputPort("closest").Eval(context)[3]
    assert 1.95 < d < 2.2


def _at_azimuth(deg, r=2.0):
    return [r * np.cos(np.radians(deg)), r * np.sin(np.radians(deg)), 0.0]


def test_a_frame_clears_only_what_it_can_see_of_a_cell():
    """A cell cut by the image border: the frame's point (42 deg, in view) replaces the
    cell's particle it can see (44 deg) but not the one beyond the border (48 deg)."""
    from systems.camera_view import CameraView

    K = np.array([[50.0, 0, 49.5], [0, 50.0, 49.5], [0, 0, 1]])  # 100 x 100, +-45 deg
    view = CameraView(K, 100, 100, F.R_QC(0.0, 0.0), np.zeros(3))
    for camera, survivors in ((view, {48}), (None, set())):
        rig = MapRig(quiet(), view=camera)
        rig.measure_once(_at_azimuth(44.0), _at_azimuth(48.0))
        rig.measure_once(_at_azimuth(42.0))
        P, _ = rig.particles()
        azimuths = set(np.round(np.degrees(np.arctan2(P[:, 1], P[:, 0]))).astype(int))
        assert azimuths == survivors | {42}, (camera, azimuths)


def test_a_full_pool_gives_up_redundant_particles_before_a_cells_nearest():
    """Pool full: a new frame replaces the particles beyond the ``particles_per_point``
    nearest of their cell first, even when a cell's nearest are the oldest."""
    rig = MapRig(quiet(capacity=480, particles_per_point=10))
    # oldest frame: one cell (5 deg) with its nearest point and 20 farther ones (210 slots)
    rig.measure_once(_at_azimuth(5.0, 1.0), *[_at_azimuth(5.0, 1.5 + 0.01 * i) for i in range(20)])
    rig.measure_once(*[_at_azimuth(-175.0 + 10 * k) for k in range(17)])        # 170 slots
    rig.measure_once(*[_at_azimuth(-175.0 + 10 * k) for k in range(19, 31)])    # 120: 20 too many
    P, _ = rig.particles()
    d = np.linalg.norm(P, axis=1)
    assert len(P) == 480 and np.count_nonzero(np.isclose(d, 1.0)) == 10
    assert np.count_nonzero(np.isclose(d, 2.0)) == 290
