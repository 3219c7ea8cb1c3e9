"""Obstacle avoidance ^H v_o (paper Sec. III, d_safe of Sec. VII): hand-computed values of
the barrier potential, combination of many points, limits, bad input, smoothness, the
LeafSystem, and a 1-D closed loop with a lagging velocity loop and 30 Hz perception."""

import math

import numpy as np
import pytest

from pydrake.autodiffutils import InitializeAutoDiff
from pydrake.systems.primitives import Linearize

from systems.obstacle_avoidance import (ObstacleAvoidance, ObstacleAvoidanceParams,
                                        allowed_approach_speed, avoidance_velocity,
                                        range_fade, smoothstep, vertical_band)

P = ObstacleAvoidanceParams()  # d_safe 0.45 m, k 1 1/s, range 1.6 m, fade 0.15 m
DIRECTION = np.array([1.0, 2.0, -2.0]) / 3.0  # an arbitrary unit vector in H


def rows(points, valid=None):
    """N x 4 rows (x, y, z, valid) from N x 3 points (all valid by default)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    flags = np.ones(len(points)) if valid is None else np.asarray(valid, dtype=float)
    return np.column_stack([points, flags])


def v_o_of(points, v_d, params=P, valid=None):
    return avoidance_velocity(rows(points, valid), np.asarray(v_d, dtype=float), params)[0]


def wall(distance, half_size=1.0, count=21, normal_axis=0, sign=1.0):
    """count x count points of the plane {x_axis = sign distance}, +-half_size wide,
    kept within the range (what a depth camera's sectors would return)."""
    s = np.linspace(-half_size, half_size, count)
    a, b = np.meshgrid(s, s)
    points = np.zeros((a.size, 3))
    others = [i for i in range(3) if i != normal_axis]
    points[:, normal_axis] = sign * distance
    points[:, others[0]], points[:, others[1]] = a.ravel(), b.ravel()
    return points[np.linalg.norm(points, axis=1) < P.range_m]


# -- one point: the formula (A1)-(A3) by hand -------------------------------------------

@pytest.mark.parametrize("d, expected", [
    (2.0, 0.0),    # beyond the range
    (1.0, 0.0),    # outside d_safe, nobody pushing: nothing
    (0.45, 0.0),   # at d_safe
    (0.35, 0.10),  # k (d_safe - d) = 1 * 0.10
    (0.20, 0.25),
    (0.05, 0.40),
])
def test_single_point_without_push_repels_inside_d_safe_only(d, expected):
    v_o = v_o_of(d * DIRECTION, [0, 0, 0])
    np.testing.assert_allclose(v_o, -expected * DIRECTION, atol=1e-12)


@pytest.mark.parametrize("d, expected", [
    (1.7, 0.0),    # beyond the range
    (1.2, 0.0),    # u = 0.75 > a = 0.5: the push is allowed
    (0.95, 0.0),   # u = a: the barrier just starts acting
    (0.80, 0.15),  # u = 0.35: excess 0.5 - 0.35
    (0.45, 0.50),  # u = 0: the whole approach removed
    (0.30, 0.65),  # u = -0.15: approach removed and pushed back at 0.15 m/s
    (0.10, 0.85),  # u = -0.35
])
def test_single_point_removes_the_excess_approach_speed(d, expected):
    v_d = 0.5 * DIRECTION
    v_o = v_o_of(d * DIRECTION, v_d)
    np.testing.assert_allclose(v_o, -expected * DIRECTION, atol=1e-12)
    # along the point the reference is min(a, u(d))
    assert DIRECTION @ (v_d + v_o) == pytest.approx(min(0.5, allowed_approach_speed(d, P)))


def test_direction_is_away_from_the_point_and_only_along_it():
    """A point off the command direction: only the component of v_d towards it is cut,
    the rest (sideways motion along the obstacle) is kept."""
    point = 0.6 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    n = point / np.linalg.norm(point)
    v_d = np.array([0.5, 0.0, 0.0])
    v_o = v_o_of(point, v_d)
    a = n @ v_d
    expected = a - 1.0 * (0.6 - 0.45)
    np.testing.assert_allclose(v_o, -expected * n, atol=1e-12)
    v_d_sideways = np.array([0.0, 0.0, 0.7])  # perpendicular to n: untouched
    np.testing.assert_allclose(v_o_of(point, v_d_sideways), 0.0, atol=1e-15)


def test_moving_away_is_never_slowed_down():
    np.testing.assert_allclose(v_o_of(0.6 * DIRECTION, -0.8 * DIRECTION), 0.0, atol=1e-15)
    # inside d_safe, a retreat faster than required is left alone too
    np.testing.assert_allclose(v_o_of(0.40 * DIRECTION, -0.8 * DIRECTION), 0.0, atol=1e-15)


def test_fade_near_the_range_is_a_smoothstep():
    """f = s^2 (3 - 2 s), s = (r - d) / w: at d = r - w/2, f = 1/2."""
    d = P.range_m - P.fade_width_m / 2
    assert range_fade(d, P) == pytest.approx(0.5)
    v_d = 2.0 * DIRECTION  # fast enough for the barrier to act so far out
    excess = 2.0 - 1.0 * (d - 0.45)
    np.testing.assert_allclose(v_o_of(d * DIRECTION, v_d), -0.5 * excess * DIRECTION, atol=1e-12)
    assert range_fade(P.range_m - P.fade_width_m, P) == 1.0
    assert range_fade(P.range_m, P) == 0.0


def test_smoothstep_by_hand():
    """S(x) = s^2 (3 - 2 s), s = x clipped to [0, 1]: S(1/4) = 5/32, S(1/2) = 1/2, 0 below
    0 and 1 above 1, elementwise on arrays (the one smoothstep of (A0) and (A3))."""
    np.testing.assert_allclose(smoothstep(np.array([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0])),
                               [0.0, 0.0, 5 / 32, 0.5, 1.0, 1.0])


# -- many points --------------------------------------------------------------------------

@pytest.mark.parametrize("distance", [0.35, 0.45, 0.6, 0.8])
@pytest.mark.parametrize("v_d_x", [0.0, 0.5, 1.0])
def test_a_wall_of_many_points_acts_like_its_nearest_point(distance, v_d_x):
    v_d = [v_d_x, 0.0, 0.0]
    one = v_o_of([distance, 0.0, 0.0], v_d)
    many = v_o_of(wall(distance), v_d)
    assert np.linalg.norm(many) <= P.max_speed_mps + 1e-12
    if one[0] == 0.0:
        assert np.linalg.norm(many) < 0.05
        return
    assert many[0] == pytest.approx(one[0], rel=0.05 if distance == 0.45 else 0.15)
    assert abs(many[1]) < 1e-9 and abs(many[2]) < 1e-9  # symmetric wall: straight back


def test_the_wall_result_does_not_depend_on_the_number_of_points():
    v_d = [0.5, 0.0, 0.0]
    sparse, dense = v_o_of(wall(0.45, count=7), v_d), v_o_of(wall(0.45, count=61), v_d)
    assert dense[0] == pytest.approx(sparse[0], rel=0.05)
    # exact copies do not add up at all
    one = v_o_of([0.45, 0.0, 0.0], v_d)
    np.testing.assert_allclose(v_o_of(np.tile([0.45, 0.0, 0.0], (100, 1)), v_d), one, atol=1e-12)


def test_a_corner_is_respected_along_both_walls():
    """Two walls at 90 deg: their terms add (each as for its wall alone)."""
    v_d = [0.5, 0.5, 0.0]
    front, side = wall(0.45, normal_axis=0), wall(0.45, normal_axis=1)
    corner = np.vstack([front, side])
    corner = corner[(corner[:, 0] <= 0.45 + 1e-9) & (corner[:, 1] <= 0.45 + 1e-9)]
    v_o = v_o_of(corner, v_d)
    alone = v_o_of([0.45, 0.0, 0.0], v_d)[0]
    assert v_o[0] == pytest.approx(alone, rel=0.25) and v_o[1] == pytest.approx(alone, rel=0.25)
    # the reference no longer approaches either wall
    assert v_d[0] + v_o[0] < 0.05 and v_d[1] + v_o[1] < 0.05


def test_opposite_walls_cancel():
    v_o = v_o_of(np.vstack([wall(0.4), wall(0.4, sign=-1.0)]), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(v_o, 0.0, atol=1e-12)


# -- limits ---------------------------------------------------------------------------------

def test_retreat_speed_is_saturated_per_point():
    params = ObstacleAvoidanceParams(gain_per_s=3.0, max_retreat_speed_mps=0.5)
    np.testing.assert_allclose(v_o_of(0.1 * DIRECTION, [0, 0, 0], params),
                               -0.5 * DIRECTION, atol=1e-12)  # 3 * 0.35 = 1.05 -> 0.5


def test_per_point_correction_and_total_clamp():
    v_huge = [10.0, 10.0, 0.0]
    one = v_o_of([0.5, 0.0, 0.0], v_huge)
    np.testing.assert_allclose(one, [-P.max_point_correction_mps, 0.0, 0.0], atol=1e-12)
    two = v_o_of([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]], v_huge)  # 90 deg apart: they add
    assert np.linalg.norm(two) == pytest.approx(P.max_speed_mps)
    np.testing.assert_allclose(two[0], two[1])
    rng = np.random.default_rng(1)
    for _ in range(50):  # any input: bounded, so v_r = v_d + v_o is bounded
        points = rng.uniform(-1.0, 1.0, (40, 3))
        v_d = rng.uniform(-20.0, 20.0, 3)
        assert np.linalg.norm(v_o_of(points, v_d)) <= P.max_speed_mps + 1e-12


# -- bad input -----------------------------------------------------------------------------

def test_invalid_rows_are_ignored():
    good = [[0.4, 0.0, 0.0]]
    reference = v_o_of(good, [0.5, 0, 0])
    bad = [[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3]]
    for flag in (0.0, -1.0, 0.5, np.nan):
        v_o = v_o_of(good + bad, [0.5, 0, 0], valid=[1.0] + [flag] * 3)
        np.testing.assert_allclose(v_o, reference, atol=1e-15)


def test_non_finite_valid_rows_do_not_produce_nan():
    good = [[0.4, 0.0, 0.0]]
    reference, d_ref = avoidance_velocity(rows(good), np.array([0.5, 0, 0]), P)
    for bad in ([np.nan, 0.1, 0.0], [np.inf, 0.0, 0.0], [0.0, -np.inf, np.nan]):
        v_o, d = avoidance_velocity(rows(good + [bad]), np.array([0.5, 0, 0]), P)
        assert np.all(np.isfinite(v_o)) and math.isfinite(d)
        np.testing.assert_allclose(v_o, reference, atol=1e-15)
        assert d == d_ref
    # a non-finite v_d counts as zero: only the push-back inside d_safe remains
    v_o = v_o_of(good, [np.nan, 0.0, 0.0])
    np.testing.assert_allclose(v_o, [-0.05, 0.0, 0.0], atol=1e-12)


def test_closest_distance_over_valid_rows():
    points = [[3.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.1]]
    _, d = avoidance_velocity(rows(points, [1, 1, 0]), np.zeros(3), P)
    assert d == pytest.approx(2.0)  # beyond the range counts; the invalid row does not
    assert avoidance_velocity(rows(points, [0, 0, 0]), np.zeros(3), P)[1] == math.inf


# -- smoothness ----------------------------------------------------------------------------

def test_continuous_with_bounded_slope_in_distance_and_direction():
    """Sweeps through every regime (saturated retreat, barrier, fade, out of range):
    the largest slope is about k (distance) and a few m/s per rad (direction)."""
    ds = np.linspace(0.02, 1.8, 1200)
    for push in (0.0, 0.5, 1.0, 2.0):
        v = np.array([v_o_of(d * DIRECTION, push * DIRECTION) for d in ds])
        slope = np.max(np.linalg.norm(np.diff(v, axis=0), axis=1) / np.diff(ds))
        # k from (A1), plus the fade's largest slope 1.5 / w times the excess there
        assert slope <= P.gain_per_s + 1.5 * push / P.fade_width_m + 1e-6
    # rotate the command around a wall: no jumps
    angles = np.linspace(-math.pi, math.pi, 721)
    points = wall(0.5, count=9)
    v = np.array([v_o_of(points, [0.8 * math.cos(t), 0.8 * math.sin(t), 0.0]) for t in angles])
    slope = np.max(np.linalg.norm(np.diff(v, axis=0), axis=1) / np.diff(angles))
    assert slope < 2.0
    # slide a wall sideways past the vehicle (points enter and leave the range)
    shifts = np.linspace(-2.0, 2.0, 801)
    base = wall(0.5, half_size=0.8, count=9)
    v = np.array([v_o_of(base + [0.0, s, 0.0], [0.5, 0.0, 0.0]) for s in shifts])
    slope = np.max(np.linalg.norm(np.diff(v, axis=0), axis=1) / np.diff(shifts))
    assert slope < 5.0


# -- the LeafSystem --------------------------------------------------------------------------

def test_system_ports_rate_and_outputs():
    points = rows(wall(0.45, count=5))
    system = ObstacleAvoidance(len(points))
    assert system.GetInputPort("obstacle_points").size() == 4 * len(points)
    assert system.GetInputPort("v_d").size() == 3
    context = system.CreateDefaultContext()
    np.testing.assert_array_equal(system.GetOutputPort("v_o").Eval(context), [0, 0, 0])
    assert system.GetOutputPort("closest_distance").Eval(context)[0] == math.inf
    system.GetInputPort("obstacle_points").FixValue(context, points.ravel())
    system.GetInputPort("v_d").FixValue(context, [0.5, 0.0, 0.0])
    assert not system.HasDirectFeedthrough(0, 0)
    assert system.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(0.002)
    context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).value())
    expected, d = avoidance_velocity(points, np.array([0.5, 0.0, 0.0]), P)
    np.testing.assert_allclose(system.GetOutputPort("v_o").Eval(context), expected)
    assert system.GetOutputPort("closest_distance").Eval(context)[0] == pytest.approx(0.45)


def test_direct_feedthrough_mode_and_optional_v_d():
    points = rows([[0.3, 0.0, 0.0], [5.0, 0.0, 0.0]])
    system = ObstacleAvoidance(2, ObstacleAvoidanceParams(period_s=0.0))
    assert system.HasDirectFeedthrough(0, 0) and system.HasDirectFeedthrough(1, 0)
    assert not system.HasDirectFeedthrough(1, 1)  # the distance needs no v_d
    context = system.CreateDefaultContext()
    system.GetInputPort("obstacle_points").FixValue(context, points.ravel())
    np.testing.assert_allclose(system.GetOutputPort("v_o").Eval(context), [-0.15, 0, 0])
    assert system.GetOutputPort("closest_distance").Eval(context)[0] == pytest.approx(0.3)


def test_autodiff_and_linearize():
    points = rows([[0.8, 0.1, 0.0], [0.6, -0.3, 0.2]])
    system = ObstacleAvoidance(2, ObstacleAvoidanceParams(period_s=0.0))
    context = system.CreateDefaultContext()
    system.GetInputPort("obstacle_points").FixValue(context, points.ravel())
    system.GetInputPort("v_d").FixValue(context, [0.5, 0.0, 0.0])
    D = Linearize(system, context).D()  # outputs (v_o, d) x inputs (points, v_d)
    eps = 1e-7
    for i in range(8):
        bumped = points.ravel().copy()
        bumped[i] += eps
        numeric = (avoidance_velocity(bumped, np.array([0.5, 0, 0]), P)[0]
                   - avoidance_velocity(points, np.array([0.5, 0, 0]), P)[0]) / eps
        np.testing.assert_allclose(D[:3, i], numeric, atol=1e-5)
    ad = system.ToAutoDiffXd()
    ad_context = ad.CreateDefaultContext()
    ad.GetInputPort("obstacle_points").FixValue(ad_context,
                                                InitializeAutoDiff(points.ravel()).ravel())
    value = [x.value() for x in ad.GetOutputPort("v_o").Eval(ad_context)]
    np.testing.assert_allclose(value, avoidance_velocity(points, np.zeros(3), P)[0])


def test_params_validation_names_the_field():
    for kwargs, field in [({"d_safe_m": 0.0}, "d_safe_m"), ({"gain_per_s": -1.0}, "gain_per_s"),
                          ({"range_m": 0.4}, "range_m"), ({"fade_width_m": 1.2}, "fade_width_m"),
                          ({"period_s": -0.1}, "period_s"),
                          ({"max_speed_mps": math.nan}, "max_speed_mps"),
                          ({"weight_exponent": 0.5}, "weight_exponent"),
                          ({"max_retreat_speed_mps": -0.1}, "max_retreat_speed_mps"),
                          ({"vertical_band_m": -0.1}, "vertical_band_m"),
                          ({"vertical_band_fade_m": math.inf}, "vertical_band_fade_m")]:
        with pytest.raises(ValueError, match=field):
            ObstacleAvoidanceParams(**kwargs).validate()
    with pytest.raises(ValueError, match="num_points"):
        ObstacleAvoidance(0)


# -- vertical band (A0) -------------------------------------------------------------------

BAND = ObstacleAvoidanceParams(vertical_band_m=0.3, vertical_band_fade_m=0.2)


def test_vertical_band_counts_near_points_below_by_their_horizontal_distance():
    """A column seen only below the vehicle (the camera looks down): the points 0.2 m
    below, 0.4 m ahead count at 0.4 m horizontally -- the push is removed horizontally
    and the vehicle is pushed back, with no vertical component (no climb). Without the
    band (3-D, d = 0.447 m, n down-and-ahead) only part of the approach is removed and
    the correction points up."""
    column = np.array([[0.40, y, z] for y in (-0.1, 0.0, 0.1) for z in (0.2, 0.25)])
    v_d = np.array([0.5, 0.0, 0.0])
    v_o = v_o_of(column, v_d, BAND)
    assert v_o[2] == pytest.approx(0.0, abs=1e-12)
    assert (v_d + v_o)[0] < 0.0  # inside d_safe horizontally: pushed back
    assert v_o[0] == pytest.approx(-0.5 - 0.05, abs=0.01)  # a wall at 0.40 m: excess + 0.05
    plain = v_o_of(column, v_d)
    assert plain[2] < -0.1 and (v_d + plain)[0] > 0.1  # 3-D: climbs and keeps approaching
    # the reported closest distance stays the plain 3-D one
    d = avoidance_velocity(rows(column), v_d, BAND)[1]
    assert d == pytest.approx(math.hypot(0.40, 0.2))


@pytest.mark.parametrize("z, expected", [
    (0.0, 0.0), (0.3, 0.0), (-0.3, 0.0),   # inside the band: horizontal
    (0.4, 0.4 * 0.5), (-0.4, -0.4 * 0.5),  # half-way through the fade: S(0.5) = 0.5
    (0.5, 0.5), (1.0, 1.0), (-0.7, -0.7),  # beyond b + w_b: unchanged
])
def test_vertical_band_offset_by_hand(z, expected):
    p = vertical_band(np.array([[0.2, -0.1, z]]), BAND)
    np.testing.assert_allclose(p, [[0.2, -0.1, expected]], atol=1e-12)


def test_vertical_band_keeps_the_floor_half_a_metre_below_harmless():
    """Flying 0.5 m or more over a table or the floor: the surface below counts at its
    3-D distance (>= 0.5 m > d_safe), so hovering is not disturbed and the band does
    not change anything there."""
    s = np.linspace(-0.8, 0.8, 9)
    floor = np.array([[x, y, 0.5] for x in s for y in s])
    np.testing.assert_allclose(v_o_of(floor, [0, 0, 0], BAND), 0.0, atol=1e-12)
    np.testing.assert_allclose(v_o_of(floor, [0.4, 0.2, 0], BAND),
                               v_o_of(floor, [0.4, 0.2, 0]), atol=1e-12)


def test_vertical_band_is_continuous_in_height():
    v_d = np.array([0.3, 0.0, 0.0])
    zs = np.linspace(0.0, 0.8, 801)
    v = np.array([v_o_of([[0.5, 0.0, z]], v_d, BAND) for z in zs])
    assert np.abs(np.diff(v, axis=0)).max() < 0.01  # 1 mm steps: no jump


# -- 1-D closed loop --------------------------------------------------------------------------

def closed_loop(push, start_m=3.0, wall_m=3.0, tau=0.4, camera_period=1 / 30, latency=0.03,
                duration=15.0, dt=0.002):
    """Vehicle at x (start 0), wall at x = wall_m seen as a 7 x 7 patch of points; the
    operator commands `push` m/s towards it throughout. Velocity loop: first order,
    tau v' = v_r - v, v_r = v_d + v_o, v_o computed every dt from the latest perceived
    points (sampled every camera_period, available `latency` later, relative to the
    position when sampled). Returns (times, true distances)."""
    patch = wall(1.0, half_size=0.6, count=7)  # unit distance, scaled per sample
    x, v, t = wall_m - start_m, 0.0, 0.0
    queue, seen, next_sample = [], None, 0.0
    times, distances = [], []
    v_d = np.array([push, 0.0, 0.0])
    for _ in range(int(duration / dt)):
        if t >= next_sample - 1e-12:
            d_true = wall_m - x
            points = patch.copy()
            points[:, 0] = d_true
            queue.append((t + latency, rows(points)))
            next_sample += camera_period
        while queue and queue[0][0] <= t + 1e-12:
            seen = queue.pop(0)[1]
        v_o = np.zeros(3) if seen is None else avoidance_velocity(seen, v_d, P)[0]
        v_r = push + v_o[0]
        v += dt * (v_r - v) / tau
        x += dt * v
        t += dt
        times.append(t)
        distances.append(wall_m - x)
    return np.array(times), np.array(distances)


@pytest.mark.parametrize("push", [0.5, 1.0])
def test_closed_loop_pushing_at_a_wall_stops_short_and_settles_at_d_safe(push):
    times, distances = closed_loop(push)
    assert distances.min() >= 0.35
    assert abs(distances[-1] - P.d_safe_m) < 0.04  # held near d_safe while pushing
    assert np.ptp(distances[times > times[-1] - 2.0]) < 0.005  # settled, no chattering


def test_closed_loop_too_close_is_driven_back_against_the_push():
    times, distances = closed_loop(0.5, start_m=0.30, duration=8.0)
    assert distances[-1] > 0.41
    assert np.all(np.diff(distances[times > 1.0]) > -1e-4)  # retreats, never re-approaches
