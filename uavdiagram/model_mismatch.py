"""Model mismatch: the onboard software's nominal vehicle and camera calibration differ
from the plant (the real vehicle is weighed, its inertia taken from CAD, its rotors'
thrust constant measured on a stand, and the camera's mounting calibrated, each with
an error).

With the magnitudes of :class:`ModelMismatchParams`, drawn once per scenario from a
generator seeded with ``seed``:

* the tracker's mass and each principal inertia are the plant's times (1 + s e), with
  e the configured fraction and s = +-1 a random sign per quantity;
* the thrust constant: the tracker's mixer takes a command of u N for u N of thrust,
  while each rotor produces (1 + s e_T) u (and its reaction moment scales with it);
* the estimator's camera extrinsics: R_C^Q rotated by ``camera_rotation_deg`` about a
  random axis (in Q), ^Q p_C shifted by ``camera_position_mm`` in a random direction.

The plant, its camera mounting and everything evaluated against ground truth stay as
configured; only what the onboard software believes changes.
"""

from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from systems.frames import so3_exp
from systems.velocity_tracker import VehicleNominal


@dataclass
class ModelMismatchParams:
    """Errors of the onboard models (module docstring)."""

    mass_fraction: float = 0.03
    """|error| of the tracker's mass [1] (a kitchen scale and a battery change: a few %)."""
    inertia_fraction: float = 0.05
    """|error| of each principal inertia [1] (CAD without cables and glue)."""
    thrust_constant_fraction: float = 0.04
    """|error| of the rotors' thrust per command [1] (stand tests vs. the battery's voltage)."""
    camera_rotation_deg: float = 1.5
    """Angle of the error of the estimator's R_C^Q [deg] (plastic bars, Sec. II: 1-2 deg)."""
    camera_position_mm: float = 5.0
    """Length of the error of the estimator's ^Q p_C [mm]."""
    seed: Optional[int] = None
    """Seed of the signs and directions; null: the scenario's ``seed`` (``resolve``
    writes it in)."""

    def validate(self) -> None:
        """Raises ValueError naming the first invalid field."""
        for name, upper in (("mass_fraction", 0.5), ("inertia_fraction", 0.5),
                            ("thrust_constant_fraction", 0.5), ("camera_rotation_deg", 20.0),
                            ("camera_position_mm", 100.0)):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value <= upper):
                raise ValueError(f"realism.model_mismatch.{name} must lie in [0, {upper:g}], got {value!r}")

    def draw(self, scenario_seed: int) -> "DrawnMismatch":
        """The signed errors of ``seed``, or of ``scenario_seed`` when it is null (module docstring)."""
        rng = np.random.default_rng([scenario_seed if self.seed is None else self.seed, 15])
        signs = rng.choice([-1.0, 1.0], size=5)
        axis, direction = _unit(rng.standard_normal(3)), _unit(rng.standard_normal(3))
        return DrawnMismatch(
            mass=signs[0] * self.mass_fraction, inertia=signs[1:4] * self.inertia_fraction,
            thrust_constant=signs[4] * self.thrust_constant_fraction,
            camera_rotation_Q=np.radians(self.camera_rotation_deg) * axis,
            camera_position_Q=1e-3 * self.camera_position_mm * direction)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class DrawnMismatch:
    """Signed relative errors and the calibration's rotation vector [rad] and shift [m] in Q."""

    mass: float
    inertia: np.ndarray
    thrust_constant: float
    camera_rotation_Q: np.ndarray
    camera_position_Q: np.ndarray

    def nominal(self, plant_nominal: VehicleNominal) -> VehicleNominal:
        """The tracker's model of a plant whose exact values are ``plant_nominal``."""
        return replace(plant_nominal, mass_kg=plant_nominal.mass_kg * (1 + self.mass),
                       inertia_diag_kgm2=tuple(np.asarray(plant_nominal.inertia_diag_kgm2) * (1 + self.inertia)))

    def calibration(self, R_QC: np.ndarray, p_QC: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R_C^Q, ^Q p_C) the estimator uses for the true mounting (R_QC, p_QC)."""
        return so3_exp(self.camera_rotation_Q) @ R_QC, np.asarray(p_QC, dtype=float) + self.camera_position_Q


def thrust_scale(mismatch: DrawnMismatch | None) -> float:
    """What each rotor gives per newton commanded (1 without mismatch)."""
    return 1.0 if mismatch is None else 1.0 + mismatch.thrust_constant


def drawn(mismatch: ModelMismatchParams | None, scenario_seed: int) -> DrawnMismatch | None:
    """The drawn errors (``ModelMismatchParams.draw``), or None without mismatch."""
    return None if mismatch is None else mismatch.draw(scenario_seed)
