"""The linear closed yaw loop (paper Sec. III, eqs. 4-5), linearised block by block.

Under the tracker the yaw does not integrate the pan-scanning command ψ̇_s = A sin(ωt)
perfectly: the yaw rate follows it with gain A'_ω and phase φ_ω,

    ψ̇ = A'_ω A sin(ωt + φ_ω),   ψ = −A'_ω (A/ω) cos(ωt + φ_ω)  (+ const),

the quantities eq. 5 needs (TeleKyb estimated them by hand: 0.6328 and 0.13 s).

The loop is linearised about hover from the very systems the simulation uses, and
closed with python-control (Drake's ``Linearize`` refuses a diagram with several
discrete state groups):

* tracker: Drake ``Linearize`` of ``VelocityTracker`` (inputs ψ̇_r, ω̂; output rotor
  commands), all at the 500 Hz control period;
* motors: the same first-order ``LinearSystem`` the simulation uses;
* vehicle: Drake ``Linearize`` of propellers + rotor drag + discrete MultibodyPlant +
  gyroscope (inputs rotor thrusts; outputs ^Q ω and ψ = −2 q_z of the body quaternion
  at identity);
* gyro path: the IMU model's sample-and-hold (one period) and the attitude filter's
  first-order gyro low-pass (``gyro_lowpass_coefficient``); quantisation and noise are
  left out of the linear model, and roll/pitch/velocity decouple from yaw at hover.

Used below the builder (``reference.pan_factors: auto``) and by the metrics (the yaw
the operator's own ψ̇_d gives, ``yaw_response``); ``analysis.yaw_loop`` validates it
against the nonlinear simulation and draws its Bode plot.
"""

import copy
from dataclasses import dataclass

import control
import numpy as np

from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Linearize, Multiplexer

from systems.attitude_filter import gyro_lowpass_coefficient
from systems.reference_generator import pan_factors_from_response
from systems.velocity_tracker import VelocityTracker
from uavdiagram.config import ScenarioConfig, realism_part
from uavdiagram.model_mismatch import drawn, thrust_scale
from uavdiagram.vehicle import add_ideal_imu, add_propellers_and_drag, load_vehicle, motor_lag, vehicle_nominal

GRAVITY = 9.81
#: quaternion z entry in the plant state (q_WB = w, x, y, z first)
_QZ = 3


def _ss(linear, inputs, outputs) -> control.StateSpace:
    return control.ss(linear.A(), linear.B(), linear.C(), linear.D(), linear.time_period(),
                      inputs=inputs, outputs=outputs)


def _names(prefix: str, n: int) -> list[str]:
    return [f"{prefix}{i}" for i in range(n)]


def _hover_plant(config: ScenarioConfig):
    """Vehicle-only plant (no world) for linearisation: no sampled-output abstract state."""
    builder = DiagramBuilder()
    plant_config = copy.deepcopy(config.plant)
    plant_config.use_sampled_output_ports = False
    plant, _ = AddMultibodyPlant(plant_config, builder)
    model, _, _ = load_vehicle(plant, config.vehicle, config.camera)
    plant.Finalize()
    return builder, plant, model


def linearize_vehicle(config: ScenarioConfig):
    """Rotor thrusts -> (^Q ω, ψ) of propellers + drag + plant + gyro at hover."""
    builder, plant, model = _hover_plant(config)
    mismatch = drawn(realism_part(config, "model_mismatch"), config.seed)
    scale = thrust_scale(mismatch)
    propeller, arms = add_propellers_and_drag(builder, plant, model, config.vehicle, scale)
    body = plant.GetBodyByName("body", model)
    _, gyroscope = add_ideal_imu(builder, plant, body)
    mux = builder.AddSystem(Multiplexer([3, 13]))
    builder.Connect(gyroscope.get_measurement_output_port(), mux.get_input_port(0))
    builder.Connect(plant.get_state_output_port(model), mux.get_input_port(1))
    builder.ExportInput(propeller.get_command_input_port(), "u")
    builder.ExportOutput(mux.get_output_port(), "y")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), body, RigidTransform([0, 0, 2.0]))
    exact = vehicle_nominal(plant, model, config.vehicle, arms)
    diagram.get_input_port(0).FixValue(context, np.full(4, exact.mass_kg * GRAVITY / 4 / scale))
    nominal = exact if mismatch is None else mismatch.nominal(exact)
    linear = Linearize(diagram, context)
    # outputs: ω (3 rows), then ψ = atan2(-2(xy + wz), ...) ≈ -2 q_z about identity
    C = np.vstack([linear.C()[:3], -2.0 * linear.C()[3 + _QZ]])
    D = np.vstack([linear.D()[:3], -2.0 * linear.D()[3 + _QZ]])
    vehicle = control.ss(linear.A(), linear.B(), C, D, linear.time_period(),
                         inputs=_names("u", 4), outputs=_names("w", 3) + ["psi"])
    return vehicle, nominal


def linearize_tracker(config: ScenarioConfig, nominal):
    """(ψ̇_r, ω̂) -> rotor commands of the tracker at hover (other inputs held at hover)."""
    builder = DiagramBuilder()
    tracker = builder.AddSystem(VelocityTracker(config.tracker, nominal))
    demux = builder.AddSystem(Demultiplexer([1, 3]))
    builder.Connect(demux.get_output_port(0), tracker.GetInputPort("psi_dot_r"))
    builder.Connect(demux.get_output_port(1), tracker.GetInputPort("omega_hat"))
    for name, value in (("v_r", np.zeros(3)), ("v_hat", np.zeros(3)), ("phi_theta_hat", np.zeros(2)),
                        ("enable", [1.0])):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), tracker.GetInputPort(name))
    builder.ExportInput(demux.get_input_port(), "psi_dot_r_omega_hat")
    builder.ExportOutput(tracker.GetOutputPort("rotor_command"), "u")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    diagram.get_input_port(0).FixValue(context, np.zeros(4))
    tracker_context = tracker.GetMyMutableContextFromRoot(context)
    tracker_context.SetDiscreteState(tracker.EvalUniquePeriodicDiscreteUpdate(tracker_context))
    return _ss(Linearize(diagram, context), ["psi_dot_r"] + _names("wh", 3), _names("c", 4))


def gyro_path(config: ScenarioConfig) -> control.StateSpace:
    """ω -> ω̂: IMU sample-and-hold (one period), then the filter's first-order low-pass."""
    dt, a = config.imu.period_s, gyro_lowpass_coefficient(config.attitude_filter)
    A = np.block([[np.zeros((3, 3)), np.zeros((3, 3))], [a * np.eye(3), (1 - a) * np.eye(3)]])
    B = np.vstack([np.eye(3), np.zeros((3, 3))])
    C = np.hstack([np.zeros((3, 3)), np.eye(3)])
    return control.ss(A, B, C, np.zeros((3, 3)), dt, inputs=_names("w", 3), outputs=_names("wh", 3))


@dataclass
class YawLoop:
    """The linear closed loop ψ̇_r -> (ψ̇, ψ) and the loop gain broken at ω̂_z."""

    closed: control.StateSpace
    loop_gain: control.StateSpace
    dt: float


def build_yaw_loop(config: ScenarioConfig) -> YawLoop:
    """Linearises every block and closes the loop (see the module docstring)."""
    vehicle, nominal = linearize_vehicle(config)
    tracker = linearize_tracker(config, nominal)
    m = motor_lag(config.vehicle, config.imu.period_s)
    motors = control.ss(m.A(), m.B(), m.C(), m.D(), m.time_period(), inputs=_names("c", 4),
                        outputs=_names("u", 4))
    gyro = gyro_path(config)
    closed = control.interconnect([tracker, motors, vehicle, gyro], inplist=["psi_dot_r"],
                                  outlist=["w2", "psi"], check_unused=False)
    # loop broken at the yaw-rate feedback: the tracker's ω̂_z input is cut and driven from
    # outside; L = -(ω̂_z back / ω̂_z in) with the loop's negative-feedback sign
    tracker_cut = control.ss(tracker.A, tracker.B, tracker.C, tracker.D, tracker.dt,
                             inputs=["psi_dot_r", "wh0", "wh1", "wh2_in"], outputs=_names("c", 4))
    opened = control.interconnect([tracker_cut, motors, vehicle, gyro], inplist=["wh2_in"], outlist=["wh2"],
                                  check_unused=False)
    return YawLoop(closed, -opened, config.imu.period_s)


def response(loop: YawLoop, omega: float) -> tuple[float, float]:
    """(A'_ω, φ_ω): gain and phase [rad] of ψ̇/ψ̇_r at ω [rad/s]."""
    return pan_factors_from_response(complex(control.evalfr(loop.closed[0, 0], np.exp(1j * omega * loop.dt))))


def margins(loop: YawLoop) -> tuple[float, float]:
    """(gain margin [-], phase margin [deg]) of the yaw loop, on a dense grid to Nyquist."""
    w = np.logspace(-2, np.log10(np.pi / loop.dt) - 1e-3, 4000)
    gm, pm = control.stability_margins(control.frd(loop.loop_gain, w))[:2]
    return float(gm), float(pm)


def yaw_response(loop: YawLoop, t: np.ndarray, psi_dot_r: np.ndarray) -> np.ndarray:
    """ψ [rad] of the closed loop at the times ``t``, from hover at rest, driven by
    ``psi_dot_r`` [rad/s] sampled at ``t`` and held between samples (the loop runs at its
    own period; ``t`` increasing)."""
    if t.size == 0:
        return np.zeros(0)
    fine = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / loop.dt + 1e-9)) + 1) * loop.dt
    held = psi_dot_r[np.clip(np.searchsorted(t, fine + 1e-12, side="right") - 1, 0, t.size - 1)]
    psi = control.forced_response(loop.closed[1, 0], T=fine, U=held).outputs
    return psi[np.clip(np.searchsorted(fine, t + 1e-12, side="right") - 1, 0, fine.size - 1)]
