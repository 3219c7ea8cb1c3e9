"""The one step between loading a scenario and building its diagram: every value the
run derives from others is computed here, so that ``uavdiagram config FILE`` prints
what the run will use and the builder only reads (load, resolve, then build and run).

* ``reference.alpha_0_from_camera``: alpha_0 of eq. 6 from the camera mounting R_C^Q;
* ``reference.pan_factors: auto``: A'_omega, phi_omega of eq. 5 from the linearised
  closed yaw loop (``uavdiagram.yaw_loop_model``) at ``generator.omega``, of the vehicle
  the onboard software believes in (its nominal model: no model mismatch);
* ``supervisor.pan_ramp_s: null`` with pan-scanning: one pan period, 2 pi / omega;
* ``realism.model_mismatch.seed: null``: the scenario's ``seed`` (drawn before the two
  above, which use the onboard camera calibration and the tracker's nominal model).

A take-off before the attitude filter's ground alignment is done is logged here too, so
that ``uavdiagram config`` says it as well as a run.

Each resolved value is written into the config and its switch turned to "as given"
(``alpha_0_from_camera: false``, ``pan_factors: config``), so resolving twice changes
nothing and the printed config, loaded again, runs the same.
"""

import copy
import logging

import numpy as np

from systems.attitude_filter import ground_alignment_remaining
from systems.reference_generator import alpha_0_from_mounting
from uavdiagram.config import ScenarioConfig, realism_part
from uavdiagram.model_mismatch import drawn
from uavdiagram.vehicle import mounting_R_QC
from uavdiagram.yaw_loop_model import build_yaw_loop, response

LOG = logging.getLogger(__name__)

#: a take-off that leaves more of the gyro bias than this to the flight gains is logged
ALIGNMENT_REMAINING_WARN = 0.1


def resolve(config: ScenarioConfig) -> ScenarioConfig:
    """A copy of ``config`` with the derived values above filled in."""
    out = copy.deepcopy(config)
    mismatch = realism_part(out, "model_mismatch")
    if mismatch is not None and mismatch.seed is None:
        mismatch.seed = out.seed
    reference, generator = out.reference, out.reference.generator
    if reference.alpha_0_from_camera:
        R_QC = mounting_R_QC(out.camera)
        if mismatch is not None:  # the onboard calibration's mounting
            R_QC = drawn(mismatch, out.seed).calibration(R_QC, out.camera.p_QC_m)[0]
        generator.alpha_0 = alpha_0_from_mounting(R_QC)
        reference.alpha_0_from_camera = False
    if reference.pan_factors == "auto":
        A_prime, phi_omega = response(build_yaw_loop(_as_believed(out)), generator.omega)
        generator.A_prime, generator.phi_omega = A_prime, phi_omega
        reference.pan_factors = "config"
    if out.supervisor.pan_ramp_s is None and generator.pan_scanning:
        out.supervisor.pan_ramp_s = float(2 * np.pi / generator.omega)
    _warn_if_take_off_before_alignment(out)
    return out


def _as_believed(config: ScenarioConfig) -> ScenarioConfig:
    """``config`` as the onboard software sees the vehicle: its nominal model is the plant."""
    if realism_part(config, "model_mismatch") is None:
        return config
    believed = copy.deepcopy(config)
    believed.realism.model_mismatch = None
    return believed


def _warn_if_take_off_before_alignment(config: ScenarioConfig) -> None:
    """The attitude filter aligns at its fast gains only while resting before the first
    take-off: an earlier take-off is flown, and logged, with the rest of the gyro bias
    left to the flight gains (~20 s)."""
    remaining = ground_alignment_remaining(config.attitude_filter, config.supervisor.takeoff_time_s)
    if remaining > ALIGNMENT_REMAINING_WARN:
        LOG.warning("supervisor.takeoff_time_s = %.2f s: the attitude filter's ground alignment leaves "
                    "%.0f %% of the gyro bias at take-off (the flight gains remove it in ~20 s); "
                    "take off later for an aligned start", config.supervisor.takeoff_time_s,
                    100 * remaining)
