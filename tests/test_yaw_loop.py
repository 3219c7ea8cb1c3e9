"""Yaw-loop analysis (paper Sec. III, eqs. 4-5): the block-by-block linearisation of the
simulation's own systems agrees with the nonlinear simulation, and the outputs are
written for the user."""

import json

import numpy as np
import pytest

from analysis.yaw_loop import fit_sinusoid, run_yaw_analysis
from uavdiagram.config import NO_CAMERA, load_scenario
from uavdiagram.yaw_loop_model import build_yaw_loop, margins, response, yaw_response


@pytest.fixture(scope="module")
def config():
    return load_scenario(None, NO_CAMERA)


@pytest.fixture(scope="module")
def loop(config):
    return build_yaw_loop(config)


def test_yaw_rate_tracks_slow_commands_and_rolls_off(loop):
    gain, phase = response(loop, 0.01)
    assert gain == pytest.approx(1.0, abs=0.01) and abs(phase) < 0.01  # integral action
    assert response(loop, 100.0)[0] < 0.1  # beyond the yaw bandwidth
    gm, pm = margins(loop)
    assert gm > 2.0 and 30.0 < pm < 120.0


def test_yaw_response_integrates_the_rate_behind_the_command(loop):
    """A 0.1 rad/s step at 1 s: psi stays 0 before it, falls behind 0.1 (t - 1) by the
    loop's rise (between 5 and 50 mrad: 0.05-0.5 s of the command), and, the tracker's
    rate integral driving the accumulated rate error to 0, catches up (within 2 mrad at
    15 s, growing at 0.1 rad/s); sampled at 10 ms or at the loop's own 2 ms, the held
    input gives the same psi at common times."""
    t = np.round(np.arange(0.0, 15.0, 0.01), 10)
    psi = yaw_response(loop, t, np.where(t >= 1.0, 0.1, 0.0))
    assert np.abs(psi[t < 1.0]).max() < 1e-12
    lag = 0.1 * np.maximum(t - 1.0, 0.0) - psi
    assert 0.005 < lag.max() < 0.05
    assert abs(lag[-1]) < 0.002
    assert (psi[-1] - psi[-101]) / 1.0 == pytest.approx(0.1, rel=2e-3)
    fine = np.round(np.arange(0.0, 15.0, loop.dt), 10)
    psi_fine = yaw_response(loop, fine, np.where(fine >= 1.0, 0.1, 0.0))
    np.testing.assert_allclose(psi_fine[::5], psi, atol=1e-9)


def test_sinusoid_fit_recovers_gain_and_phase():
    t = np.linspace(0, 20, 5001)
    c = fit_sinusoid(t, 0.7 * np.sin(1.3 * t - 0.4) + 0.2 + 0.01 * t, 1.3)
    assert abs(c) == pytest.approx(0.7, rel=1e-6) and np.angle(c) == pytest.approx(-0.4, abs=1e-6)


def test_linear_model_matches_nonlinear_simulation(config, tmp_path):
    result = run_yaw_analysis(config, tmp_path, omega=1.0, amplitude=0.5, validation_omegas=(2.0, 4.0))
    for row in result["validation"]:
        assert row["gain_sim"] == pytest.approx(row["gain_linear"], rel=0.05)
        assert np.degrees(abs(row["phase_sim_rad"] - row["phase_linear_rad"])) < 5.0
    saved = json.loads((tmp_path / "yaw_response.json").read_text())
    assert {"omega", "A_prime", "phi_omega_rad", "gain_margin_db", "phase_margin_deg",
            "validation"} <= saved.keys()
    assert saved["phi_omega_rad"] < 0 < saved["A_prime"]
    assert (tmp_path / "yaw_bode.png").stat().st_size > 20_000
