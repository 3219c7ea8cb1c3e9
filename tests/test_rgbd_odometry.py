"""The odometry velocity block (paper Sec. IV, eqs. 10-13) on synthetic RGB-D frames of
a textured plane: a known camera translation becomes the right ^H v_hat_Q (lever arm
and attitude included), and bad frames are flagged, counted and never NaN."""

import copy
import math

import cv2
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from systems.frames import R_x
from pydrake.systems.framework import DiagramBuilder

from systems.dense_odometry import DenseOdometryParams
from systems.imu_preintegration import ImuPreintegration
from systems.rgbd_odometry import RgbdOdometry, RgbdOdometryParams

W, H, F, Z, FPS = 160, 120, 150.0, 2.0, 30.0
SPEED = 0.4  # m/s along x_C: exactly F SPEED / (Z FPS) = 1 px per frame (no resampling blur)
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
IMU_DT = 0.002


def _texture(seed=0):
    rng = np.random.default_rng(seed)
    image = np.zeros((H + 80, W + 400))
    for sigma in (1.5, 4.0, 10.0):
        image += cv2.GaussianBlur(rng.standard_normal(image.shape), (0, 0), sigma) * sigma
    return cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.float32)


TEXTURE = _texture()


def _frame(shift_x_px):
    """Grey image of the plane at depth Z seen by a camera moved by shift * Z / F along x_C."""
    M = np.float32([[1, 0, 40 + shift_x_px], [0, 1, 40]])
    crop = cv2.warpAffine(TEXTURE, M, (W, H), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    return np.clip(crop, 0, 255).astype(np.uint8)


class Rig:
    """One RgbdOdometry, fed by its IMU preintegration, stepped frame by frame with fixed
    inputs."""

    def __init__(self, R_QC=np.eye(3), p_QC=np.zeros(3), gyro_initial_guess=True, drag=None, latency=None,
                 **health):
        # these small images are tracked down to full resolution
        params = RgbdOdometryParams(dense=DenseOdometryParams(finest_level=0),
                                    gyro_initial_guess=gyro_initial_guess, **health)
        builder = DiagramBuilder()
        self.system = builder.AddSystem(RgbdOdometry(params, K, W, H, 1 / FPS, 0.0, R_QC, p_QC, IMU_DT, drag,
                                                     latency))
        imu = builder.AddSystem(ImuPreintegration(IMU_DT))
        builder.Connect(imu.get_output_port(), self.system.GetInputPort("imu_integral"))
        for name in ("omega_hat", "phi_theta_hat"):
            builder.ExportInput(imu.GetInputPort(name), name)
            builder.ConnectInput(name, self.system.GetInputPort(name))
        builder.ExportInput(imu.GetInputPort("a_m"), "a_m")
        for name in ("color_image", "depth_image", "floor_point"):
            builder.ExportInput(self.system.GetInputPort(name), name)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.root = self.simulator.get_mutable_context()
        self.context = self.system.GetMyContextFromRoot(self.root)
        self.inputs(omega=np.zeros(3), phi_theta=np.zeros(2))
        self.k = 0

    def inputs(self, omega, phi_theta, a_m=(0.0, 0.0, -9.81)):
        for name, value in (("omega_hat", omega), ("phi_theta_hat", phi_theta), ("a_m", a_m)):
            self.diagram.GetInputPort(name).FixValue(self.root, np.asarray(value, dtype=float))

    def step(self, gray, depth_value=Z):
        color = ImageRgba8U(W, H)
        color.mutable_data[:, :, :3] = gray[:, :, None]
        color.mutable_data[:, :, 3] = 255
        depth = ImageDepth32F(W, H)
        depth.mutable_data[:, :, 0] = depth_value
        self.diagram.GetInputPort("color_image").FixValue(self.root, color)
        self.diagram.GetInputPort("depth_image").FixValue(self.root, depth)
        out = self.step_to((self.k + 0.5) / FPS)  # fires the frame event at k / FPS
        self.k += 1
        return out

    def step_to(self, t):
        """Advances to ``t`` with the inputs as set; the outputs there."""
        self.simulator.AdvanceTo(t)
        return {name: self.system.GetOutputPort(name).Eval(self.context).copy()
                for name in ("v_hat", "valid", "odometry_failures", "sigma_v",
                             "time_since_frame", "accel_bias_hat", "psi_dot_bias_hat")}


def _fly_right(rig, speed, frames):
    """Camera translating along +x_C at ``speed``: the scene moves by F v / (Z fps) px."""
    px_per_frame = F * speed / (Z * FPS)
    out = None
    for k in range(frames):
        out = rig.step(_frame(k * px_per_frame))
    return out


def test_translation_gives_the_velocity():
    out = _fly_right(Rig(), SPEED, 25)
    assert out["valid"][0] == 1.0
    np.testing.assert_allclose(out["v_hat"], [SPEED, 0.0, 0.0], atol=0.01)
    assert out["odometry_failures"][0] == 0


def test_lever_arm_and_attitude_are_removed():
    # eq. 12: v_Q = R_QC v_C - omega x p_QC; eq. 13: v_H = R_y(theta) R_x(phi) v_Q.
    p_QC, omega, phi = np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, 0.5]), 0.1
    rig = Rig(p_QC=p_QC, gyro_initial_guess=False)
    rig.inputs(omega=omega, phi_theta=[phi, 0.0])
    out = _fly_right(rig, SPEED, 25)
    expected = R_x(phi) @ (np.array([SPEED, 0.0, 0.0]) - np.cross(omega, p_QC))
    np.testing.assert_allclose(out["v_hat"], expected, atol=0.01)


@pytest.mark.parametrize("bad", ["no_depth", "textureless"])
def test_bad_frames_are_flagged_counted_and_bridged(bad):
    rig = Rig()
    speed = SPEED
    px = F * speed / (Z * FPS)
    for k in range(20):
        rig.step(_frame(k * px))
    for k in range(20, 26):
        if bad == "no_depth":
            out = rig.step(_frame(k * px), depth_value=np.nan)
        else:
            out = rig.step(np.full((H, W), 128, np.uint8))
        assert out["valid"][0] == 0.0
        assert np.all(np.isfinite(out["v_hat"]))
        # level flight, accelerometer reads gravity only: the IMU bridge holds the velocity
        np.testing.assert_allclose(out["v_hat"], [speed, 0, 0], atol=0.03)
    assert out["odometry_failures"][0] == 6
    for k in range(26, 40):
        out = rig.step(_frame(k * px))
    assert out["valid"][0] == 1.0
    np.testing.assert_allclose(out["v_hat"], [speed, 0, 0], atol=0.03)


#: the rigs' IMU reads no acceleration while the first frames jump to a velocity: the
#: tests of the propagation turn the bias learning off (a very slow tau_b)
NO_BIAS_LEARNING = {"bias_time_constant_s": 1e12}


def test_long_outage_is_propagated_and_flagged_not_decayed():
    rig = Rig(**NO_BIAS_LEARNING)
    for k in range(20):
        out = rig.step(_frame(k * 1.0))
    assert out["sigma_v"][0] == pytest.approx(rig.system.params.sigma_odometry_mps)
    v_last, t_trusted = out["v_hat"], 19 / FPS
    for k in range(20, 110):  # 3 s without depth, level flight, the accelerometer reads gravity
        out = rig.step(_frame(0.0), depth_value=np.nan)
    np.testing.assert_allclose(out["v_hat"], v_last, atol=1e-9)
    np.testing.assert_allclose(v_last, [SPEED, 0, 0], atol=0.01)
    assert out["valid"][0] == 0.0 and out["odometry_failures"][0] == 90
    since = 109 / FPS - t_trusted
    assert out["time_since_frame"][0] == pytest.approx(since)
    p = rig.system.params
    expected = np.sqrt(p.sigma_odometry_mps ** 2 + p.accel_noise_std_mps2 ** 2 * since * IMU_DT
                       + (p.accel_bias_uncertainty_mps2 * since) ** 2)
    assert out["sigma_v"][0] == pytest.approx(expected)


def test_propagation_turns_the_velocity_with_the_yaw():
    # H yaws with the vehicle: a constant world velocity turns by -psi_dot t in H
    rig = Rig(**NO_BIAS_LEARNING)
    for k in range(20):
        v_last = rig.step(_frame(k * 1.0))["v_hat"]
    psi_dot = 0.6
    rig.inputs(omega=[0.0, 0.0, psi_dot], phi_theta=[0.0, 0.0])
    for k in range(20, 35):
        out = rig.step(np.full((H, W), 128, np.uint8))
    # the yaw the 500 Hz preintegration summed up to this frame (0 before the turn)
    turn = rig.context.get_abstract_state(0).get_value().value.imu_last[0]
    assert turn == pytest.approx(psi_dot * 15 / FPS, rel=0.05)
    c, s = np.cos(turn), np.sin(turn)
    np.testing.assert_allclose(out["v_hat"], [c * v_last[0] + s * v_last[1],
                                              -s * v_last[0] + c * v_last[1], v_last[2]], atol=1e-9)


def test_the_acceleration_bias_is_learnt_and_removed():
    # the accelerometer reads 0.2 m/s^2 forward while the camera sees a constant velocity
    rig = Rig(bias_time_constant_s=2.0)
    rig.inputs(omega=np.zeros(3), phi_theta=np.zeros(2), a_m=(0.2, 0.0, -9.81))
    out = _fly_right(rig, SPEED, 240)  # 8 s = 4 tau_b
    assert out["accel_bias_hat"][0] == pytest.approx(0.2, abs=0.01)
    for k in range(240, 270):  # 1 s textureless: the bias estimate keeps the velocity
        out = rig.step(np.full((H, W), 128, np.uint8))
    assert abs(out["v_hat"][0] - SPEED) < 0.03
    unlearnt = 0.2 * 30 / FPS  # the drift without the bias estimate
    assert abs(out["v_hat"][0] - SPEED) < unlearnt / 5


def test_the_yaw_rate_bias_is_learnt_from_the_camera_rotation():
    """The gyro reads a yaw rate the images do not show; fed back as the attitude filter
    does (omega_hat = omega_m - b_psi), the estimate converges to the gyro's bias, and a
    frame pair beyond the innovation gate teaches nothing."""
    bias, tau = 0.03, 1.0
    rig = Rig(yaw_rate_bias_time_constant_s=tau)
    out = rig.step(_frame(0.0))
    for k in range(1, 180):  # 6 s = 6 tau
        rig.inputs(omega=[0.0, 0.0, bias - out["psi_dot_bias_hat"][0]], phi_theta=[0.0, 0.0])
        out = rig.step(_frame(k * 1.0))
    assert out["psi_dot_bias_hat"][0] == pytest.approx(bias, abs=0.003)
    assert out["valid"][0] == 1.0
    # the update by hand: b_psi + error / tau, nothing beyond the 0.02 rad gate, bounded
    estimate = np.zeros(11)
    rig.system._learn_yaw_rate_bias(estimate, 0.01)
    assert estimate[10] == pytest.approx(0.01 / tau)
    rig.system._learn_yaw_rate_bias(estimate, 0.03)
    assert estimate[10] == pytest.approx(0.01 / tau)
    for _ in range(20):
        rig.system._learn_yaw_rate_bias(estimate, 0.019)
    assert estimate[10] == rig.system.params.max_yaw_rate_bias_radps


def test_the_yaw_rate_bias_is_not_learnt_when_off():
    rig = Rig(yaw_rate_bias_time_constant_s=None)
    rig.inputs(omega=[0.0, 0.0, 0.03], phi_theta=[0.0, 0.0])
    out = _fly_right(rig, SPEED, 30)
    assert out["psi_dot_bias_hat"][0] == 0.0


@pytest.mark.parametrize("aided", [True, False])
def test_drag_aiding_bounds_the_drift_of_a_blank_view(aided):
    """Flying at 0.4 m/s along x_Q (= x_C here): the accelerometer reads the drag
    -(k/m) 0.4 in x and the tilt that balances it. For 3 s the view is blank and the
    tilt estimate is 1 deg off, so the IMU alone sees a 0.17 m/s^2 deceleration that is
    not there: it drifts by 0.5 m/s; the drag keeps the estimate within r tau of the truth."""
    k_over_m = 0.25
    a_m = (-k_over_m * SPEED, 0.0, -9.81)
    balance = -math.atan2(k_over_m * SPEED, 9.81)  # theta with a_H = 0
    rig = Rig(drag=k_over_m if aided else None, **NO_BIAS_LEARNING)
    rig.inputs(omega=np.zeros(3), phi_theta=[0.0, balance], a_m=a_m)
    _fly_right(rig, SPEED, 60)
    rig.inputs(omega=np.zeros(3), phi_theta=[0.0, balance + math.radians(1.0)], a_m=a_m)
    blank = np.full((H, W), 128, np.uint8)
    out = [rig.step(blank) for _ in range(90)][-1]
    error = abs(out["v_hat"][0] - SPEED)
    assert out["valid"][0] == 0.0
    if aided:
        assert error < 0.2  # the complementary filter's lag r tau = 0.17 m/s
    else:
        assert error > 0.4  # 0.17 m/s^2 for 3 s


@pytest.mark.parametrize("aided", [True, False])
def test_floor_aiding_holds_the_vertical_velocity_of_a_blank_view(aided):
    """Hovering at a constant height, the view goes blank and the accelerometer's z reads
    0.1 m/s^2 too much: the IMU alone drifts down at 0.1 m/s^2; the floor's depth, which
    stays 1.0 m, keeps v_z near 0. A jump of the floor's depth (a desk below) only
    re-references it."""
    rig = Rig(floor_aiding_rad_per_s=1.5 if aided else None, **NO_BIAS_LEARNING)
    for _ in range(20):
        rig.step(_frame(0.0))
    rig.diagram.GetInputPort("floor_point").FixValue(rig.root, [0.0, 0.0, 1.0, 1.0])
    rig.inputs(omega=np.zeros(3), phi_theta=np.zeros(2), a_m=(0.0, 0.0, -9.81 + 0.1))
    blank = np.full((H, W), 128, np.uint8)
    out = [rig.step(blank) for _ in range(90)][-1]
    if aided:
        assert abs(out["v_hat"][2]) < 0.04  # the bias is being learnt: 0.026 after 3 s
    else:
        assert out["v_hat"][2] == pytest.approx(0.3, abs=0.02)
    before = out["v_hat"][2]
    rig.diagram.GetInputPort("floor_point").FixValue(rig.root, [0.0, 0.0, 0.4, 1.0])  # 0.6 m nearer
    out = rig.step(blank)
    assert abs(out["v_hat"][2] - before) < 0.01  # no kick from the jump


def _room_depth(x_C: float) -> np.ndarray:
    """Depth of a room (floor 1 m below, a wall 3 m ahead, walls 0.6 m to the left and
    1.2 m to the right of the start, in C_0) seen from a camera moved by ``x_C`` along x_C."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    ray_x, ray_y = (u - K[0, 2]) / F, (v - K[1, 2]) / F  # ray (x, y, 1) in C
    with np.errstate(divide="ignore"):
        hits = [np.where(ray_y > 0, 1.0 / ray_y, np.inf), np.full((H, W), 3.0),
                np.where(ray_x < 0, (-0.6 - x_C) / ray_x, np.inf),
                np.where(ray_x > 0, (1.2 - x_C) / ray_x, np.inf)]
    return np.minimum.reduce(hits).astype(np.float32)


@pytest.mark.parametrize("weight, fallback", [(2000.0, False), (None, True), (None, False)])
def test_a_blank_view_of_a_room_is_tracked_by_its_depth(weight, fallback):
    """Texture lost in flight, the room's shape still seen: the joint alignment's depth
    term (or, photometric alone, the depth fallback) keeps a valid v_hat (neither: every
    blank frame fails and the estimate runs on the IMU). The first blank frame fails
    either way: its reference, the last textured frame, is a plane."""
    rig = Rig(depth_fallback=fallback, depth_weight_dn_per_m=weight, **NO_BIAS_LEARNING)
    fallback = fallback or weight is not None
    _fly_right(rig, SPEED, 15)
    blank = np.full((H, W), 128, np.uint8)
    outs = [rig.step(blank, _room_depth(k * SPEED / FPS)) for k in range(15, 40)]
    failures = outs[-1]["odometry_failures"][0]
    if fallback:
        assert sum(o["valid"][0] for o in outs) >= 22 and failures <= 3
        assert all(o["valid"][0] == 1.0 for o in outs[-5:])
        np.testing.assert_allclose(outs[-1]["v_hat"], [SPEED, 0.0, 0.0], atol=0.02)
    else:
        assert all(o["valid"][0] == 0.0 for o in outs) and failures == 25


def test_a_blank_view_of_one_plane_is_not_tracked_by_depth():
    """A plane does not fix the motion along it: the fallback refuses it."""
    rig = Rig(**NO_BIAS_LEARNING)
    for _ in range(10):
        out = rig.step(np.full((H, W), 128, np.uint8))
    assert out["valid"][0] == 0.0


def test_a_wrong_relock_is_rejected_and_consistent_frames_restore_trust():
    rig = Rig(**NO_BIAS_LEARNING)
    px = F * SPEED / (Z * FPS)
    for k in range(20):
        v_last = rig.step(_frame(k * px))["v_hat"]
    for k in range(20, 35):  # 0.5 s textureless: older than max_reference_age_s
        out = rig.step(np.full((H, W), 128, np.uint8))
    sigma_gap = out["sigma_v"][0]
    # frames that move backwards at 1.2 m/s: tracked, but far from the IMU's 0.4 m/s
    failures = out["odometry_failures"][0]
    for k in range(35, 45):
        out = rig.step(_frame(300 - (k - 35) * 3 * px))
        assert out["valid"][0] == 0.0
        np.testing.assert_allclose(out["v_hat"], v_last, atol=1e-9)
    assert out["odometry_failures"][0] == failures + 10
    assert out["sigma_v"][0] > sigma_gap
    # then frames consistent with the IMU: the first re-initialises, then accepted
    outs = [rig.step(_frame(k * px)) for k in range(45, 52)]
    assert outs[0]["valid"][0] == 0.0
    assert all(o["valid"][0] == 1.0 for o in outs[2:])
    np.testing.assert_allclose(outs[-1]["v_hat"], [SPEED, 0, 0], atol=0.03)
    p = rig.system.params
    assert outs[-1]["sigma_v"][0] == pytest.approx(p.sigma_odometry_mps)
    assert outs[-1]["time_since_frame"][0] == 0.0


@pytest.mark.parametrize("field, value", [("sigma_odometry_mps", 0.0), ("recovery_frames", 0),
                                          ("recovery_gate_chi2", float("nan")),
                                          ("accel_bias_uncertainty_mps2", -1.0),
                                          ("yaw_rate_bias_time_constant_s", 0.0),
                                          ("yaw_innovation_gate_rad", -1.0)])
def test_invalid_health_parameters_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        RgbdOdometryParams(**{field: value}).validate()


def test_memory_is_replaced_never_mutated():
    """Each frame sets a new memory and leaves the previous one (and its arrays) as it
    was: what makes sharing it between copies of the State, instead of deep-copying the
    reference pyramid, safe."""
    rig = Rig()
    snapshots = []
    for k in range(8):
        rig.step(_frame(k * 1.0))
        held = rig.context.get_abstract_state(0).get_value()
        memory = held.value
        fields = {name: np.copy(value) if isinstance(value, np.ndarray) else value
                  for name, value in vars(memory).items()}
        snapshots.append((memory, fields))
    assert len({id(memory) for memory, _ in snapshots}) == len(snapshots)
    for memory, fields in snapshots:
        for name, value in vars(memory).items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, fields[name], err_msg=name)
            else:
                assert value is fields[name], name
    assert copy.deepcopy(held) is held and held.value is memory


def test_relative_motion_carries_each_alignment_with_its_capture_times():
    # the whole-state filter's measurement: T_{C_k C_r} of frame k to its reference
    rig = Rig()
    _fly_right(rig, SPEED, 10)
    motion = rig.system.GetOutputPort("relative_motion").Eval(rig.context)
    t_r, t_k, p, log_R, by_depth = motion[0], motion[1], motion[2:5], motion[5:8], motion[8]
    assert (t_r, t_k) == pytest.approx((8 / FPS, 9 / FPS))
    # the camera moved SPEED / FPS along +x_C: C_r's origin is behind it along x
    np.testing.assert_allclose(p, [-SPEED / FPS, 0.0, 0.0], atol=3e-4)
    np.testing.assert_allclose(log_R, 0.0, atol=1e-3)
    assert by_depth == 0.0
    rig.step(np.full((H, W), 128, np.uint8), depth_value=np.nan)  # neither texture nor depth
    assert np.array_equal(rig.system.GetOutputPort("relative_motion").Eval(rig.context), motion)
