"""Scenario configuration: YAML -> dataclasses (Drake ``yaml_load_typed``).

A scenario file holds only what differs from the defaults below; unknown fields are
errors that name the field. ``--set dotted.key=value`` overrides any field from the
command line (list entries by index, e.g. ``operator.script.1.v=[0.5,0,0]``).
Drake's own config structs are nested where they exist (SimulatorConfig,
MultibodyPlantConfig, CameraConfig), as in Drake's ``examples/hardware_sim``.
"""


import copy
import functools
import math
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Optional, Union, get_args, get_origin, get_type_hints

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.geometry import Rgba
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.systems.sensors import CameraConfig

from systems.attitude_filter import AttitudeFilterParams
from systems.color_noise import ColorNoiseParams
from systems.frame_pipeline import ProcessingLatencyParams
from systems.depth_noise import DepthNoiseParams
from systems.flight_supervisor import SupervisorParams
from systems.ideal_velocity_source import IdealVelocityParams
from systems.floor_below import FloorBelowParams
from systems.haptic_device import HapticDeviceParams
from systems.haptic_feedback import HapticFeedbackParams
from systems.imu_model import ImuParams
from systems.obstacle_avoidance import ObstacleAvoidanceParams
from systems.free_space import FreeSpaceParams
from systems.obstacle_map import ObstacleMapParams
from systems.obstacle_sectors import ObstacleSectorsParams
from systems.operator_view import OperatorViewParams
from systems.pan_compensator import PanCompensatorParams
from systems.operator_hand import HandCommand, OperatorHandParams, validate_script
from systems.reference_generator import ReferenceGeneratorParams
from systems.rgbd_odometry import RgbdOdometryParams
from systems.velocity_script import VelocityCommand
from systems.velocity_tracker import VelocityTrackerParams
from uavdiagram.model_mismatch import ModelMismatchParams
from uavdiagram.vehicle import VehicleConfig
from uavdiagram import scenario_yaml
from uavdiagram.world import SCENARIOS_DIR, WorldConfig


def _default_plant() -> MultibodyPlantConfig:
    # 500 Hz discrete plant, the rate of the IMU and tracker (Sec. II), with SAP's
    # "lagged" point contact (the vehicle rests on its feet; Drake deprecates TAMSI).
    return MultibodyPlantConfig(time_step=0.002, contact_model="point",
                                discrete_contact_approximation="lagged")


def _default_simulator() -> SimulatorConfig:
    return SimulatorConfig(target_realtime_rate=0.0, publish_every_time_step=False)


def _default_rgbd() -> CameraConfig:
    # Asus Xtion mounted portrait (Sec. II): 58 deg vertical FOV, ~45 deg horizontal.
    return CameraConfig(width=240, height=320, fps=30.0, focal=CameraConfig.FovDegrees(y=58.0),
                        z_near=0.1, z_far=6.0, renderer_name="vtk", background=Rgba(0.2, 0.2, 0.2, 1.0),
                        name="xtion", rgb=True, depth=True)


@dataclass
class CameraSettings:
    """The onboard RGB-D camera (Sec. II) and its mounting on the vehicle."""

    enabled: bool = True
    """Render RGB-D frames in the loop."""
    rgbd: CameraConfig = field(default_factory=_default_rgbd)
    """Drake camera intrinsics, rate and renderer (its X_PB / parent are unused)."""
    yaw_right_deg: float = 45.0
    """Optical axis yawed to the right of x_Q [deg] (Sec. II: ~45)."""
    pitch_down_deg: float = 30.0
    """Optical axis pitched below the horizontal plane of Q [deg] (Sec. II: ~30)."""
    p_QC_m: list[float] = field(default_factory=lambda: [0.11, 0.11, 0.03])
    """Camera position ^Q p_C in the quadrotor frame (NED) [m]."""
    depth_noise: DepthNoiseParams = field(default_factory=DepthNoiseParams)

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        if not (math.isfinite(self.yaw_right_deg) and -180.0 <= self.yaw_right_deg <= 180.0):
            raise ValueError(f"camera.yaw_right_deg must lie in [-180, 180], got {self.yaw_right_deg!r}")
        if not (math.isfinite(self.pitch_down_deg) and -90.0 < self.pitch_down_deg < 90.0):
            raise ValueError(f"camera.pitch_down_deg must lie in (-90, 90), got {self.pitch_down_deg!r}")
        if len(self.p_QC_m) != 3 or not all(math.isfinite(x) for x in self.p_QC_m):
            raise ValueError(f"camera.p_QC_m needs 3 finite entries [m], got {self.p_QC_m!r}")


#: the velocity estimate ^H v_hat_Q the tracker flies on, one of: the RGB-D odometry +
#: 1-euro filter + eqs. 9-13 (Sec. IV, needs the camera; the default, YAML tag
#: ``!RgbdOdometryParams``) or the labelled analysis baseline, true velocity + noise +
#: delay (``!IdealVelocityParams``)
VelocitySourceChoice = Union[RgbdOdometryParams, IdealVelocityParams]


@dataclass
class ScriptedOperator:
    """An operator that commands velocity and yaw rate: a timed list of (^C v_d,
    psi_dot_d) fed to the supervisor and tracker (no device; the pan-scanning of
    eqs. 4-6, 8 added when ``reference.generator.pan_scanning``)."""

    script: list[VelocityCommand] = field(default_factory=list)


@dataclass
class HapticOperator:
    """The operator's hand driving the omega.6 handle toward ``hand_script`` positions;
    the reference generator maps the handle to ^H v_d, psi_dot_r (eqs. 2-8) and the
    device renders the haptic feedback (eqs. 15-18)."""

    hand: OperatorHandParams = field(default_factory=OperatorHandParams)
    """Impedance of the hand."""
    hand_script: list[HandCommand] = field(default_factory=list)
    """Intended handle positions (hold) and releases."""


#: the operator's command source, one of ``!ScriptedOperator`` (the default) and
#: ``!HapticOperator``
OperatorChoice = Union[ScriptedOperator, HapticOperator]

@dataclass
class ReferenceConfig:
    """Reference generation (Sec. III, eqs. 2-8): the haptic operator's reference
    generator, and the pan-scanning (eqs. 4-6, 8) of every operator: with
    ``generator.pan_scanning`` on, a scripted operator's velocity is in the frame of the
    oscillation's centre and its yaw rate adds to the pan (systems/command_pan_scanning.py)."""

    generator: ReferenceGeneratorParams = field(default_factory=ReferenceGeneratorParams)
    pan_factors: str = "auto"
    """'auto': A'_omega and phi_omega of eq. 5 from the linearised yaw loop of this
    scenario's tracker and vehicle at generator.omega, computed by ``uavdiagram.resolve``
    before the diagram is built; 'config': generator.A_prime, generator.phi_omega."""
    alpha_0_from_camera: bool = True
    """True: alpha_0 of eq. 6 is the camera's yaw in Q from the configured mounting
    (frames.camera_yaw_in_Q); False: generator.alpha_0 as given."""


@dataclass
class ObstaclesConfig:
    """Obstacle perception and avoidance (Secs. III, V)."""

    enabled: bool = True
    """Build the sectors, the local map and the avoidance (needs the camera)."""
    sectors: ObstacleSectorsParams = field(default_factory=ObstacleSectorsParams)
    map: ObstacleMapParams = field(default_factory=ObstacleMapParams)
    floor_below: Optional[FloorBelowParams] = field(default_factory=FloorBelowParams)
    """The floor straight below the vehicle, from the deepest sector points, as one more
    obstacle point (``systems/floor_below.py``): the camera never sees it (null: off)."""
    avoidance: ObstacleAvoidanceParams = field(
        default_factory=lambda: ObstacleAvoidanceParams(period_s=0.01, vertical_band_m=0.3))
    """Repulsive potentials; updated at the map's 100 Hz, with a 0.3 m vertical band
    (points up to 0.3 m above or below O_Q count by their horizontal distance; plain
    3-D from 0.5 m): the camera sees a near column only below the vehicle."""
    no_data_go: bool = False
    """False (default, as PX4's ``CP_GO_NO_DATA``): "no data, no go" -- the horizontal
    speed into directions whose free space is unknown is capped (``avoidance``'s
    ``no_data_speed_mps``, eq. A5 of ``systems/obstacle_avoidance.py``) from the
    free-space evidence (``free_space``, ``systems/free_space.py``). True: unknown
    directions count as free (only seen obstacles act)."""
    free_space: FreeSpaceParams = field(default_factory=FreeSpaceParams)


@dataclass
class HapticConfig:
    """The omega.6 device (eq. 1) and the force it renders (eqs. 15-18)."""

    device: HapticDeviceParams = field(default_factory=HapticDeviceParams)
    feedback: HapticFeedbackParams = field(default_factory=HapticFeedbackParams)


@dataclass
class FaultConfig:
    """A fault injected on a signal of the diagram for a time window."""

    signal: str = "imu.omega_m"
    """One of: imu.a_m, imu.omega_m, velocity_source.v_hat, camera.color_image (every
    pixel's RGB = value: a textureless view), camera.depth_image (every pixel = value,
    e.g. .nan: no valid depth)."""
    start_s: float = 0.0
    """Start of the window [s]."""
    end_s: float = 0.0
    """End of the window [s]."""
    value: float = float("nan")
    """Value the signal takes inside the window (nan, inf, 0, ...)."""
    pixel: list[int] = field(default_factory=list)
    """Images only: (u, v) of the one pixel that takes ``value`` (empty: every pixel),
    e.g. a 0.05 m depth outlier."""
    missing: bool = False
    """Images only: no frame arrives inside the window (the image is empty, 0 x 0)."""
    offset: bool = False
    """Vector signals only: ``value`` is added to the signal instead of replacing it
    (a bias step, e.g. 0.05 rad/s on imu.omega_m)."""


@dataclass
class OutputConfig:
    """What a run writes."""

    log_period_s: float = 0.01
    """Sampling period of the signal log [s]."""
    proximity_period_s: float = 0.02
    """Sampling period of the ground-truth distance/contact queries [s]."""
    map_log_period_s: float = 0.1
    """Sampling period of the obstacle map's per-cell nearest particles (``map_cells``,
    shown in the recording) [s]."""
    operator_video: bool = True
    """Write operator_view.mp4 (the compensated operator view, Sec. VI-B) when the
    camera and the visual feedback are on."""
    recording: bool = True
    """Write recording.html (Meshcat recording, standalone)."""
    recording_fps: float = 30.0
    """Frame rate of the Meshcat recording [1/s]."""
    plots: bool = True
    """Write PNG plots."""


@dataclass
class VisualFeedbackConfig:
    """The operator's compensated view (Sec. VI-B, Fig. 5); needs the camera."""

    enabled: bool = True
    """Build the pan compensator and the operator view."""
    compensator: PanCompensatorParams = field(default_factory=PanCompensatorParams)
    yaw_response_time_constant_s: float = 0.18
    """The compensator subtracts the operator's psi_dot_d as the yaw loop follows it, a
    first-order lag of this time constant [s], not as commanded: a step of psi_dot_d
    (a script's turn) otherwise leaves the loop's lag, a pulse near the pan band, that
    displaces the peaks the frequency is estimated from. Measured: the tracker's yaw
    rate after a 0.4 rad/s step in hover reaches 63 % at 0.155 s; the area above the
    response is 0.18 s."""
    view: OperatorViewParams = field(default_factory=OperatorViewParams)
    snapshot_times_s: list[float] = field(default_factory=list)
    """Times [s] at which the run writes a PNG snapshot of the operator view."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        tau = self.yaw_response_time_constant_s
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not (0 < tau < math.inf):
            raise ValueError("visual_feedback.yaw_response_time_constant_s must be a positive "
                             f"number [s], got {tau!r}")


@dataclass
class RealismConfig:
    """What separates the simulated sensing and models from the best case, each part on
    by default (null: off; ``realism: null``, the ``ideal_sensing`` profile, turns all
    off): the colour camera's noise and auto exposure, the off-board processing's latency
    with its frame drops, and the onboard models' mismatch with the plant."""

    color_noise: Optional[ColorNoiseParams] = field(default_factory=ColorNoiseParams)
    """Shot and read noise, auto exposure (``systems/color_noise.py``)."""
    processing_latency: Optional[ProcessingLatencyParams] = field(default_factory=ProcessingLatencyParams)
    """USB transfer, compute time, radio link; frames dropped while busy
    (``systems/frame_pipeline.py``)."""
    model_mismatch: Optional[ModelMismatchParams] = field(default_factory=ModelMismatchParams)
    """The tracker's mass, inertia, thrust constant and the estimator's camera extrinsics
    (``uavdiagram/model_mismatch.py``)."""


#: named sets of ``--set`` overrides (``uavdiagram run --profile NAME``): ``realistic`` is
#: the scenario as written (realism on by default); ``ideal_sensing`` the labelled best
#: case, noise-free colour, results at the frame's instant and the plant's exact models
PROFILES = {"realistic": (), "ideal_sensing": ("realism=null",)}


@dataclass
class ScenarioConfig:
    """A complete scenario: world, vehicle, sensors, estimators, control, operator."""

    duration_s: float = 20.0
    """Simulated time [s]."""
    seed: int = 0
    """Master seed of every random source (IMU noise, velocity noise)."""
    library_threads: Optional[int] = 1
    """Threads of the renderer (Mesa llvmpipe), OpenCV and BLAS during a run (null:
    each library's default, one per core). One is faster on 2 cores and renders the
    same images (uavdiagram/library_threads.py)."""
    simulator: SimulatorConfig = field(default_factory=_default_simulator)
    plant: MultibodyPlantConfig = field(default_factory=_default_plant)
    world: WorldConfig = field(default_factory=WorldConfig)
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    camera: CameraSettings = field(default_factory=CameraSettings)
    imu: ImuParams = field(default_factory=ImuParams)
    attitude_filter: AttitudeFilterParams = field(default_factory=AttitudeFilterParams)
    tracker: VelocityTrackerParams = field(default_factory=VelocityTrackerParams)
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    velocity_source: VelocitySourceChoice = field(default_factory=RgbdOdometryParams)
    """The velocity estimate: ``!RgbdOdometryParams`` (default) or ``!IdealVelocityParams``."""
    operator: OperatorChoice = field(default_factory=ScriptedOperator)
    """The command source: ``!ScriptedOperator`` (default) or ``!HapticOperator``."""
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    obstacles: ObstaclesConfig = field(default_factory=ObstaclesConfig)
    haptic: HapticConfig = field(default_factory=HapticConfig)
    visual_feedback: VisualFeedbackConfig = field(default_factory=VisualFeedbackConfig)
    realism: Optional[RealismConfig] = field(default_factory=RealismConfig)
    """Sensing and model realism (``RealismConfig``); null: the ideal best case."""
    faults: list[FaultConfig] = field(default_factory=list)
    output: OutputConfig = field(default_factory=OutputConfig)

    def validate(self) -> None:
        """Runs every nested ``validate()``, then the cross-field checks."""
        _validate_nested(self)
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"duration_s must be a positive finite number [s], got {self.duration_s!r}")
        if self.library_threads is not None and self.library_threads < 1:
            raise ValueError(f"library_threads must be >= 1 or null, got {self.library_threads}")
        if uses_odometry(self) and not self.camera.enabled:
            raise ValueError("velocity_source: the odometry (!RgbdOdometryParams) needs camera.enabled: "
                             "true (or velocity_source: !IdealVelocityParams {})")
        needs_camera = [name for name in ("obstacles", "visual_feedback") if getattr(self, name).enabled]
        if needs_camera and not self.camera.enabled:
            raise ValueError(f"camera.enabled: false leaves {' and '.join(needs_camera)} without images; "
                             f"turn them off as well ({', '.join(f'{n}.enabled=false' for n in needs_camera)})")
        if is_haptic(self):
            validate_script(self.operator.hand_script, self.haptic.device.workspace_radius_m)
        if self.reference.pan_factors not in ("auto", "config"):
            raise ValueError(f"reference.pan_factors: expected 'auto' or 'config', "
                             f"got {self.reference.pan_factors!r}")
        for fault in self.faults:
            if fault.signal not in FAULT_SIGNALS:
                raise ValueError(f"faults: unknown signal {fault.signal!r}; "
                                 f"choose from {sorted(FAULT_SIGNALS)}")
            if (fault.pixel or fault.missing) and isinstance(FAULT_SIGNALS[fault.signal], int):
                raise ValueError(f"faults: 'pixel' and 'missing' apply to camera images, "
                                 f"not to {fault.signal!r}")
            if fault.offset and not isinstance(FAULT_SIGNALS[fault.signal], int):
                raise ValueError(f"faults: 'offset' applies to vector signals, not to {fault.signal!r}")
            if not (math.isfinite(fault.start_s) and fault.end_s > fault.start_s):
                raise ValueError(f"faults: the window of {fault.signal!r} needs a finite start_s "
                                 f"before end_s, got [{fault.start_s!r}, {fault.end_s!r}]")


def _validate_nested(config) -> None:
    """Calls ``validate()`` on every dataclass nested in ``config`` (lists included)."""
    for f in fields(config):
        value = getattr(config, f.name)
        for item in value if isinstance(value, list) else [value]:
            if is_dataclass(item):
                if hasattr(item, "validate"):
                    item.validate()
                _validate_nested(item)


#: ``--set`` overrides of the camera-free loop (plant, IMU, filter, tracker, supervisor,
#: operator on ideal velocity; no avoidance, no operator view): what is left when the
#: RgbdSensor is off, said explicitly (``validate`` refuses a camera-less avoidance or view)
NO_CAMERA = ("camera.enabled=false", "obstacles.enabled=false", "visual_feedback.enabled=false",
             "velocity_source=!IdealVelocityParams {}")


def realism_part(config: "ScenarioConfig", name: str):
    """The ``realism`` section's part ``name`` (``color_noise``, ``processing_latency``,
    ``model_mismatch``), or None when it or the whole section is off."""
    return None if config.realism is None else getattr(config.realism, name)


def uses_odometry(config: "ScenarioConfig") -> bool:
    """The vehicle flies on the RGB-D odometry (not the ideal baseline)."""
    return isinstance(config.velocity_source, RgbdOdometryParams)


def is_haptic(config: "ScenarioConfig") -> bool:
    """The operator flies through the haptic device."""
    return isinstance(config.operator, HapticOperator)

#: signals a fault can be injected on: vector sizes, or the kind of image
FAULT_SIGNALS = {"imu.a_m": 3, "imu.omega_m": 3, "velocity_source.v_hat": 3,
                 "camera.color_image": "color", "camera.depth_image": "depth"}


def apply_override(data: dict, assignment: str) -> None:
    """Applies one ``dotted.key=value`` (value in YAML syntax) to a nested dict. A list
    the data does not hold yet starts from its default, so ``tracker.k_p.2=4`` works on a
    scenario that leaves ``tracker.k_p`` at its default."""
    if "=" not in assignment:
        raise ValueError(f"--set expects dotted.key=value, got {assignment!r}")
    key, text = assignment.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    value = scenario_yaml.parse(text, f"--set {key}") if text.strip() else text
    node = data
    for i, part in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(node, list):
            node = node[_list_index(node, part, key)]
            continue
        if not isinstance(node, dict):
            raise ValueError(f"--set {key}: '{'.'.join(parts[:i])}' is a value, not a section")
        if part not in node or node[part] is None:
            default = _default_at(parts[:i + 1], data)
            if nxt.isdigit() and not isinstance(default, list):
                dotted = ".".join(parts[:i + 1])
                raise ValueError(f"--set {key}: '{dotted}' is not a list of the scenario or of its "
                                 f"defaults (a typo?); set a whole list with --set {dotted}=[...]")
            node[part] = default if isinstance(default, (list, dict)) else {}
        node = node[part]
    last = parts[-1]
    if isinstance(node, list):
        node[_list_index(node, last, key)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ValueError(f"--set {key}: '{'.'.join(parts[:-1])}' is a value, not a section")


@functools.lru_cache(maxsize=None)
def _default_data(schema=None) -> dict:
    """The typed dump of the defaults of ``schema`` (the whole scenario if None)."""
    return scenario_yaml.parse(yaml_dump_typed(schema() if schema else ScenarioConfig()), "the defaults")


def _default_at(parts: list[str], data: dict):
    """A copy of the default value at the dotted path ``parts`` (None if there is none):
    inside a variant section, the defaults of the type its tag chose in ``data``."""
    node, parts = _default_data(), list(parts)
    chosen = data.get(parts[0]) if parts[0] in VARIANTS else None
    for cls in VARIANTS.get(parts[0], ()):
        if getattr(chosen, "tag", None) == f"!{cls.__name__}":
            node, parts = _default_data(cls), parts[1:]
    for part in parts:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            return None
    return copy.deepcopy(node)


def _list_index(items: list, part: str, key: str) -> int:
    """The entry ``part`` of a list an override reaches into, or a ValueError naming
    ``key`` (not a number, or past the list's end: only existing entries can be set)."""
    if not part.isdigit():
        raise ValueError(f"--set {key}: expected a list index, got {part!r}")
    index = int(part)
    if index >= len(items):
        raise ValueError(f"--set {key}: index {index} is past the end of the list "
                         f"({len(items)} entries; set the whole list, or add the entry in the "
                         f"scenario file)")
    return index


def locate_model(model: str, scenario_dir: Optional[Path], name: str) -> str:
    """The SDF a ``*.model`` field names: an absolute path, or relative to the scenario
    file's folder first, then to the package's ``scenarios/`` (where the shipped models
    are; kept relative there). A ValueError naming ``name`` if neither has it."""
    path = Path(model)
    if path.is_absolute():
        candidates = [path]
    else:
        candidates = ([scenario_dir / path] if scenario_dir is not None else []) + [SCENARIOS_DIR / path]
    for candidate in candidates:
        if candidate.is_file():
            if candidate.resolve() == (SCENARIOS_DIR / path).resolve():
                return model
            return str(candidate.resolve())
    looked = ", ".join(dict.fromkeys(str(c.parent.resolve()) for c in candidates))
    raise ValueError(f"{name}: no file {model!r} (looked in {looked})")


def dump_scenario(config: ScenarioConfig) -> str:
    """YAML of every field of ``config`` that loads back to the same config (Drake's
    typed dump, with the type tags, and with ``null`` written for each optional field
    that is unset: the typed dump leaves those out, and loading would restore their
    defaults)."""
    return scenario_yaml.dump(_with_unset(config, scenario_yaml.parse(yaml_dump_typed(config), "the config")))


def _with_unset(value, data: dict) -> dict:
    """``data`` (the typed dump of the dataclass ``value``) with ``None`` for each unset
    optional field, in the order of the fields."""
    out = {}
    for f in fields(value):
        item = getattr(value, f.name)
        if item is None:
            out[f.name] = None
        elif f.name in data:
            entry = data[f.name]
            if is_dataclass(item) and isinstance(entry, dict):
                entry = _with_unset(item, entry) if not isinstance(entry, scenario_yaml.Tagged) \
                    else scenario_yaml.Tagged(entry.tag, _with_unset(item, entry))
            elif isinstance(item, list) and isinstance(entry, list):
                entry = [_with_unset(e, d) if is_dataclass(e) and isinstance(d, dict) else d
                         for e, d in zip(item, entry)]
            out[f.name] = entry
    out.update((key, entry) for key, entry in data.items() if key not in out)
    return out


def load_scenario(path: Optional[str | Path] = None, overrides: tuple[str, ...] = ()) -> ScenarioConfig:
    """Loads a scenario YAML (or the defaults when ``path`` is None) with overrides; the
    output of ``uavdiagram config`` (Drake's typed dump, tags included) loads back."""
    data = {}
    if path is not None:
        data = scenario_yaml.parse(Path(path).read_text(), str(path)) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a scenario must be a YAML mapping")
    data = copy.deepcopy(data)
    for assignment in overrides:
        apply_override(data, assignment)
    where = f"{path}: " if path else ""
    _refuse_values_for_sections(ScenarioConfig, data, where)
    try:
        config = _load_typed(data)
    except _LOAD_ERRORS as err:
        if isinstance(err, AssertionError):
            err = "a section where the scenario has a list or a value"
        bad = _first_bad_field(data)
        field_name = ".".join(str(p) for p in bad[0]) if bad else None
        if bad and "not iterable" in str(err) and not isinstance(bad[1], list):
            err = f"expected a list, got {bad[1]!r}"
        prefix = f"field '{field_name}': " if field_name and field_name not in str(err) else ""
        hint = _variant_hint(bad[0] if bad else ()) if "unknown to the schema" in str(err) else ""
        raise ValueError(f"{where}{prefix}{err}{hint}") from None
    try:
        scenario_dir = Path(path).resolve().parent if path is not None else None
        config.world.model = locate_model(config.world.model, scenario_dir, "world.model")
        config.vehicle.model = locate_model(config.vehicle.model, scenario_dir, "vehicle.model")
        config.validate()
    except ValueError as err:
        raise ValueError(f"{where}{err}") from None
    return config


def _section_types(hint) -> tuple[tuple, bool]:
    """The dataclass types a field of type ``hint`` holds and whether it may be null;
    ``()`` when the field is not a section (a value, a list, a Drake struct)."""
    args = get_args(hint) if get_origin(hint) is Union else (hint,)
    optional = type(None) in args
    types = tuple(a for a in args if is_dataclass(a))
    return (types, optional) if types and len(types) + optional == len(args) else ((), False)


#: the top-level fields holding one of several types (chosen by YAML tag), and those types
VARIANTS = {name: types for name, hint in get_type_hints(ScenarioConfig).items()
            if len(types := _section_types(hint)[0]) > 1}


def _expected(types: tuple, optional: bool) -> str:
    text = (" or ".join(f"!{t.__name__} {{...}}" for t in types) if len(types) > 1
            else "its parameters (a mapping, {} for the defaults)")
    return text + (" or null (off)" if optional else "")


def _refuse_values_for_sections(schema, data: dict, where: str, prefix: str = "") -> None:
    """Every section of ``data`` (a field whose type is a dataclass, a Union of them or
    an Optional one) must be a mapping, tagged for a Union's other types, or null where
    it is optional: a plain value there (``velocity_source: ideal``,
    ``obstacles.floor_below: false``) is refused naming what was expected. (Drake's
    loader would take a string for a Union of dataclasses.)"""
    hints = get_type_hints(schema)
    for f in fields(schema):
        if f.name not in data:
            continue
        types, optional = _section_types(hints[f.name])
        value, name = data[f.name], prefix + f.name
        if not types or (value is None and optional):
            continue
        if not isinstance(value, dict):
            raise ValueError(f"{where}{name}: expected {_expected(types, optional)}, got {value!r}")
        chosen = next((t for t in types if getattr(value, "tag", None) == f"!{t.__name__}"), types[0])
        _refuse_values_for_sections(chosen, value, where, name + ".")


def _variant_hint(path) -> str:
    """For a bad field inside a section that holds one of several types: which ones."""
    if path and path[0] in VARIANTS:
        tags = " or ".join(f"!{cls.__name__}" for cls in VARIANTS[path[0]])
        return (f" ({path[0]} holds one of {tags}, chosen by its YAML tag, e.g. "
                f"'{path[0]}: !{VARIANTS[path[0]][1].__name__} {{...}}'; untagged it is "
                f"!{VARIANTS[path[0]][0].__name__})")
    return ""


#: what pydrake's typed YAML loader raises on bad data (it asserts where a section meets
#: a list or a value)
_LOAD_ERRORS = (RuntimeError, ValueError, TypeError, AssertionError)


def _load_typed(data: dict) -> ScenarioConfig:
    return yaml_load_typed(schema=ScenarioConfig, data=scenario_yaml.dump(data), defaults=ScenarioConfig())


def _leaves(data, prefix=(), tags=()):
    """(path, value, tags) of every leaf of a nested dict (lists count as leaves); tags
    holds the type tag (or None) of each section on the path."""
    if isinstance(data, dict) and data:
        for key, value in data.items():
            yield from _leaves(value, prefix + (key,), tags + (getattr(value, "tag", None),))
    else:
        yield prefix, data, tags


def _first_bad_field(data: dict):
    """(path, value) of the first field that fails to load on its own (inside its tagged
    sections), if any."""
    for path, value, tags in _leaves(data):
        single = value
        for depth in range(len(path) - 1, -1, -1):
            section = {path[depth]: single}
            tag = tags[depth - 1] if depth > 0 else None
            single = scenario_yaml.Tagged(tag, section) if tag else section
        try:
            _load_typed(single)
        except _LOAD_ERRORS:
            return path, value
    return None
