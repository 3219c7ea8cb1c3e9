"""The analysis diagram (docs/design.md, 'Two diagrams from the same systems'): the control
loop only — the same vehicle, IMU model, attitude filter, ideal velocity source and
tracker as the simulation, hovering in free space (no world, no camera), with the yaw
rate reference ψ̇_r = A sin(ω t) of the pan-scanning (eq. 4) as its input.

Used to validate the linearised yaw loop against the nonlinear simulation."""

from dataclasses import dataclass

import numpy as np

from pydrake.common import RandomGenerator
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Sine

from systems.ideal_velocity_source import IdealVelocityParams
from uavdiagram.config import ScenarioConfig, realism_part, uses_odometry
from uavdiagram.flight_core import add_ideal_velocity_source, add_onboard_estimation, add_tracker
from uavdiagram.model_mismatch import drawn
from uavdiagram.signals import from_logs, ground_truth
from uavdiagram.vehicle import add_actuation_and_imu, load_vehicle
from uavdiagram.wiring import Wiring

HOVER_HEIGHT_M = 2.0


@dataclass
class YawTestResult:
    """True yaw rate and yaw of the vehicle under ψ̇_r = A sin(ω t)."""

    t: np.ndarray
    psi_dot_r: np.ndarray
    psi_dot: np.ndarray  # true yaw rate [rad/s]
    psi: np.ndarray  # true yaw [rad], unwrapped


def simulate_yaw_sine(config: ScenarioConfig, amplitude: float, omega: float, duration_s: float) -> YawTestResult:
    """Hovers the control loop and drives its yaw-rate reference with A sin(ω t)."""
    builder = DiagramBuilder()
    w = Wiring(builder, config.faults, config.output)
    plant, _ = AddMultibodyPlant(config.plant, builder)
    model, R_QC, p_QC = load_vehicle(plant, config.vehicle, config.camera)
    plant.Finalize()
    vehicle = add_actuation_and_imu(builder, plant, model, config.vehicle, config.imu.period_s, R_QC, p_QC,
                                    drawn(realism_part(config, "model_mismatch"), config.seed))
    enable = w.add("enable", ConstantVectorSource([1.0]))  # hovering, armed from the start
    onboard = add_onboard_estimation(w, config.imu, config.attitude_filter, vehicle, enable.get_output_port())
    # the loop flies on the ideal source: the scenario's own if it uses one, else the defaults
    ideal = config.velocity_source if not uses_odometry(config) else IdealVelocityParams()
    v_hat = add_ideal_velocity_source(w, ideal, vehicle).v_hat
    sine = w.add("pan_scanning", Sine(amplitude, omega, 0.0, 1))
    zero_velocity = w.add("v_r", ConstantVectorSource(np.zeros(3)))
    add_tracker(w, config.tracker, vehicle, onboard, zero_velocity.get_output_port(), sine.get_output_port(0),
                enable.get_output_port(), v_hat)
    w.log("body_state", plant.get_state_output_port(model), [], "SI", period=config.imu.period_s)
    w.log("psi_dot_r", sine.get_output_port(0), ["psi_dot_r"], "rad/s", period=config.imu.period_s)
    w.add_loggers()
    diagram = builder.Build()

    context = diagram.CreateDefaultContext()
    diagram.SetRandomContext(context, RandomGenerator(config.seed))
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), vehicle.body,
                          RigidTransform([0.0, 0.0, HOVER_HEIGHT_M]))
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(duration_s)
    logs = from_logs(w.logs, context)
    truth = ground_truth(logs["body_state"])
    return YawTestResult(truth["true_psi_dot"].t, logs["psi_dot_r"].data[:, 0],
                         truth["true_psi_dot"].data[:, 0], truth["true_euler"].data[:, 2])
