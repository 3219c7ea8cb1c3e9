"""Free-space evidence (systems/free_space.py) and the avoidance's "no data, no go"
(eq. A5, systems/obstacle_avoidance.py), against hand-computed values."""

import math

import numpy as np
import pytest

from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.common.value import AbstractValue
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.systems.sensors import ImageDepth32F

from systems.free_space import FreeSpaceMap, FreeSpaceParams, bin_centres, frame_evidence
from systems.obstacle_avoidance import (ObstacleAvoidance, ObstacleAvoidanceParams, free_distance_along,
                                        no_data_limit)

PERIOD = 1.0 / 30.0
BIN = 2 * math.pi / 36


def test_frame_evidence_is_the_farthest_horizontal_return_of_each_bin():
    """Two returns in the bin centred 15 deg right (one near and above, one on the floor
    1 m below, 2.5 m out): that bin is free to 2.5 m; with S rotated by one bin (psi_S
    = 10 deg) the same returns are in the next bin of S."""
    centres = bin_centres(36)
    a = centres[19]
    P = np.array([[0.8 * math.cos(a), 0.8 * math.sin(a), -0.3],
                  [2.5 * math.cos(a + 0.01), 2.5 * math.sin(a + 0.01), 1.0]])
    bins, F = frame_evidence(P, 0.0, 36)
    assert bins.tolist() == [19] and F == pytest.approx([2.5])
    bins, _ = frame_evidence(P, BIN, 36)
    assert bins.tolist() == [20]
    bins, F = frame_evidence(np.zeros((0, 3)), 0.0, 36)
    assert len(bins) == 0 and len(F) == 0


#: a 4 x 4 camera looking along x_Q from O_Q (z_C = x_Q, x_C = y_Q, y_C = z_Q), 20 deg FOV
W = H = 4
K = np.array([[W / 2 / math.tan(math.radians(10)), 0, (W - 1) / 2],
              [0, H / 2 / math.tan(math.radians(10)), (H - 1) / 2], [0, 0, 1]])
R_QC = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def free_space_rig(depth_m, v=(0.0, 0.0, 0.0), psi_dot=0.0, params=FreeSpaceParams(stride=1), period=10.0):
    """The block on a constant depth image (a single frame at t = 0 unless ``period``)."""
    builder = DiagramBuilder()
    block = builder.AddSystem(FreeSpaceMap(params, K, W, H, R_QC, np.zeros(3), period, 0.0))
    image = ImageDepth32F(W, H)
    image.mutable_data[:] = depth_m
    for name, value in (("v_hat", v), ("psi_dot_hat", [psi_dot]), ("phi_theta_hat", [0.0, 0.0])):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), block.GetInputPort(name))
    depth = builder.AddSystem(ConstantValueSource(AbstractValue.Make(image)))
    builder.Connect(depth.get_output_port(), block.GetInputPort("depth_image"))
    return Simulator(builder.Build()), block


def free_distance(simulator, block, t):
    simulator.AdvanceTo(t)
    return block.GetOutputPort("free_distance").Eval(block.GetMyContextFromRoot(simulator.get_context())).copy()


def expected_ahead(depth_m):
    """F of the bins centred at -5 and +5 deg for a level wall at depth_m ahead: the
    farthest horizontal distance of its pixels on each side, those of the outer pixel
    columns, sqrt(d^2 + x^2) with x = d (u - c_x) / f_x."""
    return math.hypot(depth_m, depth_m * ((W - 1) / 2) / K[0, 0])


def test_a_frame_marks_the_bins_it_sees():
    F = free_distance(*free_space_rig(2.0), 0.005)
    assert F[17] == pytest.approx(expected_ahead(2.0)) and F[18] == pytest.approx(expected_ahead(2.0))
    assert np.count_nonzero(F) == 2
    invalid = free_distance(*free_space_rig(np.nan), 0.005)
    assert np.count_nonzero(invalid) == 0  # no depth proves nothing


def test_a_frame_of_another_size_gives_no_evidence():
    builder = DiagramBuilder()
    block = builder.AddSystem(FreeSpaceMap(FreeSpaceParams(stride=1), K, W, H, R_QC, np.zeros(3), 10.0, 0.0))
    context = block.CreateDefaultContext()
    block.GetInputPort("depth_image").FixValue(context, ImageDepth32F(2, 2))
    for name, value in (("v_hat", [0.0, 0, 0]), ("psi_dot_hat", [0.0]), ("phi_theta_hat", [np.nan, 0.0])):
        block.GetInputPort(name).FixValue(context, value)
    simulator = Simulator(block, context)
    simulator.AdvanceTo(0.005)
    assert not block.GetOutputPort("free_distance").Eval(context).any()


def test_moving_towards_a_bin_shortens_it():
    """1 m/s along x: the bin centred 5 deg right loses travelled x cos 5 deg (trapezoid,
    exact at constant v); the update at t = 0 runs before the frame's measurement."""
    simulator, block = free_space_rig(2.0, v=(1.0, 0, 0), params=FreeSpaceParams(stride=1, max_age_s=100.0))
    F0 = free_distance(simulator, block, 0.0)
    F1 = free_distance(simulator, block, 0.5 + 1e-6)
    assert F1[18] == pytest.approx(F0[18] - 0.5 * math.cos(math.radians(5)), abs=1e-9)
    backwards = free_distance(*free_space_rig(2.0, v=(-1.0, 0, 0), params=FreeSpaceParams(stride=1)), 0.5 + 1e-6)
    assert backwards[18] == pytest.approx(F0[18] + 0.5 * math.cos(math.radians(5)), abs=1e-9)


def test_yawing_right_moves_the_evidence_left_in_H():
    """One bin (10 deg) of yaw to the right: a world-fixed direction is one bin further
    left in H."""
    F0 = free_distance(*free_space_rig(2.0), 0.0)
    F = free_distance(*free_space_rig(2.0, psi_dot=BIN / 0.5, params=FreeSpaceParams(stride=1, max_age_s=100.0)),
                      0.5 + 1e-6)
    assert F[16] == pytest.approx(F0[17]) and F[17] == pytest.approx(F0[18]) and F[18] == 0.0


def test_evidence_older_than_max_age_is_unknown():
    simulator, block = free_space_rig(2.0, params=FreeSpaceParams(stride=1, max_age_s=0.2))
    assert free_distance(simulator, block, 0.1)[18] > 0
    assert free_distance(simulator, block, 0.25)[18] == 0.0


def test_invalid_params_are_rejected():
    with pytest.raises(ValueError, match="n_bins"):
        FreeSpaceParams(n_bins=2).validate()
    with pytest.raises(ValueError, match="stride"):
        FreeSpaceParams(stride=0).validate()


# -- "no data, no go" (A5) ---------------------------------------------------------------

AVOID = ObstacleAvoidanceParams(d_safe_m=0.45, gain_per_s=1.0, no_data_speed_mps=0.1)


def test_free_distance_is_interpolated_between_bin_centres():
    F = np.zeros(36)
    F[18], F[19] = 1.0, 2.0  # centres at 5 and 15 deg
    assert free_distance_along(F, math.radians(10)) == pytest.approx(1.5)
    assert free_distance_along(F, math.radians(5)) == pytest.approx(1.0)
    F[0], F[35] = 3.0, 1.0   # -175 and +175 deg: across the cut at 180
    assert free_distance_along(F, math.pi) == pytest.approx(2.0)


@pytest.mark.parametrize("F, expected_speed", [
    (0.0, 0.1),     # never seen: the creep speed
    (0.7, 0.25),    # k (0.7 - 0.45)
    (1.0, 0.4),     # k (1.0 - 0.45) = 0.55 > 0.4: untouched
])
def test_speed_into_the_direction_is_capped_by_its_free_distance(F, expected_speed):
    v = np.array([0.4 * math.cos(math.radians(5)), 0.4 * math.sin(math.radians(5)), -0.2])
    correction, limited = no_data_limit(v, np.full(36, F), AVOID)
    v_new = v + correction
    assert np.hypot(v_new[0], v_new[1]) == pytest.approx(expected_speed)
    assert math.atan2(v_new[1], v_new[0]) == pytest.approx(math.radians(5))  # direction kept
    assert v_new[2] == -0.2  # vertical untouched
    assert limited == (1.0 if expected_speed < 0.4 else 0.0)


def test_slow_motion_is_never_capped():
    correction, limited = no_data_limit(np.array([0.05, 0.05, 0.0]), np.zeros(36), AVOID)
    np.testing.assert_array_equal(correction, 0.0)
    assert limited == 0.0


@pytest.mark.parametrize("creep, expected", [(0.0, 0.5), (0.1, 0.4)])
def test_avoidance_adds_the_cap_to_v_o(creep, expected):
    """Backwards at 0.5 m/s with only straight ahead known: v_o removes all of it (the
    default, PX4's no motion into the unknown) or all but the creep speed."""
    avoidance = ObstacleAvoidance(1, ObstacleAvoidanceParams(period_s=0.0, no_data_speed_mps=creep), 36)
    context = avoidance.CreateDefaultContext()
    avoidance.GetInputPort("obstacle_points").FixValue(context, [np.nan, np.nan, np.nan, 0.0])
    avoidance.GetInputPort("v_d").FixValue(context, [-0.5, 0.0, 0.0])  # backwards
    F = np.zeros(36)
    F[17:19] = 4.0  # only ahead is known
    avoidance.GetInputPort("free_distance").FixValue(context, F)
    np.testing.assert_allclose(avoidance.GetOutputPort("v_o").Eval(context), [expected, 0.0, 0.0])
    assert avoidance.GetOutputPort("no_data_limited").Eval(context)[0] == 1.0
    avoidance.GetInputPort("v_d").FixValue(context, [0.5, 0.0, 0.0])  # ahead: free
    np.testing.assert_allclose(avoidance.GetOutputPort("v_o").Eval(context), 0.0)
    assert avoidance.GetOutputPort("no_data_limited").Eval(context)[0] == 0.0


# -- the metrics of "no data, no go" (uavdiagram/metrics.py) -----------------------------

def test_no_data_metrics_on_a_synthetic_log():
    """1 s of a 10 ms log: the limit acts from 0.2 to 0.5 s (0.3 s, flying), and at
    0.9 s on the ground (not counted); the true horizontal speed then is 0.05 m/s,
    0.25 m/s at 0.3 s (3-4-5: 0.15, 0.2), 1 m/s elsewhere."""
    from uavdiagram.metrics import _no_data_metrics
    from uavdiagram.signals import Signal

    t = np.round(np.arange(0.0, 1.0, 0.01), 10)
    limited = ((t >= 0.2 - 1e-9) & (t < 0.5 - 1e-9)) | (np.abs(t - 0.9) < 1e-9)
    flying = t < 0.8
    v = np.zeros((t.size, 3))
    v[:, 0] = np.where(limited, 0.05, 1.0)
    v[np.abs(t - 0.3) < 1e-9, :2] = [0.15, 0.2]
    signals = {"no_data_limited": Signal(t, limited[:, None].astype(float), ["limited"], "1"),
               "true_v_H": Signal(t, v, ["x", "y", "z"], "m/s")}
    metrics = _no_data_metrics(signals, t, flying)
    assert metrics["unknown_motion_limited_s"] == pytest.approx(0.3)
    assert metrics["max_speed_into_unknown_mps"] == pytest.approx(0.25)
    assert _no_data_metrics({"true_v_H": signals["true_v_H"]}, t, flying) == {}
