"""Run metrics (``metrics.json``): a public interface, keys are not renamed lightly.

Every metric is computed from the logged signals after the run; ground truth is used
here for evaluation only. A metric that is undefined for a run (an RMSE over no samples,
a pan that never locked, a distance with no obstacle in the log) is NaN or infinite in
the dict and ``null`` in ``metrics.json`` (:func:`metrics_to_json`: strict JSON).
"""

import json
import math

import numpy as np

from systems.flight_supervisor import AIRBORNE_MODES, FlightMode
from systems.proximity_monitor import D_FLOOR, D_OBSTACLE, FLOOR_CONTACTS, OBSTACLE_CONTACTS
from uavdiagram.signals import Signal, in_modes
from uavdiagram.yaw_loop_model import build_yaw_loop, yaw_response


def _rmse(error: np.ndarray) -> float:
    if error.size == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.sum(error ** 2, axis=-1))))


def _episodes(active: np.ndarray) -> int:
    """Number of rising edges of a boolean sequence (separate contact episodes)."""
    a = np.asarray(active, dtype=bool)
    return int(np.count_nonzero(a[1:] & ~a[:-1]) + (1 if a.size and a[0] else 0))


def flying_mask(signals: dict[str, Signal], t: np.ndarray, settle_s: float = 1.0) -> np.ndarray:
    """Samples in FLYING mode, at least ``settle_s`` after entering it."""
    mode = signals["mode"].at(t)[:, 0]
    flying = mode == FlightMode.FLYING
    if not flying.any():
        return flying
    t_enter = t[np.argmax(flying)]
    return flying & (t >= t_enter + settle_s)


#: modes in which the vehicle flies at height: a floor contact there is a collision
AT_HEIGHT_MODES = (FlightMode.FLYING, FlightMode.HOLD)


def true_distance(signals: dict[str, Signal]) -> np.ndarray:
    """Ground-truth distance from O_Q to the surroundings at the proximity samples (paper
    Fig. 8): obstacles, walls and ceiling, and the floor once flying (evaluation only)."""
    prox = signals["proximity"]
    airborne = in_modes(signals["mode"], prox.t, AT_HEIGHT_MODES)
    d_true = prox.data[:, D_OBSTACLE].copy()
    d_true[airborne] = np.minimum(d_true[airborne], prox.data[airborne, D_FLOOR])
    return d_true


def estimated_distance(signals: dict[str, Signal], t: np.ndarray) -> np.ndarray:
    """Onboard estimate of the same distance at times t: the nearest point the obstacle
    avoidance acts on (the map's cells and the floor below; inf when there is none)."""
    return signals["estimated_distance"].at(t)[:, 0]


def _tracking_metrics(signals: dict[str, Signal], t: np.ndarray, flying: np.ndarray) -> dict:
    """RMS errors of the velocity tracking (true vs v_r), the velocity estimate and the
    attitude estimate over the settled FLYING samples ``flying``, and of the two
    velocities over the whole airborne flight (``..._airborne``: take-off, landing and
    the failsafe modes too). ``t``: the samples of the true state."""
    v_true = signals["true_v_H"].data
    v_r, v_hat = signals["v_r"].at(t), signals["v_hat"].at(t)
    att_error = signals["phi_theta_hat"].at(t) - signals["true_euler"].data[:, :2]
    airborne = in_modes(signals["mode"], t, AIRBORNE_MODES)
    return {
        "velocity_tracking_rmse_mps": _rmse(v_true[flying] - v_r[flying]),
        "velocity_estimate_rmse_mps": _rmse(v_hat[flying] - v_true[flying]),
        "attitude_estimate_rmse_deg": float(np.degrees(_rmse(att_error[flying]))),
        "velocity_tracking_rmse_airborne_mps": _rmse(v_true[airborne] - v_r[airborne]),
        "velocity_estimate_rmse_airborne_mps": _rmse(v_hat[airborne] - v_true[airborne]),
    }


def _obstacle_metrics(signals: dict[str, Signal], t: np.ndarray, d_true: np.ndarray,
                      flying: np.ndarray) -> dict:
    """Estimated vs true distance while flying (paper Fig. 8: "the estimated distance
    always underestimates the real distance"), strictly: the fraction of samples with
    estimate <= true, of the avoidance's points (map and floor below) and of the map's
    particles alone (``map_closest``; an empty map does not underestimate), and the
    largest overestimate (0 when there is none)."""
    if "estimated_distance" not in signals or not flying.any():
        return {}
    d_est = estimated_distance(signals, t)
    coverage = signals["map_coverage"].at(t)[:, 0]
    est, true = d_est[flying], d_true[flying]
    metrics = {
        "min_estimated_obstacle_distance_m": float(np.min(est)),
        "distance_underestimate_fraction": float(np.mean(est <= true)),
        "distance_overestimate_max_m": float(max(0.0, np.max(est - true))),
        "map_azimuth_coverage_deg": float(np.mean(coverage[flying])),
    }
    if "map_closest" in signals:
        d_map = signals["map_closest"].at(t)[flying, 3]
        metrics["distance_underestimate_fraction_map_only"] = float(np.mean(d_map <= true))
    return metrics


#: the pan frequency estimate has converged once within this relative error
PAN_LOCK_TOLERANCE = 0.02
def _centred_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Mean of x over the n samples centred on each (NaN where the window is incomplete)."""
    out = np.full(len(x), np.nan)
    if n < 1 or len(x) < n:
        return out
    c = np.concatenate([[0.0], np.cumsum(x)])
    half = n // 2
    out[half:len(x) - (n - 1 - half)] = (c[n:] - c[:-n]) / n
    return out


def operator_yaw(signals: dict[str, Signal], config, t: np.ndarray, flying: np.ndarray) -> np.ndarray:
    """The yaw [rad, from the start's] the operator's own commands give: psi_dot_d (what
    the supervisor passes while FLYING) through the linearised closed yaw loop
    (``uavdiagram.yaw_loop_model``, the same linearisation as ``pan_factors: auto``)."""
    psi_dot_d = signals["psi_dot_d"].at(t)[:, 0] * flying
    return yaw_response(build_yaw_loop(config), t, psi_dot_d)


def _pan_metrics(signals: dict[str, Signal], config, t: np.ndarray, flying: np.ndarray) -> dict:
    """The pan compensator's frequency tracking (Sec. VI-B) against the commanded omega,
    ``flying`` the FLYING samples (the pan starts on entering FLYING).
    ``pan_convergence_s``: from the pan's start to the time the estimate enters
    ``PAN_LOCK_TOLERANCE`` of omega, locked, and stays there for the rest of the flying
    samples (inf if it never does); ``pan_frequency_error_rel``: mean |omega_hat/omega - 1|
    over the flying samples from one period after that (NaN if the flight ends first)."""
    omega = config.reference.generator.omega
    omega_hat = signals["pan_omega_hat"].at(t)[:, 0]
    locked = signals["pan_locked"].at(t)[:, 0] > 0.5
    converged = flying & locked & (np.abs(omega_hat / omega - 1.0) < PAN_LOCK_TOLERANCE)
    outside = np.flatnonzero(flying & ~converged)
    stays = converged.copy()
    if outside.size:
        stays[:outside[-1] + 1] = False
    if not stays.any():
        return {"pan_convergence_s": float("inf")}
    t_converged = t[np.argmax(stays)]
    after = flying & (t >= t_converged + 2 * np.pi / omega)
    return {
        "pan_convergence_s": float(t_converged - t[np.argmax(flying)]),
        "pan_frequency_error_rel": float(np.mean(np.abs(omega_hat[after] / omega - 1.0)))
        if after.any() else float("nan"),
    }


def _view_residual_metrics(signals: dict[str, Signal], config, t: np.ndarray, flying: np.ndarray,
                           psi_operator: np.ndarray) -> dict:
    """The operator view's yaw residual (Sec. VI-B, "an oscillation-free frame subject to
    the operator commands only") against ground truth, over the flying samples from one
    pan period after the compensator first locks (psi_hat_s fades in from the lock on),
    turns included. The true pan displacement is the true yaw minus ``psi_operator`` (the
    operator's part, :func:`operator_yaw`), less its mean over one pan period centred on
    each sample (the slow drift the yaw-rate loop does not hold; samples within half a
    period of the flight's ends have no centred period and are left out); the residual
    is it minus psi_hat_s: its RMS, the 95th percentile of its magnitude, and
    ``operator_view_residual_coverage``, the fraction of the flying time they cover
    (0 with no lock)."""
    omega = config.reference.generator.omega
    locked = flying & (signals["pan_locked"].at(t)[:, 0] > 0.5)
    if not locked.any():
        return {"operator_view_residual_coverage": 0.0}
    pan_yaw = np.unwrap(signals["true_euler"].at(t)[:, 2]) - psi_operator
    window = int(round(2 * np.pi / omega / np.mean(np.diff(t))))
    displacement = pan_yaw - _centred_mean(pan_yaw, window)
    covered = (flying & (t >= t[np.argmax(locked)] + 2 * np.pi / omega)
               & (_centred_mean(flying.astype(float), window) > 1.0 - 1e-9))
    residual = np.abs(displacement - signals["psi_hat_s"].at(t)[:, 0])[covered]
    if not residual.size:
        return {"operator_view_residual_coverage": 0.0}
    return {
        "operator_view_residual_yaw_deg": float(np.degrees(np.sqrt(np.mean(residual ** 2)))),
        "operator_view_residual_p95_deg": float(np.degrees(np.percentile(residual, 95))),
        "operator_view_residual_coverage": float(np.count_nonzero(covered) / np.count_nonzero(flying)),
    }


def _compensator_metrics(signals: dict[str, Signal], config, t: np.ndarray, flying: np.ndarray) -> dict:
    """Pan and operator-view metrics when the run pans and compensates (any operator), over
    the ``flying`` samples (FLYING, from entering it)."""
    if not (config.reference.generator.pan_scanning and "psi_hat_s" in signals and flying.any()):
        return {}
    return {**_pan_metrics(signals, config, t, flying),
            **_view_residual_metrics(signals, config, t, flying, operator_yaw(signals, config, t, flying))}


def _haptic_metrics(signals: dict[str, Signal]) -> dict:
    """The largest force the device renders to the operator while flying (Sec. VI-A:
    "the operator feels high opposing forces" at the obstacle) and when it happens;
    from 1 s after take-off (``flying_mask``), past the pan's start."""
    if "tau_applied" not in signals:
        return {}
    tau = signals["tau_applied"]
    flying = flying_mask(signals, tau.t)
    if not flying.any():
        return {}
    norm = np.where(flying, np.linalg.norm(tau.data, axis=1), 0.0)
    i = int(np.argmax(norm))
    return {"haptic_force_max_N": float(norm[i]), "haptic_force_max_time_s": float(tau.t[i])}


def _failsafe_metrics(signals: dict[str, Signal], config, t: np.ndarray) -> dict:
    """The failsafe and the estimate over the whole flight, faults included (evaluation
    only): HOLD and FAILSAFE_LANDING episodes; the largest true speed while the estimate
    is untrusted (the supervisor's test on sigma_v, or a failsafe mode); the largest
    velocity estimate error while airborne, outside the fault windows (each extended
    by ``FAULT_SETTLE_S``) and inside them; the largest height error against the commanded height (the
    height when FLYING starts plus the integral of -v_r_z while at height)."""
    mode = signals["mode"].at(t)[:, 0]
    metrics = {"failsafe_holds": _episodes(mode == FlightMode.HOLD),
               "failsafe_landings": _episodes(mode == FlightMode.FAILSAFE_LANDING)}
    airborne = in_modes(signals["mode"], t, AIRBORNE_MODES)
    if not airborne.any():
        return metrics
    v_true = signals["true_v_H"].at(t)
    error = np.linalg.norm(signals["v_hat"].at(t) - v_true, axis=1)
    error = np.where(np.isfinite(error), error, np.inf)
    limit = config.supervisor.max_velocity_sigma_mps
    sigma = signals["velocity_sigma"].at(t)[:, 0]
    untrusted = in_modes(signals["mode"], t, (FlightMode.HOLD, FlightMode.FAILSAFE_LANDING))
    if limit is not None:
        untrusted |= ~(sigma <= limit)
    untrusted &= airborne
    in_faults = np.zeros_like(airborne)
    for fault in config.faults:
        in_faults |= (t >= fault.start_s) & (t < fault.end_s + FAULT_SETTLE_S)
    outside, inside = airborne & ~in_faults, airborne & in_faults
    speed = np.linalg.norm(v_true, axis=1)
    metrics.update(
        max_speed_during_estimate_loss_mps=float(np.max(speed[untrusted])) if untrusted.any() else 0.0,
        max_velocity_error_mps=float(np.max(error[airborne])),
        max_velocity_error_outside_faults_mps=float(np.max(error[outside])) if outside.any()
        else float("nan"),
        max_velocity_error_in_faults_mps=float(np.max(error[inside])) if inside.any() else float("nan"))
    at_height = in_modes(signals["mode"], t, AT_HEIGHT_MODES)
    if at_height.any():
        dt = np.diff(t, prepend=t[0])
        # every commanded climb or descent once airborne, the failsafe landing's included
        climb = np.cumsum(np.where(airborne, -signals["v_r"].at(t)[:, 2] * dt, 0.0))
        height = signals["true_position"].at(t)[:, 2]  # W is z-up
        i0 = int(np.argmax(at_height))
        commanded = height[i0] + climb - climb[i0]
        metrics["height_error_max_m"] = float(np.max(np.abs(height - commanded)[at_height]))
    return metrics


def _no_data_metrics(signals: dict[str, Signal], t: np.ndarray, flying: np.ndarray) -> dict:
    """"No data, no go" (eq. A5 of the avoidance): ``unknown_motion_limited_s``, the
    flying time while the cap on motion into unknown space acted, and
    ``max_speed_into_unknown_mps``, the largest true horizontal speed at those times
    (0 when it never acted). Empty without the free-space evidence."""
    if "no_data_limited" not in signals or t.size < 2:
        return {}
    limited = (signals["no_data_limited"].at(t)[:, 0] > 0.5) & flying
    speed = np.linalg.norm(signals["true_v_H"].data[:, :2], axis=1)
    return {"unknown_motion_limited_s": float(np.count_nonzero(limited) * np.mean(np.diff(t))),
            "max_speed_into_unknown_mps": float(speed[limited].max()) if limited.any() else 0.0}


#: the velocity error is judged from this long after a fault window ends [s]
FAULT_SETTLE_S = 0.5


def compute_metrics(signals: dict[str, Signal], wall_time_s: float, config) -> dict:
    """The metrics of one run of ``config``."""
    t = signals["body_state"].t
    sim_time = float(t[-1]) if t.size else 0.0
    flying, flying_all = flying_mask(signals, t), flying_mask(signals, t, 0.0)
    rotor = signals["rotor_command"].data

    prox = signals["proximity"]
    airborne = in_modes(signals["mode"], prox.t, AT_HEIGHT_MODES)
    obstacle_contact = prox.data[:, OBSTACLE_CONTACTS] > 0
    floor_contact_in_flight = (prox.data[:, FLOOR_CONTACTS] > 0) & airborne
    d_true = true_distance(signals)

    obstacle = _obstacle_metrics(signals, prox.t, d_true, airborne)
    nan_events = (signals["tracker_nan_events"].data[-1, 0] + signals["attitude_nan_events"].data[-1, 0]
                  + np.count_nonzero(~np.isfinite(rotor).all(axis=1)))
    return {
        "sim_time_s": sim_time,
        "wall_time_s": float(wall_time_s),
        "realtime_factor": sim_time / wall_time_s if wall_time_s > 0 else float("inf"),
        **_tracking_metrics(signals, t, flying),
        "collisions": _episodes(obstacle_contact) + _episodes(floor_contact_in_flight),
        "min_true_obstacle_distance_m": float(np.min(d_true)) if d_true.size else float("inf"),
        "nan_events": int(nan_events),
        "odometry_failures": int(signals["odometry_failures"].data[-1, 0])
        if "odometry_failures" in signals else 0,
        **obstacle,
        **_compensator_metrics(signals, config, t, flying_all),
        **_haptic_metrics(signals),
        **_failsafe_metrics(signals, config, t),
        **_no_data_metrics(signals, t, flying),
        "flying_time_s": float(np.count_nonzero(flying_all) * np.mean(np.diff(t)))
        if t.size > 1 else 0.0,
        "final_mode": FlightMode(int(signals["mode"].data[-1, 0])).name,
        "max_rotor_command_N": float(np.nanmax(rotor)) if rotor.size else 0.0,
    }


def _json_safe(value):
    """``value`` with every non-finite float replaced by None (strict JSON has no NaN)."""
    if isinstance(value, dict):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(item) for item in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def metrics_to_json(metrics) -> str:
    """Strict JSON of a metrics dict (or a list of them): undefined values as ``null``."""
    return json.dumps(_json_safe(metrics), indent=2, allow_nan=False)
