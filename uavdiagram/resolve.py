"""The one step between loading a scenario and building its diagram: every value the
run derives from others is computed here, so that ``uavdiagram config FILE`` prints
what the run will use and the builder only reads (load, resolve, then build and run).

* ``reference.alpha_0_from_camera``: alpha_0 of eq. 6 from the camera mounting R_C^Q;
* ``reference.pan_factors: auto``: A'_omega, phi_omega of eq. 5 from the linearised
  closed yaw loop (``uavdiagram.yaw_loop_model``) at ``generator.omega``;
* ``supervisor.pan_ramp_s: null`` with pan-scanning: one pan period, 2 pi / omega.

Each resolved value is written into the config and its switch turned to "as given"
(``alpha_0_from_camera: false``, ``pan_factors: config``), so resolving twice changes
nothing and the printed config, loaded again, runs the same.
"""

import copy

import numpy as np

from systems.reference_generator import alpha_0_from_mounting
from uavdiagram.config import ScenarioConfig
from uavdiagram.vehicle import mounting_R_QC
from uavdiagram.yaw_loop_model import build_yaw_loop, response


def resolve(config: ScenarioConfig) -> ScenarioConfig:
    """A copy of ``config`` with the derived values above filled in."""
    out = copy.deepcopy(config)
    reference, generator = out.reference, out.reference.generator
    if reference.alpha_0_from_camera:
        generator.alpha_0 = alpha_0_from_mounting(mounting_R_QC(out.camera))
        reference.alpha_0_from_camera = False
    if reference.pan_factors == "auto":
        A_prime, phi_omega = response(build_yaw_loop(out), generator.omega)
        generator.A_prime, generator.phi_omega = float(A_prime), float(phi_omega)
        reference.pan_factors = "config"
    if out.supervisor.pan_ramp_s is None and generator.pan_scanning:
        out.supervisor.pan_ramp_s = float(2 * np.pi / generator.omega)
    return out
