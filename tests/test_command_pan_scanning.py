"""Pan-scanning for a scripted operator (systems/command_pan_scanning.py, eqs. 4-6, 8)."""

import math

import numpy as np
import pytest

from systems.command_pan_scanning import CommandPanScanning
from systems.reference_generator import ReferenceGenerator, ReferenceGeneratorParams

PARAMS = ReferenceGeneratorParams(A=0.5, omega=1.0, A_prime=0.9, phi_omega=-0.2)


def outputs(system, t, v_d, psi_dot_d, gate=None):
    context = system.CreateDefaultContext()
    context.SetTime(t)
    system.GetInputPort("v_d").FixValue(context, v_d)
    system.GetInputPort("psi_dot_d").FixValue(context, [psi_dot_d])
    if gate is not None:
        system.GetInputPort("pan_gate").FixValue(context, [gate])
    return (system.GetOutputPort("v_d_H").Eval(context), system.GetOutputPort("psi_dot_r").Eval(context)[0],
            system.GetOutputPort("psi_bar_s").Eval(context)[0])


def test_hand_computed_pan_and_rotated_command():
    """t = 2 s: psi_dot_s = 0.5 sin 2 = 0.45465, psi_bar_s = -0.9 (0.5 / 1) cos(2 - 0.2)
    = 0.10224; a forward command in the centre frame reads (cos, -sin)(psi_bar_s) in H."""
    v_H, psi_dot_r, psi_bar_s = outputs(CommandPanScanning(PARAMS), 2.0, [0.4, 0.0, -0.1], 0.3)
    assert psi_dot_r == pytest.approx(0.3 + 0.5 * math.sin(2.0), abs=1e-12)
    assert psi_bar_s == pytest.approx(-0.9 * 0.5 * math.cos(1.8), abs=1e-12)
    assert psi_bar_s == pytest.approx(0.102241, abs=1e-6)
    np.testing.assert_allclose(v_H, [0.4 * math.cos(psi_bar_s), -0.4 * math.sin(psi_bar_s), -0.1], atol=1e-12)


def test_same_pan_terms_as_the_haptic_reference_generator():
    """The oscillation and carrier are those of the reference generator (one home of eqs. 4-5)."""
    generator, system = ReferenceGenerator(PARAMS), CommandPanScanning(PARAMS)
    for t in (0.3, 1.7, 4.1):
        _, psi_dot_r, psi_bar_s = outputs(system, t, [0.0, 0.0, 0.0], 0.0, gate=0.5)
        psi_dot_s, psi_bar, _ = generator.pan_scanning(t, 0.5)
        assert psi_dot_r == pytest.approx(psi_dot_s) and psi_bar_s == pytest.approx(psi_bar)


def test_gate_off_or_pan_off_pass_the_command_through():
    for system, gate in ((CommandPanScanning(PARAMS), 0.0),
                         (CommandPanScanning(ReferenceGeneratorParams(pan_scanning=False)), 1.0)):
        v_H, psi_dot_r, psi_bar_s = outputs(system, 2.0, [0.4, 0.1, 0.0], -0.2, gate=gate)
        np.testing.assert_allclose(v_H, [0.4, 0.1, 0.0])
        assert psi_dot_r == -0.2 and psi_bar_s == 0.0


def test_non_finite_inputs_become_hover_and_no_pan():
    system = CommandPanScanning(PARAMS)
    v_H, psi_dot_r, _ = outputs(system, 2.0, [np.nan, 0.0, 0.0], np.inf, gate=1.0)
    np.testing.assert_allclose(v_H, 0.0)
    assert psi_dot_r == pytest.approx(0.5 * math.sin(2.0))
    v_H, psi_dot_r, psi_bar_s = outputs(system, 2.0, [0.4, 0.0, 0.0], 0.0, gate=np.nan)
    np.testing.assert_allclose(v_H, [0.4, 0.0, 0.0])
    assert psi_dot_r == 0.0 and psi_bar_s == 0.0


def test_invalid_params_are_rejected():
    with pytest.raises(ValueError, match="omega"):
        CommandPanScanning(ReferenceGeneratorParams(omega=0.0))
