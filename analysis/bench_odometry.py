"""Benchmark: our dense RGB-D odometry (systems/dense_odometry.py, Kerl et al. 2013)
against OpenCV's ``cv2.Odometry`` (RGB_DEPTH, COMMON) on the same rendered frames.

    python -m analysis.bench_odometry --json [--frames 360] [--seed 0] [--gyro-init]
                                      [--sequences arena office_plain_wall ...] [--depth-weight 2000]

The default camera (240x320 portrait, 58 deg vertical FOV) is mounted on the vehicle
(X_BC of systems/frames.py, 45 deg right, 30 deg down, ^Q p_C = [0.11, 0.11, 0.03]) and
flown along a known smooth trajectory through each of :data:`SEQUENCES`:

* ``arena``: the arena at ~1 m height, a horizontal Lissajous path (speed <= 0.95 m/s),
  the operator's yaw rate 0.45 rad/s plus the pan-scanning sinusoid 0.5 sin(t)
  (<= 0.95 rad/s); every surface textured;
* ``office_plain_wall``: the office (our second room), its east wall covered by a plain
  grey panel: the camera flies along it 1.4 m away, panning +-0.35 rad, so the view holds
  the carpet and that near-uniform wall (two planes, one of them textureless), and on
  the turns the textured corner walls;
* ``arena_low_wall``: the arena with a plain panel over the north wall, flown at it
  and along it: the upper part of the image near-uniform, the lower the floor; closer
  (1.2-2 m) and faster than the office.

Roll/pitch come from the horizontal acceleration (as a quadrotor tilts). Frames are
rendered at 30 Hz by setting a free body's pose and evaluating a Drake RgbdSensor (no
simulation); depth is corrupted by ``corrupt_depth`` (seeded per frame). All frames are
rendered first; only the odometry calls are timed.

Metrics per method and sequence: RPE as in the TUM RGB-D benchmark (for every pair of
frames 1 s apart, the error of the estimated relative camera motion, obtained by
chaining a method's frame-to-frame estimates; a failed frame counts as identity motion
and as a failure, against the true one: RMSE of its translation [m/s] and rotation angle
[deg/s]); the median over consecutive pairs of the translation error [mm]; the median
time per frame [ms], the methods alternating frame by frame (one core's load changes
then weigh on both alike); ``ours_vs_opencv`` the ratios, ``ours_at_most_opencv_everywhere``
whether ours is at most OpenCV's on the three errors and at most half its time on
every sequence.

The renderer (:class:`ArenaCamera`) is also used by tests/test_dense_odometry.py.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from dataclasses import dataclass, field
from typing import Callable

import cv2
import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from systems.dense_odometry import DenseOdometryParams, prepare_frame, rotation_angle
from systems.depth_noise import DepthNoiseParams, corrupt_depth
from systems.frames import R_BQ, R_QC, R_WQ, X_BC, v_H_from_v_W
from systems.rgbd_alignment import align_frames
from systems.rgbd_odometry import RgbdOdometryParams
from uavdiagram.config import CameraSettings
from uavdiagram.rendering import add_render_engine
from uavdiagram.world import WorldConfig, add_world

FPS = 30.0
GRAVITY = 9.81


class ArenaCamera:
    """A world of ``add_world`` (the arena unless ``world`` says otherwise) seen by one
    Drake RgbdSensor on a free body.

    ``X_BC``: camera pose in the carrier body (identity: the body *is* the camera).
    ``plain_box``: optional (X_WG, size) of an untextured grey box added to the world;
    ``plain_boxes``: more of them.
    """

    def __init__(self, camera: CameraConfig | None = None, X_BC: RigidTransform | None = None,
                 plain_box: tuple[RigidTransform, tuple[float, float, float]] | None = None,
                 texture_seed: int = 0, world: WorldConfig | None = None, plain_boxes: tuple = ()):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        world = world or WorldConfig(texture_seed=texture_seed)
        add_world(plant, Parser(plant), world)
        carrier = plant.AddModelInstance("camera_carrier")
        self.body = plant.AddRigidBody("camera_carrier", carrier,
                                       SpatialInertia.SolidBoxWithMass(0.1, 0.05, 0.05, 0.05))
        boxes = ((plain_box,) if plain_box is not None else ()) + tuple(plain_boxes)
        for i, (X_WG, size) in enumerate(boxes):
            plant.RegisterVisualGeometry(plant.world_body(), X_WG, Box(*size), f"plain_box_{i}",
                                         np.array([0.6, 0.6, 0.6, 1.0]))
        plant.Finalize()
        camera = camera or CameraSettings().rgbd
        camera.renderer_name = add_render_engine(scene_graph, camera.renderer_name)
        color, depth = camera.MakeCameras()
        self.K = np.array(color.core().intrinsics().intrinsic_matrix())
        parent = plant.GetBodyFrameIdOrThrow(self.body.index())
        self.sensor = builder.AddSystem(RgbdSensor(parent, X_BC or RigidTransform(), color, depth))
        builder.Connect(scene_graph.get_query_output_port(), self.sensor.query_object_input_port())
        self.plant = plant
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self._plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self._sensor_context = self.sensor.GetMyContextFromRoot(self.context)

    def render(self, X_WB: RigidTransform) -> tuple[np.ndarray, np.ndarray]:
        """(grey uint8 image, depth float32 [m], Drake's 0/inf markers kept) at body pose X_WB."""
        self.plant.SetFreeBodyPose(self._plant_context, self.body, X_WB)
        rgba = self.sensor.color_image_output_port().Eval(self._sensor_context).data
        depth = self.sensor.depth_image_32F_output_port().Eval(self._sensor_context).data[..., 0].copy()
        return cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY), depth


# --------------------------------------------------------------------------- sequences


def arena_trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(^W p of the vehicle [m] (N, 3), yaw psi [rad] (N,)) at times t [s]."""
    x = -1.5 + 1.4 * np.sin(0.5 * t)
    y = 1.5 + 0.8 * np.sin(0.8 * t)
    z = 1.0 + 0.1 * np.sin(0.7 * t)
    # operator's yaw rate 0.45 rad/s + pan-scanning 0.5 sin(t) (Sec. III, A = 0.5, omega = 1)
    psi = 0.45 * t + 0.5 * (1.0 - np.cos(t))
    return np.column_stack([x, y, z]), psi


#: NED yaw psi that points the camera (45 deg right of the nose) along -y_W (east)
_CAMERA_EAST = np.radians(45.0)
#: ... along +x_W (north)
_CAMERA_NORTH = np.radians(-45.0)


def office_wall_trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Along the office's east wall (y = -3 m) 1.4 m from it, there and back over 4.4 m
    (beside the desks, never over one: nearer than 0.5 m the depth camera sees nothing),
    the camera at it, panning +-0.35 rad at 1 rad/s."""
    x = -2.2 * np.cos(0.25 * t)
    y = np.full_like(t, -1.6)
    z = 1.0 + 0.1 * np.sin(0.6 * t)
    psi = _CAMERA_EAST + 0.35 * np.sin(t)
    return np.column_stack([x, y, z]), psi


def arena_wall_trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In front of the arena's north wall (x = 5 m), 1.2-2 m from it, sliding along it
    and back, the camera at it, panning +-0.4 rad at 1.1 rad/s."""
    x = 3.4 - 0.4 * np.cos(0.6 * t)
    y = 2.0 * np.sin(0.35 * t)
    z = 1.0 + 0.15 * np.sin(0.5 * t)
    psi = _CAMERA_NORTH + 0.4 * np.sin(1.1 * t)
    return np.column_stack([x, y, z]), psi


@dataclass(frozen=True)
class Sequence:
    """A benchmark sequence: a world, plain (untextured) panels added to it, a trajectory."""

    world: WorldConfig
    trajectory: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    plain_boxes: tuple = field(default=())


SEQUENCES = {
    "arena": Sequence(WorldConfig(), arena_trajectory),
    "office_plain_wall": Sequence(WorldConfig(model="models/office.sdf"), office_wall_trajectory,
                                  ((RigidTransform([0.0, -2.99, 1.4]), (7.9, 0.01, 2.8)),)),
    "arena_low_wall": Sequence(WorldConfig(), arena_wall_trajectory,
                               ((RigidTransform([4.99, 0.0, 1.5]), (0.01, 10.0, 3.0)),)),
}


def vehicle_poses(t: np.ndarray, trajectory=arena_trajectory) -> list[RigidTransform]:
    """X_WB of the Drake body along ``trajectory``: position, yaw, and roll/pitch tilting
    the thrust toward the horizontal acceleration (thrust along -z_Q)."""
    p, psi = trajectory(t)
    h = 1e-3
    a_W = (trajectory(t + h)[0] - 2 * p + trajectory(t - h)[0]) / h**2
    poses = []
    for k in range(len(t)):
        a_H = v_H_from_v_W(a_W[k], psi[k])  # NED, yaw-aligned
        theta = np.arctan2(-a_H[0], GRAVITY)
        phi = np.arctan2(a_H[1] * np.cos(theta), GRAVITY)
        R_WB = R_WQ(phi, theta, psi[k]) @ R_BQ  # R_B^W = R_Q^W R_B^Q
        poses.append(RigidTransform(RotationMatrix(R_WB), p[k]))
    return poses


# --------------------------------------------------------------------------- metrics


def relative_pose_error(true_poses: list[np.ndarray], est_poses: list[np.ndarray], delta: int,
                        dt: float) -> tuple[float, float]:
    """TUM RPE over windows of `delta` frames: RMSE translation [m/s] and rotation [deg/s]."""
    trans, rot = [], []
    for i in range(len(true_poses) - delta):
        P = np.linalg.inv(true_poses[i]) @ true_poses[i + delta]
        Q = np.linalg.inv(est_poses[i]) @ est_poses[i + delta]
        E = np.linalg.inv(Q) @ P
        trans.append(np.linalg.norm(E[:3, 3]))
        rot.append(rotation_angle(E[:3, :3]))
    window = delta * dt
    return (float(np.sqrt(np.mean(np.square(trans)))) / window,
            float(np.degrees(np.sqrt(np.mean(np.square(rot))))) / window)


def chain(relative: list[np.ndarray], start: np.ndarray) -> list[np.ndarray]:
    """Camera poses from T_cur_ref estimates: X_W_Ck = X_W_Ck-1 T_cur_ref^-1."""
    poses = [start]
    for T in relative:
        poses.append(poses[-1] @ np.linalg.inv(T))
    return poses


def pair_translation_errors(true_poses: list[np.ndarray], relative: list[np.ndarray]) -> np.ndarray:
    """|t_est - t_true| of each consecutive pair's T_cur_ref [m]."""
    return np.array([np.linalg.norm(T[:3, 3] - (np.linalg.inv(true_poses[k + 1]) @ true_poses[k])[:3, 3])
                     for k, T in enumerate(relative)])


def _summary(times, relative, failures, true_poses, dt) -> dict:
    trans, rot = relative_pose_error(true_poses, chain(relative, true_poses[0]), int(round(1.0 / dt)), dt)
    pair = pair_translation_errors(true_poses, relative)
    return {"ms_per_frame_median": round(1e3 * float(np.median(times)), 2), "rpe_trans_mps": round(trans, 4),
            "rpe_rot_dps": round(rot, 3), "pair_trans_median_mm": round(1e3 * float(np.median(pair)), 3),
            "failures": int(failures)}


# --------------------------------------------------------------------------- runs


def render_sequence(n_frames: int, seed: int, sequence: Sequence = SEQUENCES["arena"]):
    """Rendered grey images, noisy depths, true camera poses X_W_C (4x4) and K."""
    settings = CameraSettings()
    R = R_QC(np.radians(settings.yaw_right_deg), np.radians(settings.pitch_down_deg))
    X_BC_ = X_BC(R, settings.p_QC_m)
    camera = ArenaCamera(settings.rgbd, X_BC_, world=sequence.world, plain_boxes=sequence.plain_boxes)
    t = np.arange(n_frames) / FPS
    noise = DepthNoiseParams(seed=seed)
    grays, depths, poses = [], [], []
    for k, X_WB in enumerate(vehicle_poses(t, sequence.trajectory)):
        gray, depth = camera.render(X_WB)
        grays.append(gray)
        depths.append(corrupt_depth(depth, noise, np.random.default_rng([seed, k])))
        poses.append((X_WB @ X_BC_).GetAsMatrix4())
    return grays, depths, poses, camera.K


def gyro_initial_guesses(poses: list[np.ndarray], rng: np.random.Generator, noise_rad_s: float) -> list:
    """Rotation-only T_init per pair from a simulated gyro: the true mean camera rate
    over the frame interval plus white noise of `noise_rad_s` [rad/s] per axis."""
    guesses = [None]
    for k in range(1, len(poses)):
        R_true = poses[k][:3, :3].T @ poses[k - 1][:3, :3]  # R_cur_ref
        rvec = cv2.Rodrigues(R_true)[0].ravel() + rng.normal(0.0, noise_rad_s / FPS, 3)
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        guesses.append(T)
    return guesses


def ours_step(K: np.ndarray, params: RgbdOdometryParams, guesses=None):
    """A step function of our odometry's alignment as the loop flies it
    (``rgbd_alignment.align_frames``: photometric and depth residuals together by
    default), frame to frame: (gray, depth, k) -> (T_cur_ref or None, valid, iterations)."""
    reference = None

    def step(gray, depth, k):
        nonlocal reference
        frame = prepare_frame(gray, depth, K, params.dense)
        guess = np.eye(4) if guesses is None or guesses[k] is None else guesses[k]
        result = None if reference is None else align_frames(
            reference, frame, params.dense, params.depth, params.depth_fallback, params.depth_weight_dn_per_m,
            guess)[0]
        reference = frame
        return (None, False, 0) if result is None else (result.T_cur_ref, result.valid, result.iterations)
    return step


def opencv_odometry(K: np.ndarray):
    settings = cv2.OdometrySettings()
    settings.setCameraMatrix(K.astype(np.float32))
    return cv2.Odometry(cv2.OdometryType_RGB_DEPTH, settings, cv2.OdometryAlgoType_COMMON)


def opencv_depth(depth: np.ndarray) -> np.ndarray:
    """OpenCV wants float32 metres; invalid pixels as 0 (see the module's notes)."""
    return np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


def opencv_step(K: np.ndarray):
    """A step function of OpenCV's RGB_DEPTH odometry (as :func:`ours_step`); the depth's
    conversion to OpenCV's convention is not timed."""
    odometry = opencv_odometry(K)
    previous = None

    def step(gray, depth, k):
        nonlocal previous
        frame = cv2.OdometryFrame(depth=depth, image=gray)
        result = (None, False, 0)
        if previous is not None:
            odometry.prepareFrames(previous, frame)
            ok, Rt = odometry.compute(previous, frame)
            valid = bool(ok) and np.all(np.isfinite(Rt))
            result = (np.asarray(Rt, dtype=float), valid, 0)
        previous = frame
        return result
    return step


def run_interleaved(grays, steps: dict) -> dict:
    """Each of ``steps`` (name -> (step function, its depth images)) over the frames,
    the methods alternating on every frame (the first one first on even frames), so that
    the machine's load changes weigh on all alike. Per name: (times, relative motions,
    failures, iterations); a failed frame counts as identity motion."""
    out = {name: ([], [], 0, []) for name in steps}
    names = list(steps)
    for k, gray in enumerate(grays):
        for name in (names if k % 2 == 0 else names[::-1]):
            step, method_depths = steps[name]
            start = time.perf_counter()
            T, valid, iterations = step(gray, method_depths[k], k)
            elapsed = time.perf_counter() - start
            if T is None:
                continue
            times, relative, failures, its = out[name]
            times.append(elapsed)
            its.append(iterations)
            relative.append(T if valid else np.eye(4))
            out[name] = (times, relative, failures + (not valid), its)
    return out


def bench(n_frames: int = 360, seed: int = 0, params: RgbdOdometryParams | None = None,
          gyro: bool = False, sequence: Sequence = SEQUENCES["arena"]) -> dict:
    """Both methods on one sequence's frames."""
    params = params or RgbdOdometryParams()
    cv2.setRNGSeed(seed)
    grays, depths, poses, K = render_sequence(n_frames, seed, sequence)
    dt = 1.0 / FPS
    h, w = grays[0].shape
    steps = {"ours": (ours_step(K, params), depths), "opencv": (opencv_step(K), [opencv_depth(d) for d in depths])}
    if gyro:
        guesses = gyro_initial_guesses(poses, np.random.default_rng(seed), noise_rad_s=np.radians(0.5))
        steps["ours_gyro_init"] = (ours_step(K, params, guesses), depths)
    runs = run_interleaved(grays, steps)
    report = {"frames": n_frames, "resolution": f"{w}x{h}"}
    for name, run in runs.items():
        report[name] = _summary(*run[:3], poses, dt)
        if name != "opencv":
            report[name]["iterations_median"] = float(np.median(run[3]))
    report["ours_vs_opencv"] = {key: round(report["ours"][key] / report["opencv"][key], 3)
                                for key in ("rpe_trans_mps", "rpe_rot_dps", "pair_trans_median_mm",
                                            "ms_per_frame_median") if report["opencv"][key] > 0}
    return report


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON only (the default output)")
    parser.add_argument("--frames", type=int, default=360, help="frames at 30 Hz (>= 2)")
    parser.add_argument("--seed", type=int, default=0, help="depth-noise seed")
    parser.add_argument("--gyro-init", action="store_true",
                        help="also run ours with a gyro rotation as initial guess")
    parser.add_argument("--finest-level", type=int, default=DenseOdometryParams.finest_level)
    parser.add_argument("--num-levels", type=int, default=DenseOdometryParams.num_levels)
    parser.add_argument("--sequences", nargs="+", choices=sorted(SEQUENCES), default=list(SEQUENCES),
                        help="sequences to run (default: all)")
    parser.add_argument("--depth-weight", type=float, default=RgbdOdometryParams.depth_weight_dn_per_m,
                        help="lambda of the joint alignment [grey levels/m]; 0: photometric alone")
    args = parser.parse_args(argv)
    if args.frames < 2:
        parser.error("--frames must be >= 2")
    if not args.depth_weight >= 0:
        parser.error("--depth-weight must be >= 0")
    params = RgbdOdometryParams(dense=DenseOdometryParams(finest_level=args.finest_level, num_levels=args.num_levels),
                                depth_weight_dn_per_m=args.depth_weight or None)
    report = {"sequences": {name: bench(args.frames, args.seed, params, args.gyro_init, SEQUENCES[name])
                            for name in args.sequences}}
    report["ours_at_most_opencv_everywhere"] = all(
        all(ratio <= 1.0 for key, ratio in r["ours_vs_opencv"].items() if key != "ms_per_frame_median")
        and r["ours_vs_opencv"].get("ms_per_frame_median", 0.0) <= 0.5 for r in report["sequences"].values())
    report["params"] = {"finest_level": params.dense.finest_level, "num_levels": params.dense.num_levels,
                        "depth_weight_dn_per_m": params.depth_weight_dn_per_m}
    report["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(),
                         "opencv": cv2.__version__}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
