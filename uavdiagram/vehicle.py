"""The quadrotor plant: MultibodyPlant body, four Drake Propellers with a first-order
motor lag, rotor drag, and Drake's ideal Accelerometer and Gyroscope (paper Sec. II).

Rotor drag (paper Sec. IV via ref. [18], Martin and Salauen): the rotors of a moving
quadrotor produce a force roughly proportional to the air velocity, f = -k_drag v,
which is what a real accelerometer measures horizontally in flight (not the gravity
direction alone). Taken isotropic, the force is linear in the plant state
(^W f = -k_drag ^W v), so a Drake ``MatrixGain`` from the state to the plant's applied
generalized force models it in C++, with no per-step Python and AutoDiff-ready.
"""


import math
from dataclasses import dataclass, field

import numpy as np

from pydrake.geometry import Role
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant, Propeller, PropellerInfo
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LinearSystem, MatrixGain
from pydrake.systems.sensors import Accelerometer, Gyroscope

from systems.frames import R_BQ, R_QC, X_BC
from systems.velocity_tracker import VehicleNominal
from uavdiagram.model_mismatch import DrawnMismatch, thrust_scale
from uavdiagram.world import SCENARIOS_DIR

#: rotor frames of the SDF, in the order of the tracker's mixer outputs
ROTOR_FRAMES = ("rotor_front", "rotor_left", "rotor_back", "rotor_right")
#: reaction-moment sign of each rotor about +z_B (front/back and left/right counter-rotate)
ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0)
#: height of the body origin above the feet's contact points in the SDF [m]
FOOT_DEPTH_M = 0.12


@dataclass
class VehicleConfig:
    """The quadrotor model and its actuators (Sec. II: MK-Quadro)."""

    model: str = "models/quadrotor.sdf"
    """SDF of the vehicle, relative to the scenarios/ directory."""
    initial_position_m: list[float] = field(default_factory=lambda: [-4.0, -1.5, 0.0])
    """Initial ^W p of the vehicle's feet centre on the floor [m] (z = 0: resting)."""
    initial_yaw_deg: float = 0.0
    """Initial yaw psi [deg]."""
    moment_ratio_m: float = 0.016
    """Rotor reaction torque per unit thrust [N m / N] (10-inch propellers)."""
    max_thrust_per_rotor_N: float = 4.5
    """Largest thrust of one rotor [N] (thrust-to-weight ~1.8)."""
    motor_time_constant_s: float = 0.03
    """First-order lag of a rotor's thrust behind its command [s]."""
    k_drag: float = 0.25
    """Linear rotor-drag coefficient [N s/m] (~0.25 1/s on a 1 kg vehicle, ref. [18])."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        if len(self.initial_position_m) != 3 or not all(math.isfinite(x) for x in self.initial_position_m):
            raise ValueError(f"vehicle.initial_position_m needs 3 finite entries, got {self.initial_position_m!r}")
        if not math.isfinite(self.initial_yaw_deg):
            raise ValueError(f"vehicle.initial_yaw_deg must be finite, got {self.initial_yaw_deg!r}")
        for name, lowest, included in (("k_drag", 0.0, True), ("moment_ratio_m", 0.0, True),
                                       ("motor_time_constant_s", 0.0, False),
                                       ("max_thrust_per_rotor_N", 0.0, False)):
            value = getattr(self, name)
            if not (math.isfinite(value) and (value >= lowest if included else value > lowest)):
                raise ValueError(f"vehicle.{name} must be a finite number "
                                 f"{'>=' if included else '>'} {lowest:g}, got {value!r}")


@dataclass
class Vehicle:
    """Handles to the vehicle inside a diagram under construction."""

    plant: MultibodyPlant
    body: object
    model_instance: object
    propeller: Propeller
    motors: LinearSystem
    accelerometer: Accelerometer
    gyroscope: Gyroscope
    nominal: VehicleNominal
    """The tracker's model of the vehicle (with the model mismatch, if any)."""
    R_QC: np.ndarray
    p_QC: np.ndarray
    """The camera's true mounting R_C^Q, ^Q p_C (the plant's)."""
    onboard_R_QC: np.ndarray
    onboard_p_QC: np.ndarray
    """The mounting the onboard software uses (its calibration, with the mismatch, if any)."""


def mounting_R_QC(camera_settings) -> np.ndarray:
    """R_C^Q of the configured camera mounting (``CameraSettings``: yaw right, pitch down)."""
    return R_QC(np.radians(camera_settings.yaw_right_deg), np.radians(camera_settings.pitch_down_deg))


def load_vehicle(plant: MultibodyPlant, vehicle_config, camera_settings):
    """Parses the vehicle SDF into ``plant`` (before Finalize), welds the camera at its
    configured mounting. Returns (model_instance, R_C^Q, ^Q p_C)."""
    parser = Parser(plant)
    model = parser.AddModels(str(SCENARIOS_DIR / vehicle_config.model))[0]
    hide_from_camera(plant, parser.scene_graph(), model)
    R_QC_ = mounting_R_QC(camera_settings)
    p_QC = np.asarray(camera_settings.p_QC_m, dtype=float)
    body_frame = plant.GetFrameByName("body", model)
    plant.WeldFrames(body_frame, plant.GetFrameByName("camera", model), X_BC(R_QC_, p_QC))
    return model, R_QC_, p_QC


def hide_from_camera(plant: MultibodyPlant, scene_graph, model) -> None:
    """Removes the perception role of the vehicle's own visual geometry.

    The onboard camera looks 45 deg right and 30 deg down, away from the rotors: rendered
    with and without the vehicle's geometry in four poses of up to 0.4 rad of tilt, its
    depth images were identical and its colour images differed in at most 4 of 76,800
    pixels.
    Left in, every one of its geometries would be re-posed in the renderer at every
    geometry query (each 2 ms plant step), whether a frame is rendered or not.
    Illustration (Meshcat) and proximity (contact) roles are kept.
    """
    for body in plant.GetBodyIndices(model):
        for geometry in plant.GetVisualGeometriesForBody(plant.get_body(body)):
            scene_graph.RemoveRole(plant.get_source_id(), geometry, Role.kPerception)


def add_propellers_and_drag(builder: DiagramBuilder, plant: MultibodyPlant, model, vehicle_config,
                            thrust_scale: float = 1.0):
    """Drake Propellers at the SDF's rotor frames (thrust command in N per rotor, order
    of :data:`ROTOR_FRAMES`; each rotor gives ``thrust_scale`` times the command, the
    thrust constant's mismatch) and the linear rotor drag. Returns (propeller, arm lengths)."""
    body = plant.GetBodyByName("body", model)
    infos, arms = [], []
    for name, spin in zip(ROTOR_FRAMES, ROTOR_SPIN):
        X_BP = plant.GetFrameByName(name, model).GetFixedPoseInBodyFrame()
        infos.append(PropellerInfo(body.index(), X_BP, thrust_scale,
                                   thrust_scale * spin * vehicle_config.moment_ratio_m))
        arms.append(float(np.linalg.norm(X_BP.translation()[:2])))
    propeller = builder.AddNamedSystem("propellers", Propeller(infos))
    builder.Connect(propeller.get_spatial_forces_output_port(), plant.get_applied_spatial_force_input_port())
    builder.Connect(plant.get_body_poses_output_port(), propeller.get_body_poses_input_port())
    # state (q_WB, p_WB, w_WB, v_WB) -> generalized force (torque_W, force_W)
    D = np.zeros((6, 13))
    D[3:, 10:] = -vehicle_config.k_drag * np.eye(3)
    drag = builder.AddNamedSystem("rotor_drag", MatrixGain(D))
    builder.Connect(plant.get_state_output_port(model), drag.get_input_port())
    builder.Connect(drag.get_output_port(), plant.get_applied_generalized_force_input_port())
    return propeller, arms


def motor_lag(vehicle_config, period_s: float) -> LinearSystem:
    """First-order lag of each rotor's thrust behind its command, discrete at ``period_s``."""
    a = np.exp(-period_s / vehicle_config.motor_time_constant_s)
    return LinearSystem(A=a * np.eye(4), B=(1 - a) * np.eye(4), C=np.eye(4), D=np.zeros((4, 4)),
                        time_period=period_s)


def add_ideal_imu(builder: DiagramBuilder, plant: MultibodyPlant, body):
    """Drake's Accelerometer and Gyroscope on ``body`` with the axes of Q (NED)."""
    X_BS = RigidTransform(RotationMatrix(R_BQ))
    accelerometer = builder.AddNamedSystem("accelerometer", Accelerometer(
        body, X_BS, plant.gravity_field().gravity_vector()))
    gyroscope = builder.AddNamedSystem("gyroscope", Gyroscope(body, X_BS))
    for sensor in (accelerometer, gyroscope):
        builder.Connect(plant.get_body_poses_output_port(), sensor.get_body_poses_input_port())
        builder.Connect(plant.get_body_spatial_velocities_output_port(),
                        sensor.get_body_velocities_input_port())
    builder.Connect(plant.get_body_spatial_accelerations_output_port(),
                    accelerometer.get_body_accelerations_input_port())
    return accelerometer, gyroscope


def vehicle_nominal(plant: MultibodyPlant, model, vehicle_config, arms) -> VehicleNominal:
    """Mass, inertia (about the Q axes) and rotor geometry the tracker compensates with."""
    context = plant.CreateDefaultContext()
    body = plant.GetBodyByName("body", model)
    camera_body = plant.GetBodyByName("camera", model)
    J_B = plant.CalcSpatialInertia(context, body.body_frame(), [body.index(), camera_body.index()]) \
        .CalcRotationalInertia().CopyToFullMatrix3()
    J_Q = R_BQ @ J_B @ R_BQ.T
    return VehicleNominal(
        mass_kg=float(plant.CalcTotalMass(context, [model])), inertia_diag_kgm2=tuple(np.diag(J_Q)),
        arm_length_m=float(np.mean(arms)), moment_ratio_m=vehicle_config.moment_ratio_m,
        max_thrust_per_rotor_N=vehicle_config.max_thrust_per_rotor_N)


def add_actuation_and_imu(builder: DiagramBuilder, plant: MultibodyPlant, model, vehicle_config,
                          imu_period_s: float, R_QC_, p_QC, mismatch: DrawnMismatch | None = None) -> Vehicle:
    """Adds propellers, motor lag, rotor drag and the ideal IMU around a finalised plant;
    with ``mismatch`` the rotors' thrust constant, the tracker's model and the onboard
    camera calibration differ from the plant (``uavdiagram/model_mismatch.py``)."""
    body = plant.GetBodyByName("body", model)
    propeller, arms = add_propellers_and_drag(builder, plant, model, vehicle_config, thrust_scale(mismatch))
    motors = builder.AddNamedSystem("motors", motor_lag(vehicle_config, imu_period_s))
    builder.Connect(motors.get_output_port(), propeller.get_command_input_port())
    accelerometer, gyroscope = add_ideal_imu(builder, plant, body)
    nominal = vehicle_nominal(plant, model, vehicle_config, arms)
    onboard_R_QC, onboard_p_QC = R_QC_, p_QC
    if mismatch is not None:
        nominal = mismatch.nominal(nominal)
        onboard_R_QC, onboard_p_QC = mismatch.calibration(R_QC_, p_QC)
    return Vehicle(plant, body, model, propeller, motors, accelerometer, gyroscope, nominal,
                   R_QC_, p_QC, onboard_R_QC, onboard_p_QC)


def set_initial_pose(plant: MultibodyPlant, plant_context, body, vehicle_config) -> None:
    """Rests the vehicle on its feet at the configured position and yaw."""
    x, y, z = vehicle_config.initial_position_m
    X_WB = RigidTransform(RotationMatrix.MakeZRotation(-np.radians(vehicle_config.initial_yaw_deg)),
                          [x, y, z + FOOT_DEPTH_M])
    plant.SetFreeBodyPose(plant_context, body, X_WB)
