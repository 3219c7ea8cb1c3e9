"""Resolving a scenario before building: alpha_0 from the camera mounting (eq. 6),
A'_omega and phi_omega from the linearised yaw loop (eq. 5), the pan's fade-in ramp;
once, visibly (``uavdiagram config``), without touching the loaded config."""

import math

import pytest
from pydrake.common.yaml import yaml_dump_typed

from uavdiagram.cli import main
from uavdiagram.config import load_scenario
from uavdiagram.resolve import resolve
from uavdiagram.world import SCENARIOS_DIR
from uavdiagram.yaw_loop_model import build_yaw_loop, response


def test_resolve_fills_the_derived_values_and_turns_their_switches_off():
    loaded = load_scenario(None, ("reference.generator.omega=0.8", "realism=null"))
    resolved = resolve(loaded)
    generator = resolved.reference.generator
    assert generator.alpha_0 == pytest.approx(math.radians(45.0))  # the camera 45 deg right
    A_prime, phi = response(build_yaw_loop(loaded), 0.8)
    assert (generator.A_prime, generator.phi_omega) == (pytest.approx(A_prime), pytest.approx(phi))
    assert 0.5 < generator.A_prime < 1.5 and generator.phi_omega < 0.0  # a lagging loop
    assert resolved.supervisor.pan_ramp_s == pytest.approx(2 * math.pi / 0.8)
    assert resolved.reference.pan_factors == "config" and not resolved.reference.alpha_0_from_camera
    # the loaded config is untouched, and resolving again changes nothing
    assert loaded.reference.pan_factors == "auto" and loaded.supervisor.pan_ramp_s is None
    assert yaml_dump_typed(resolve(resolved)) == yaml_dump_typed(resolved)


def test_values_given_as_config_are_kept():
    loaded = load_scenario(None, ("reference.pan_factors=config", "reference.generator.A_prime=0.7",
                                  "reference.generator.phi_omega=-0.2", "reference.alpha_0_from_camera=false",
                                  "reference.generator.alpha_0=0.3", "reference.generator.pan_scanning=false"))
    generator = resolve(loaded).reference.generator
    assert (generator.A_prime, generator.phi_omega, generator.alpha_0) == (0.7, -0.2, 0.3)
    assert resolve(loaded).supervisor.pan_ramp_s is None  # no pan: no ramp


def test_config_command_prints_the_values_the_run_uses(capsys):
    arena = SCENARIOS_DIR / "arena.yaml"
    assert main(["config", str(arena), "--set", "reference.generator.omega=0.8"]) == 0
    text = capsys.readouterr().out
    expected = resolve(load_scenario(arena, ("reference.generator.omega=0.8",)))
    assert "pan_factors: config" in text and "alpha_0_from_camera: false" in text
    assert f"A_prime: {expected.reference.generator.A_prime!r}" in text
    assert f"pan_ramp_s: {expected.supervisor.pan_ramp_s!r}" in text
