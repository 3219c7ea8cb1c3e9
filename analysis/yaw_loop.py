"""Frequency response of the closed yaw loop (paper Sec. III, eqs. 4-5): the linear
model of ``uavdiagram.yaw_loop_model`` checked against the nonlinear simulation, its
margins, and the Bode plot.

``validate`` runs the nonlinear analysis diagram (``uavdiagram.analysis_diagram``) with
ψ̇_r = A sin(ωt) and fits the yaw-rate response at ω.
"""

import json
from pathlib import Path

import control
import numpy as np

from uavdiagram.analysis_diagram import simulate_yaw_sine
from uavdiagram.config import ScenarioConfig
from uavdiagram.yaw_loop_model import YawLoop, build_yaw_loop, margins, response

#: frequencies [rad/s] at which the linear model is checked against the simulation
VALIDATION_OMEGAS = (0.5, 1.0, 2.0, 4.0)


def fit_sinusoid(t: np.ndarray, y: np.ndarray, omega: float) -> complex:
    """Least-squares phasor c of y ≈ Im(c e^{jωt}) + offset + drift (amplitude |c|, phase ∠c)."""
    X = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t), t])
    s, c, _, _ = np.linalg.lstsq(X, y, rcond=None)[0]
    return complex(s, c)


def validate(config: ScenarioConfig, amplitude: float, omega: float, periods: int = 3,
             settle_s: float = 3.0) -> dict:
    """Linear vs nonlinear gain and phase of the yaw-rate response at ω."""
    duration = settle_s + periods * 2 * np.pi / omega
    run = simulate_yaw_sine(config, amplitude, omega, duration)
    keep = run.t >= settle_s
    reference = fit_sinusoid(run.t[keep], run.psi_dot_r[keep], omega)
    measured = fit_sinusoid(run.t[keep], run.psi_dot[keep], omega)
    ratio = measured / reference
    return {"gain_sim": abs(ratio), "phase_sim_rad": float(np.angle(ratio))}


def analyze(config: ScenarioConfig, omega: float, amplitude: float,
            validation_omegas=VALIDATION_OMEGAS) -> tuple[dict, YawLoop]:
    """Everything ``yaw_response.json`` holds."""
    loop = build_yaw_loop(config)
    A_prime, phi = response(loop, omega)
    gm, pm = margins(loop)
    rows = []
    for w in validation_omegas:
        gain, phase = response(loop, w)
        rows.append({"omega": w, "gain_linear": gain, "phase_linear_rad": phase,
                     **validate(config, amplitude, w)})
    return {"omega": omega, "A": amplitude, "A_prime": A_prime, "phi_omega_rad": phi,
            "time_shift_s": -phi / omega, "gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm)
            else float("inf"), "phase_margin_deg": float(pm), "validation": rows}, loop


def write_bode(loop: YawLoop, result: dict, path: Path) -> None:
    """Bode plot of ψ̇/ψ̇_r (with the nonlinear validation points) and of the loop gain."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = np.logspace(-1, np.log10(np.pi / loop.dt) - 0.05, 400)
    fig, (ax_mag, ax_phase) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for system, label, colour in ((loop.closed[0, 0], r"closed loop $\dot\psi/\dot\psi_r$", "tab:blue"),
                                  (loop.loop_gain, "loop gain L (broken at $\\hat\\omega_z$)", "tab:gray")):
        resp = control.frequency_response(system, w)
        ax_mag.semilogx(w, 20 * np.log10(np.abs(resp.complex)), color=colour, label=label)
        ax_phase.semilogx(w, np.degrees(np.unwrap(np.angle(resp.complex))), color=colour)
    rows = result["validation"]
    ax_mag.semilogx([r["omega"] for r in rows], [20 * np.log10(r["gain_sim"]) for r in rows], "o",
                    color="tab:red", label="nonlinear simulation")
    ax_phase.semilogx([r["omega"] for r in rows], [np.degrees(r["phase_sim_rad"]) for r in rows], "o",
                      color="tab:red")
    ax_mag.axvline(result["omega"], color="tab:green", lw=0.8, ls="--", label=r"pan-scanning $\omega$")
    ax_phase.axvline(result["omega"], color="tab:green", lw=0.8, ls="--")
    ax_mag.set_ylabel("magnitude [dB]")
    ax_phase.set_ylabel("phase [deg]")
    ax_phase.set_xlabel(r"$\omega$ [rad/s]")
    for ax in (ax_mag, ax_phase):
        ax.grid(True, which="both", alpha=0.3)
    ax_mag.legend(fontsize=8)
    fig.suptitle(f"Yaw loop: A'_ω = {result['A_prime']:.3f}, φ_ω = {result['phi_omega_rad']:.3f} rad "
                 f"at ω = {result['omega']} rad/s; GM {result['gain_margin_db']:.1f} dB, "
                 f"PM {result['phase_margin_deg']:.0f}°", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_yaw_analysis(config: ScenarioConfig, out_dir: Path, omega: float, amplitude: float,
                     validation_omegas=VALIDATION_OMEGAS) -> dict:
    """Writes ``yaw_response.json`` and ``yaw_bode.png`` into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    result, loop = analyze(config, omega, amplitude, validation_omegas)
    (out_dir / "yaw_response.json").write_text(json.dumps(result, indent=2) + "\n")
    write_bode(loop, result, out_dir / "yaw_bode.png")
    return result
