"""Builds the simulation diagram of a scenario (docs/design.md, 'How the builder is organised'):
the one module that reads the whole scenario; each helper it calls gets its own part.

    operator --> supervisor --> tracker --> motors --> propellers --> plant
                    ^    |          ^  ^                                |
                    |    +-- failsafe: tracker, haptic cue, operator view
    velocity source (v_hat, sigma_v) +  attitude filter <-- IMU model <-- Drake IMU
                                                                        |
    RgbdSensor --> depth-noise model              SceneGraph --> proximity monitor

Ground truth enters only the proximity monitor and the log (and, explicitly labelled,
the ``ideal`` velocity source).
"""


from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common import RandomGenerator
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort

from systems.command_pan_scanning import CommandPanScanning
from systems.error_state_filter import HEALTH, ErrorStateFilter, ImuSpec
from systems.flight_supervisor import FlightSupervisor
from systems.imu_preintegration import ImuPreintegration
from systems.proximity_monitor import ProximityMonitor
from systems.rgbd_odometry import RgbdOdometry
from systems.velocity_script import VelocityScript
from systems.video_writer import VideoWriter
from uavdiagram.camera import CameraFrames, add_camera
from uavdiagram.config import ScenarioConfig, is_haptic, realism_part, uses_odometry
from uavdiagram.flight_core import (OnboardEstimation, VelocitySource, add_ideal_velocity_source,
                                    add_onboard_estimation, add_tracker)
from uavdiagram.haptic_operator import add_haptic_operator
from uavdiagram.live_map import LiveMapParticles
from uavdiagram.model_mismatch import drawn
from uavdiagram.obstacles import add_obstacle_avoidance
from uavdiagram.resolve import resolve
from uavdiagram.vehicle import Vehicle, add_actuation_and_imu, load_vehicle, set_initial_pose
from uavdiagram.visual_feedback import add_visual_feedback
from uavdiagram.wiring import LoggedSignal, Wiring
from uavdiagram.world import WorldInfo, add_world


@dataclass
class SimulationDiagram:
    """The built diagram and the handles a runner needs."""

    config: ScenarioConfig
    diagram: Diagram
    vehicle: Vehicle
    world: WorldInfo
    systems: dict
    """Every named system by name, for inspection (tests, notebooks)."""
    logs: dict[str, LoggedSignal] = field(default_factory=dict)
    meshcat: Meshcat | None = None
    video: VideoWriter | None = None
    """The operator video's writer, closed by the runner after the simulation."""

    @property
    def plant(self):
        return self.vehicle.plant

    def create_context(self):
        """A context seeded from the scenario with the vehicle resting at its start."""
        context = self.diagram.CreateDefaultContext()
        self.diagram.SetRandomContext(context, RandomGenerator(self.config.seed))
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        set_initial_pose(self.plant, plant_context, self.vehicle.body, self.config.vehicle)
        return context


def _xyz(prefix: str) -> list[str]:
    return [f"{prefix}_{a}" for a in "xyz"]


def build_simulation_diagram(config: ScenarioConfig, meshcat: Meshcat | None = None,
                             video_dir: Path | None = None) -> SimulationDiagram:
    """Assembles the closed-loop diagram of ``config``, resolved first (``resolve``: the
    returned ``config`` is the resolved one); camera and Meshcat optional; with
    ``video_dir`` and ``output.operator_video``, the operator view's video is written there."""
    config = resolve(config)
    builder = DiagramBuilder()
    rgbd = config.camera.rgbd
    w = Wiring(builder, config.faults, config.output, (rgbd.width, rgbd.height))
    tick = config.imu.period_s
    plant, scene_graph = AddMultibodyPlant(config.plant, builder)
    world = add_world(plant, Parser(plant), config.world)
    model, R_QC, p_QC = load_vehicle(plant, config.vehicle, config.camera)
    plant.Finalize()
    vehicle = add_actuation_and_imu(builder, plant, model, config.vehicle, tick, R_QC, p_QC,
                                    drawn(realism_part(config, "model_mismatch"), config.seed))
    body_state = plant.get_state_output_port(model)

    supervisor = w.add("supervisor", FlightSupervisor(config.supervisor))
    onboard = add_onboard_estimation(w, config.imu, config.attitude_filter, vehicle,
                                     supervisor.GetOutputPort("enable"))
    imu, attitude = onboard.imu, onboard.attitude

    camera = add_camera(w, config.camera, scene_graph, plant, model,
                        realism_part(config, "color_noise")) if config.camera.enabled else None
    velocity = _add_velocity_source(w, config, camera, vehicle, onboard)
    v_hat = w.source("velocity_source.v_hat", velocity.v_hat)
    failsafe = supervisor.GetOutputPort("failsafe")
    v_command, psi_dot_command, psi_dot_operator = _add_operator(w, config, onboard, v_hat, supervisor)
    w.log("v_d", v_command, _xyz("v_d"), "m/s (H)")
    obstacles = None
    if camera is not None and config.obstacles.enabled:
        obstacles = add_obstacle_avoidance(w, config.obstacles, camera, tick, vehicle, attitude,
                                           v_hat, v_command, realism_part(config, "processing_latency"))
        v_command = obstacles.v_r
        if obstacles.floor_below is not None and velocity.floor_point is not None:
            # the floor's depth below, where the floor is seen, aids the vertical
            # velocity of failed frames
            builder.Connect(obstacles.floor_below.GetOutputPort("seen_floor_point"), velocity.floor_point)
    feedback = None
    if camera is not None and config.visual_feedback.enabled:
        map_cells = obstacles.local_map.GetOutputPort("cell_nearest") if obstacles is not None else None
        feedback = add_visual_feedback(w, config.visual_feedback, camera,
                                       tick, vehicle, onboard, psi_dot_operator, map_cells, failsafe,
                                       video_dir if config.output.operator_video else None)
    builder.Connect(v_command, supervisor.GetInputPort("v_command"))
    builder.Connect(psi_dot_command, supervisor.GetInputPort("psi_dot_command"))
    builder.Connect(v_hat, supervisor.GetInputPort("v_hat"))
    builder.Connect(velocity.sigma_v, supervisor.GetInputPort("sigma_v"))

    tracker = add_tracker(w, config.tracker, vehicle, onboard, supervisor.GetOutputPort("v_r"),
                          supervisor.GetOutputPort("psi_dot_r"), supervisor.GetOutputPort("enable"), v_hat,
                          supervisor.GetOutputPort("tracker_failsafe"))

    vehicle_geometries = [g for b in plant.GetBodyIndices(model)
                          for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    monitor = w.add("proximity_monitor", ProximityMonitor(
        plant.GetBodyFrameIdOrThrow(vehicle.body.index()), vehicle_geometries, [world.floor_id],
        config.output.proximity_period_s))
    builder.Connect(scene_graph.get_query_output_port(), monitor.get_input_port())

    w.log("body_state", body_state, [n.split("_", 1)[-1] for n in plant.GetStateNames(model)], "SI")
    w.log("psi_dot_command", psi_dot_command, ["psi_dot_command"], "rad/s")
    w.log("psi_dot_d", psi_dot_operator, ["psi_dot_d"], "rad/s")
    w.log("v_r", supervisor.GetOutputPort("v_r"), _xyz("v_r"), "m/s (H)")
    w.log("psi_dot_r", supervisor.GetOutputPort("psi_dot_r"), ["psi_dot_r"], "rad/s")
    w.log("mode", supervisor.GetOutputPort("mode"), ["mode"], "FlightMode")
    w.log("failsafe", failsafe, ["failsafe"], "0 none, 1 HOLD, 2 FAILSAFE_LANDING")
    w.log("v_hat", v_hat, _xyz("v_hat"), "m/s (H)")
    w.log("velocity_sigma", velocity.sigma_v, ["sigma_v"], "m/s")
    w.log("phi_theta_hat", attitude.GetOutputPort("phi_theta"), ["phi_hat", "theta_hat"], "rad")
    w.log("omega_hat", attitude.GetOutputPort("omega_hat"), _xyz("omega_hat"), "rad/s (Q)")
    w.log("a_m", imu.GetOutputPort("a_m"), _xyz("a_m"), "m/s^2 (Q)")
    w.log("omega_m", imu.GetOutputPort("omega_m"), _xyz("omega_m"), "rad/s (Q)")
    w.log("rotor_command", tracker.GetOutputPort("rotor_command"),
          ["u_front", "u_left", "u_back", "u_right"], "N")
    w.log("attitude_reference", tracker.GetOutputPort("attitude_reference"), ["phi_d", "theta_d"], "rad")
    w.log("tracker_nan_events", tracker.GetOutputPort("nan_events"), ["count"], "1")
    w.log("attitude_nan_events", attitude.GetOutputPort("nan_events"), ["count"], "1")
    w.log("proximity", monitor.get_output_port(),
          ["d_obstacle", "d_floor", "obstacle_contacts", "floor_contacts"], "m, m, 1, 1",
          period=config.output.proximity_period_s)

    w.add_loggers()
    if meshcat is not None and obstacles is not None:
        live_map = w.add("live_map_particles", LiveMapParticles(
            meshcat, obstacles.local_map.n_cells, config.output.map_log_period_s))
        builder.Connect(obstacles.local_map.GetOutputPort("cell_nearest"), live_map.GetInputPort("cell_nearest"))
        builder.Connect(body_state, live_map.GetInputPort("body_state"))
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, MeshcatVisualizerParams(
            role=Role.kIllustration, publish_period=1.0 / config.output.recording_fps))

    diagram = builder.Build()
    diagram.set_name("uavdiagram")
    return SimulationDiagram(config, diagram, vehicle, world, w.systems, w.logs, meshcat,
                             feedback.video if feedback is not None else None)


def _add_velocity_source(w: Wiring, config: ScenarioConfig, camera: CameraFrames | None,
                         vehicle: Vehicle, onboard) -> VelocitySource:
    """^H v_hat_Q and its health: the RGB-D odometry (Sec. IV) or the labelled ideal baseline."""
    if uses_odometry(config):
        return _add_odometry(w, config, camera, vehicle, onboard)
    return add_ideal_velocity_source(w, config.velocity_source, vehicle)


def _add_operator(w: Wiring, config: ScenarioConfig, onboard, v_hat: OutputPort, supervisor):
    """The operator's (^H v, psi_dot) command — the haptic loop (eqs. 1-8, 15-18) with
    pan-scanning while flying, or the velocity script — and the operator's own yaw-rate
    command psi_dot_d (without the pan)."""
    if is_haptic(config):
        operator = add_haptic_operator(w, config.operator, config.haptic, config.reference.generator,
                                       v_hat, onboard.attitude.GetOutputPort("psi_dot_hat"))
        w.builder.Connect(supervisor.GetOutputPort("pan_gate"), operator.reference.GetInputPort("pan_gate"))
        w.builder.Connect(supervisor.GetOutputPort("failsafe"), operator.feedback.GetInputPort("failsafe"))
        return operator.v_command, operator.psi_dot_command, operator.psi_dot_d
    script = w.add("operator", VelocityScript(config.operator.script))
    v_d, psi_dot_d = script.GetOutputPort("v_d"), script.GetOutputPort("psi_dot_d")
    if not config.reference.generator.pan_scanning:
        return v_d, psi_dot_d, psi_dot_d
    # the pan of eqs. 4-6, 8 is onboard: a scripted operator gets it too
    pan = w.add("pan_scanning", CommandPanScanning(config.reference.generator))
    w.builder.Connect(v_d, pan.GetInputPort("v_d"))
    w.builder.Connect(psi_dot_d, pan.GetInputPort("psi_dot_d"))
    w.builder.Connect(supervisor.GetOutputPort("pan_gate"), pan.GetInputPort("pan_gate"))
    return pan.GetOutputPort("v_d_H"), pan.GetOutputPort("psi_dot_r"), psi_dot_d


def _add_odometry(w: Wiring, config: ScenarioConfig, camera: CameraFrames, vehicle: Vehicle,
                  onboard: OnboardEstimation) -> VelocitySource:
    """The RGB-D odometry velocity estimate (Sec. IV), one IMU period after each frame, with
    the IMU preintegrated at its rate for the propagation between frames; with
    ``velocity_source.error_state_filter``, the loop's v_hat and sigma_v from the
    whole-state filter of the IMU and the odometry's relative poses instead."""
    attitude, a_m = onboard.attitude, onboard.a_m
    imu_period = config.imu.period_s
    preintegration = w.add("imu_preintegration", ImuPreintegration(imu_period))
    drag = config.vehicle.k_drag / vehicle.nominal.mass_kg  # the nominal k_drag / m (ref. [18])
    odometry = w.add("velocity_source", RgbdOdometry(
        config.velocity_source, camera.K, camera.width, camera.height, camera.period_s,
        imu_period, vehicle.onboard_R_QC, vehicle.onboard_p_QC, imu_period, drag if drag > 0 else None,
        realism_part(config, "processing_latency")))
    w.builder.Connect(a_m, preintegration.GetInputPort("a_m"))
    for name, source in (("omega_hat", "omega_hat"), ("phi_theta_hat", "phi_theta")):
        source = attitude.GetOutputPort(source)
        w.builder.Connect(source, preintegration.GetInputPort(name))
        w.builder.Connect(source, odometry.GetInputPort(name))
    w.builder.Connect(preintegration.get_output_port(), odometry.GetInputPort("imu_integral"))
    w.builder.Connect(camera.color_image, odometry.GetInputPort("color_image"))
    w.builder.Connect(camera.depth_image, odometry.GetInputPort("depth_image"))
    # the vision's yaw-rate bias back into the attitude filter (state-held: no loop)
    w.builder.Connect(odometry.GetOutputPort("psi_dot_bias_hat"), attitude.GetInputPort("psi_dot_bias"))
    w.log("psi_dot_bias_hat", odometry.GetOutputPort("psi_dot_bias_hat"), ["b_psi"], "rad/s")
    w.log("odometry_valid", odometry.GetOutputPort("valid"), ["valid"], "1")
    w.log("odometry_failures", odometry.GetOutputPort("odometry_failures"), ["count"], "1")
    w.log("odometry_dropped_frames", odometry.GetOutputPort("dropped_frames"), ["count"], "1")
    w.log("odometry_time_since_frame", odometry.GetOutputPort("time_since_frame"), ["time_since_frame"], "s")
    w.log("accel_bias_hat", odometry.GetOutputPort("accel_bias_hat"), _xyz("b_hat"), "m/s^2 (H)")
    w.log("imu_integral", preintegration.get_output_port(),
          ["psi", "V_x", "V_y", "V_z", "skipped", "S_x", "S_y"], "rad, m/s (H_0), 1, m/s (Q)")
    if config.velocity_source.error_state_filter is not None:
        return _add_error_state_filter(w, config, vehicle, onboard, odometry)
    return VelocitySource(odometry.GetOutputPort("v_hat"), odometry.GetOutputPort("sigma_v"),
                          odometry.GetInputPort("floor_point"))


def _add_error_state_filter(w: Wiring, config: ScenarioConfig, vehicle: Vehicle, onboard: OnboardEstimation,
                            odometry: RgbdOdometry) -> VelocitySource:
    """The whole-state filter on the IMU's samples and the odometry's relative poses, on
    the onboard calibration and the IMU's datasheet noise."""
    imu = config.imu
    spec = ImuSpec(imu.accel_noise_std, imu.gyro_noise_std, imu.period_s, imu.accel_range, imu.gyro_range)
    velocity_filter = w.add("velocity_filter", ErrorStateFilter(
        config.velocity_source.error_state_filter, spec, vehicle.onboard_R_QC, vehicle.onboard_p_QC))
    w.builder.Connect(onboard.a_m, velocity_filter.GetInputPort("a_m"))
    w.builder.Connect(onboard.omega_m, velocity_filter.GetInputPort("omega_m"))
    w.builder.Connect(odometry.GetOutputPort("relative_motion"), velocity_filter.GetInputPort("relative_motion"))
    w.log("odometry_v_hat", odometry.GetOutputPort("v_hat"), _xyz("v_hat"), "m/s (H)")
    w.log("velocity_filter_health", velocity_filter.GetOutputPort("health"), list(HEALTH),
          "s, 1, 1, 1, 1, 1, 1")
    w.log("velocity_filter_biases", velocity_filter.GetOutputPort("biases"),
          _xyz("b_a") + _xyz("b_g"), "m/s^2, rad/s (Q)")
    return VelocitySource(velocity_filter.GetOutputPort("v_hat"), velocity_filter.GetOutputPort("sigma_v"),
                          odometry.GetInputPort("floor_point"))
