"""The off-board pipeline's latency and frame drops (systems/frame_pipeline.py) and their
use by the odometry, the obstacle sectors and the map."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F

from systems.frame_pipeline import ProcessingLatencyParams, ReleaseQueue, pipeline_step
from systems.obstacle_map import ObstacleMap, ObstacleMapParams, unpack_particles
from systems.obstacle_sectors import ObstacleSectors, ObstacleSectorsParams, unpack_points
from tests.test_rgbd_odometry import FPS, SPEED, Rig, _fly_right

PERIOD = 1 / 30


def test_a_frame_is_released_after_transfer_compute_and_link():
    processed, busy, release = pipeline_step(-math.inf, 1.0, 0.020, 0.015, 0.010)
    assert processed and busy == pytest.approx(1.035) and release == pytest.approx(1.045)


def test_a_frame_arriving_while_the_worker_is_busy_is_dropped():
    # the previous frame (captured at 1.0 s) keeps the worker until 1.0 + 0.015 + 0.040
    processed, busy, release = pipeline_step(1.055, 1.0 + PERIOD, 0.020, 0.015, 0.010)
    assert not processed and busy == 1.055 and math.isnan(release)
    # the one after it starts at 1.0 + 2/30 + 0.015 = 1.0817 > 1.055: processed
    assert pipeline_step(1.055, 1.0 + 2 * PERIOD, 0.020, 0.015, 0.010)[0]


def test_compute_times_are_seeded_log_normal_and_drop_the_expected_share():
    params = ProcessingLatencyParams()
    times = np.array([params.odometry_compute_s(k) for k in range(4000)])
    assert params.odometry_compute_s(17) != ProcessingLatencyParams(seed=1).odometry_compute_s(17)
    assert np.median(times) == pytest.approx(0.020, rel=0.03)
    assert np.std(np.log(times)) == pytest.approx(0.3, rel=0.05)
    busy, dropped = -math.inf, 0
    for k, compute in enumerate(times):
        processed, busy, _ = pipeline_step(busy, k * PERIOD, compute, params.transfer_s, params.link_s)
        dropped += not processed
    # a frame is dropped when its predecessor (processed) took longer than one period:
    # P(compute > 1/30 s) = 1 - Phi(ln(1.667) / 0.3) = 4.5 %, of the processed frames
    share = 1 - 0.5 * (1 + math.erf(math.log(PERIOD / 0.020) / 0.3 / math.sqrt(2)))
    assert share == pytest.approx(0.0446, abs=5e-4)
    assert dropped / (len(times) - dropped) == pytest.approx(share, abs=0.012)


def test_the_queue_serves_the_latest_released_result():
    queue = ReleaseQueue.start([0.0]).push(1.05, [1.0], now_s=1.0).push(1.08, [2.0], now_s=1.03)
    assert queue.released(1.04)[0] == 0.0
    assert queue.released(1.05)[0] == 1.0
    assert queue.released(1.2)[0] == 2.0
    assert len(queue.push(1.2, [3.0], now_s=1.1).entries) == 2  # released ones superseded are gone
    with pytest.raises(ValueError, match="before a queued one"):
        queue.push(1.07, [9.0], now_s=1.03)


@pytest.mark.parametrize("field", ["transfer_s", "odometry_compute_sigma", "link_s"])
def test_invalid_latency_parameters_are_named(field):
    with pytest.raises(ValueError, match=f"processing_latency.{field}"):
        ProcessingLatencyParams(**{field: -0.01}).validate()


# --- the odometry behind the pipeline ------------------------------------------------------

def _latency(**fields):
    return ProcessingLatencyParams(**{"odometry_compute_sigma": 0.0, **fields})


def test_the_odometry_result_appears_at_its_release_and_counts_no_failures():
    rig = Rig(latency=_latency())  # 15 + 20 + 10 = 45 ms after the capture
    _fly_right(rig, SPEED, 20)
    k = rig.k
    out = rig.step_to(k / FPS + 0.044)  # frame k captured, not yet released
    assert out["v_hat"][0] == pytest.approx(SPEED, abs=0.01)  # frame k - 1's
    assert rig.system.GetOutputPort("dropped_frames").Eval(rig.context)[0] == 0
    assert out["odometry_failures"][0] == 0
    # frame k saw the same image as k - 1 (no motion): its result, out at 45 ms, slows v_hat
    assert rig.step_to(k / FPS + 0.046)["v_hat"][0] < out["v_hat"][0] - 0.05


def test_a_slow_frame_drops_the_next_one_and_the_estimate_spans_the_capture_interval():
    # 40 ms per frame: every other frame finds the worker busy
    rig = Rig(latency=_latency(odometry_compute_median_s=0.040))
    out = _fly_right(rig, SPEED, 30)
    assert rig.system.GetOutputPort("dropped_frames").Eval(rig.context)[0] == 15
    assert out["odometry_failures"][0] == 0
    # eq. 10 over the 2/30 s between the processed captures: still the true speed
    np.testing.assert_allclose(out["v_hat"], [SPEED, 0.0, 0.0], atol=0.01)


# --- sectors and map behind the pipeline ---------------------------------------------------

def _wall_depth(z):
    image = ImageDepth32F(24, 32)
    image.mutable_data[:] = z
    return image


def test_sector_points_appear_after_the_latency_with_their_capture_time():
    K = np.array([[30.0, 0, 12], [0, 30.0, 16], [0, 0, 1]])
    sectors = ObstacleSectors(ObstacleSectorsParams(n_sectors=2, m_sectors=2, min_valid_pixels=5),
                              K, 24, 32, PERIOD, 0.002, np.eye(3), np.zeros(3), _latency())
    simulator = Simulator(sectors)
    context = simulator.get_mutable_context()
    sectors.GetInputPort("phi_theta_hat").FixValue(context, [0.0, 0.0])
    sectors.GetInputPort("depth_image").FixValue(context, _wall_depth(2.0))
    simulator.AdvanceTo(0.015 + 0.002 + 0.010 - 1e-4)  # captured at 0, released at 27 ms
    _, valid = unpack_points(sectors.GetOutputPort("points").Eval(context))
    assert not valid.any() and sectors.GetOutputPort("frame_time").Eval(context)[0] == -1.0
    simulator.AdvanceTo(0.03)
    P, valid = unpack_points(sectors.GetOutputPort("points").Eval(context))
    assert valid.all() and sectors.GetOutputPort("frame_time").Eval(context)[0] == pytest.approx(0.0)


def test_a_delayed_frame_is_measured_once_where_the_point_is_now():
    params = ObstacleMapParams(n_v_std_mps=[0.0, 0.0, 0.0], n_psi_std_radps=0.0, spread_m=0.0)
    local_map = ObstacleMap(params, 1, PERIOD, 0.004, delayed_frames=True)
    simulator = Simulator(local_map)
    context = simulator.get_mutable_context()
    v = np.array([1.0, 0.0, 0.0])
    local_map.GetInputPort("v_hat").FixValue(context, v)
    local_map.GetInputPort("psi_dot_hat").FixValue(context, [0.0])
    local_map.GetInputPort("points").FixValue(context, [np.nan, np.nan, np.nan, 0.0])
    local_map.GetInputPort("frame_time").FixValue(context, [-1.0])  # no frame released yet
    simulator.AdvanceTo(0.045)
    assert local_map.GetOutputPort("n_particles").Eval(context)[0] == 0
    # the sectors release the frame captured at 0 s, 2 m ahead: measured at the 0.05 s update
    local_map.GetInputPort("points").FixValue(context, [2.0, 0.0, 0.0, 1.0])
    local_map.GetInputPort("frame_time").FixValue(context, [0.0])
    simulator.AdvanceTo(0.0505)
    P, _, valid = unpack_particles(local_map.GetOutputPort("particles").Eval(context))
    # carried over its 50 ms age at 1 m/s: 1.95 m ahead, 10 copies, measured once
    np.testing.assert_allclose(P[valid], np.tile([2.0 - 0.05, 0.0, 0.0], (10, 1)), atol=1e-9)
    simulator.AdvanceTo(0.1005)  # the same frame_time again: not measured a second time
    P, _, valid = unpack_particles(local_map.GetOutputPort("particles").Eval(context))
    assert valid.sum() == 10
    np.testing.assert_allclose(P[valid][:, 0], 2.0 - 0.1, atol=1e-9)


def test_a_delayed_frame_judges_what_it_saw_where_it_was_captured():
    # a 100 x 100 camera along x_H (+-44.7 deg), yawing left at 24 deg/s: the particle at
    # 44.0 deg at the capture (seen, so replaced by the frame's point in its cell) is at
    # 45.2 deg when the frame is measured 50 ms later, outside the view of that instant
    from systems.camera_view import CameraView
    from systems import frames as F

    K = np.array([[50.0, 0, 49.5], [0, 50.0, 49.5], [0, 0, 1]])
    params = ObstacleMapParams(n_v_std_mps=[0.0, 0.0, 0.0], n_psi_std_radps=0.0, spread_m=0.0)
    local_map = ObstacleMap(params, 2, PERIOD, 0.004, CameraView(K, 100, 100, F.R_QC(0.0, 0.0), np.zeros(3)),
                            delayed_frames=True)
    simulator = Simulator(local_map)
    context = simulator.get_mutable_context()
    omega = np.radians(-24.0)

    def frame(t_capture, *azimuths_deg):
        rows = [[2 * np.cos(np.radians(a)), 2 * np.sin(np.radians(a)), 0.0, 1.0] for a in azimuths_deg]
        rows += [[np.nan, np.nan, np.nan, 0.0]] * (2 - len(rows))
        local_map.GetInputPort("points").FixValue(context, np.ravel(rows))
        local_map.GetInputPort("frame_time").FixValue(context, [t_capture])

    for name, value in (("v_hat", [0.0, 0.0, 0.0]), ("psi_dot_hat", [omega]), ("frame_attitude", [0.0, 0.0])):
        local_map.GetInputPort(name).FixValue(context, value)
    frame(0.0, 43.5, 47.0)  # measured at 0 s (age 0)
    simulator.AdvanceTo(0.0605)
    frame(0.02, 41.0)  # captured at 0.02 s, measured at the 0.07 s update
    simulator.AdvanceTo(0.0705)
    P, _, valid = unpack_particles(local_map.GetOutputPort("particles").Eval(context))
    azimuths = set(np.round(np.degrees(np.arctan2(P[valid, 1], P[valid, 0]))).astype(int))
    # 43.5 + 24 x 0.02 = 44.0 at the capture: seen and replaced; 47.0 -> 47.5: beyond the border
    assert azimuths == {42, 49}, azimuths
