"""The onboard models' mismatch with the plant (uavdiagram/model_mismatch.py) and the
realism profiles of the configuration."""

import numpy as np
import pytest

from systems.frames import R_QC as mounting
from systems.velocity_tracker import VehicleNominal
from uavdiagram.config import PROFILES, ScenarioConfig, load_scenario
from uavdiagram.diagram import build_simulation_diagram
from uavdiagram.model_mismatch import ModelMismatchParams
from uavdiagram.resolve import resolve
from uavdiagram.world import SCENARIOS_DIR

EXACT = VehicleNominal(mass_kg=1.0, inertia_diag_kgm2=(0.01, 0.02, 0.03), arm_length_m=0.25,
                       moment_ratio_m=0.016, max_thrust_per_rotor_N=4.5)


def _angle_deg(R):
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def test_the_drawn_errors_have_the_configured_sizes_and_seeded_signs():
    params = ModelMismatchParams(seed=4)
    drawn = params.draw(0)
    assert abs(drawn.mass) == 0.03 and abs(drawn.thrust_constant) == 0.04
    np.testing.assert_allclose(np.abs(drawn.inertia), 0.05)
    assert np.linalg.norm(drawn.camera_rotation_Q) == pytest.approx(np.radians(1.5))
    assert np.linalg.norm(drawn.camera_position_Q) == pytest.approx(0.005)
    again = ModelMismatchParams(seed=4).draw(0)
    assert again.mass == drawn.mass and np.array_equal(again.camera_rotation_Q, drawn.camera_rotation_Q)
    others = [ModelMismatchParams(seed=s).draw(0) for s in range(8)]
    assert len({(d.mass, d.thrust_constant) for d in others}) > 1  # the seed moves the signs


def test_the_tracker_and_the_estimator_get_the_mismatched_values():
    drawn = ModelMismatchParams(seed=2).draw(0)
    nominal = drawn.nominal(EXACT)
    assert nominal.mass_kg == pytest.approx(1.0 + drawn.mass)
    np.testing.assert_allclose(nominal.inertia_diag_kgm2, np.array([0.01, 0.02, 0.03]) * (1 + drawn.inertia))
    assert nominal.arm_length_m == EXACT.arm_length_m
    R, p = mounting(np.radians(45), np.radians(30)), np.array([0.11, 0.11, 0.03])
    R_est, p_est = drawn.calibration(R, p)
    assert _angle_deg(R_est.T @ R) == pytest.approx(1.5)
    assert np.linalg.norm(p_est - p) == pytest.approx(0.005)


def test_a_null_seed_draws_from_the_scenarios_and_bad_sizes_are_named():
    assert ModelMismatchParams().draw(5).mass == ModelMismatchParams(seed=5).draw(0).mass
    with pytest.raises(ValueError, match="model_mismatch.camera_rotation_deg"):
        ModelMismatchParams(camera_rotation_deg=-1.0).validate()


def test_resolve_takes_the_scenario_seed_and_the_onboard_mounting():
    config = resolve(ScenarioConfig(seed=7))
    assert config.realism.model_mismatch.seed == 7
    ideal = resolve(load_scenario(SCENARIOS_DIR / "arena.yaml", PROFILES["ideal_sensing"]))
    assert ideal.realism is None
    assert ideal.reference.generator.alpha_0 == pytest.approx(np.radians(45.0))
    real = resolve(load_scenario(SCENARIOS_DIR / "arena.yaml"))
    # alpha_0 of the calibrated mounting: within the 1.5 deg calibration error of 45 deg
    assert 0 < abs(np.degrees(real.reference.generator.alpha_0) - 45.0) <= 1.5


def test_the_plant_keeps_its_values_and_the_onboard_blocks_get_the_nominal_ones():
    config = load_scenario(SCENARIOS_DIR / "arena.yaml", ("output.operator_video=false",))
    sim = build_simulation_diagram(config)
    drawn = sim.config.realism.model_mismatch.draw(0)
    ideal = build_simulation_diagram(load_scenario(SCENARIOS_DIR / "arena.yaml",
                                                   ("output.operator_video=false", "realism=null")))
    assert sim.vehicle.nominal.mass_kg == pytest.approx(ideal.vehicle.nominal.mass_kg * (1 + drawn.mass))
    np.testing.assert_array_equal(sim.vehicle.R_QC, ideal.vehicle.R_QC)  # the true mounting
    np.testing.assert_array_equal(ideal.vehicle.onboard_R_QC, ideal.vehicle.R_QC)
    assert _angle_deg(sim.vehicle.onboard_R_QC.T @ sim.vehicle.R_QC) == pytest.approx(1.5)
    assert "color_noise" in sim.systems and "color_noise" not in ideal.systems
