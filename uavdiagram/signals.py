"""Signals of a finished run: the logged vectors plus the ground truth derived from the
plant state (true ^H v_Q, phi, theta, psi, psi_dot), for metrics and plots only."""

from dataclasses import dataclass

import numpy as np

from systems.frames import R_WB_from_quaternion, R_WQ_from_R_WB, euler_from_R_WQ, v_H_from_v_W


@dataclass
class Signal:
    """A sampled vector signal: ``data`` is (N, k) with one named column per entry."""

    t: np.ndarray
    data: np.ndarray
    columns: list[str]
    unit: str

    def at(self, t: np.ndarray) -> np.ndarray:
        """Zero-order-hold resampling at the times ``t`` (the last sample at or before)."""
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1)
        return self.data[i]


def in_modes(mode: Signal, t: np.ndarray, modes) -> np.ndarray:
    """Whether the logged supervisor ``mode`` (a FlightMode number) at each time ``t``
    is one of ``modes``."""
    return np.isin(np.rint(mode.at(t)[:, 0]), [float(m) for m in modes])


def from_logs(logs: dict, context) -> dict[str, Signal]:
    """The ``LoggedSignal``s of a diagram (``Wiring.logs``) as Signals, read from ``context``."""
    signals = {}
    for name, logged in logs.items():
        log = logged.sink.FindLog(context)
        signals[name] = Signal(log.sample_times().copy(), log.data()[logged.rows].T.copy(),
                               logged.columns, logged.unit)
    return signals


def collect(sim_diagram, context) -> dict[str, Signal]:
    """Every logged signal of a run, plus derived ground truth under ``true_*`` names."""
    signals = from_logs(sim_diagram.logs, context)
    signals.update(ground_truth(signals["body_state"]))
    return signals


def ground_truth(body_state: Signal) -> dict[str, Signal]:
    """True Euler angles (paper convention), ^H v_Q and psi_dot from the plant state."""
    x = body_state.data
    euler = np.array([euler_from_R_WQ(R_WQ_from_R_WB(R_WB_from_quaternion(q))) for q in x[:, 0:4]])
    v_H = np.array([v_H_from_v_W(v_W, psi) for v_W, psi in zip(x[:, 10:13], euler[:, 2])])
    psi = np.unwrap(euler[:, 2])
    t = body_state.t
    psi_dot = np.gradient(psi, t) if len(t) > 1 else np.zeros_like(psi)
    return {
        "true_euler": Signal(t, np.column_stack([euler[:, :2], psi]), ["phi", "theta", "psi"], "rad"),
        "true_v_H": Signal(t, v_H, ["v_x", "v_y", "v_z"], "m/s (H)"),
        "true_psi_dot": Signal(t, psi_dot[:, None], ["psi_dot"], "rad/s"),
        "true_position": Signal(t, x[:, 4:7], ["x", "y", "z"], "m (W)"),
    }
