"""The odometry velocity block (paper Sec. IV, eqs. 10-13) on synthetic RGB-D frames of
a textured plane: a known camera translation becomes the right ^H v_hat_Q (lever arm
and attitude included), and bad frames are flagged, counted and never NaN."""

import copy

import cv2
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from systems.frames import R_x
from systems.dense_odometry import DenseOdometryParams
from systems.rgbd_odometry import RgbdOdometry, RgbdOdometryParams

W, H, F, Z, FPS = 160, 120, 150.0, 2.0, 30.0
SPEED = 0.4  # m/s along x_C: exactly F SPEED / (Z FPS) = 1 px per frame (no resampling blur)
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])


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
    """One RgbdOdometry stepped frame by frame with fixed inputs."""

    def __init__(self, R_QC=np.eye(3), p_QC=np.zeros(3), gyro_initial_guess=True):
        # these small images are tracked down to full resolution
        params = RgbdOdometryParams(dense=DenseOdometryParams(finest_level=0),
                                    gyro_initial_guess=gyro_initial_guess)
        self.system = RgbdOdometry(params, K, W, H, 1 / FPS, 0.0, R_QC, p_QC)
        self.simulator = Simulator(self.system)
        self.context = self.simulator.get_mutable_context()
        self.inputs(omega=np.zeros(3), phi_theta=np.zeros(2))
        self.k = 0

    def inputs(self, omega, phi_theta, a_m=(0.0, 0.0, -9.81)):
        for name, value in (("omega_hat", omega), ("phi_theta_hat", phi_theta), ("a_m", a_m)):
            self.system.GetInputPort(name).FixValue(self.context, np.asarray(value, dtype=float))

    def step(self, gray, depth_value=Z):
        color = ImageRgba8U(W, H)
        color.mutable_data[:, :, :3] = gray[:, :, None]
        color.mutable_data[:, :, 3] = 255
        depth = ImageDepth32F(W, H)
        depth.mutable_data[:] = depth_value
        self.system.GetInputPort("color_image").FixValue(self.context, color)
        self.system.GetInputPort("depth_image").FixValue(self.context, depth)
        self.simulator.AdvanceTo((self.k + 0.5) / FPS)  # fires the frame event at k / FPS
        self.k += 1
        return {name: self.system.GetOutputPort(name).Eval(self.context).copy()
                for name in ("v_hat", "valid", "odometry_failures")}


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


def test_long_outage_decays_to_zero():
    rig = Rig()
    for k in range(20):
        rig.step(_frame(k * 1.0))
    for _ in range(90):  # 3 s without depth: IMU bridge for 1 s, then decay (0.5 s)
        out = rig.step(_frame(0.0), depth_value=np.nan)
    assert np.linalg.norm(out["v_hat"]) < SPEED * np.exp(-3.0)
    assert out["odometry_failures"][0] == 90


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
