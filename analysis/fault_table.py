"""The failsafe's fault table: the paper's runs with the camera or the gyro failing in flight.

    python -m analysis.fault_table [--scenarios arena office] [--cases textureless_2_5s ...]
                                   [--jobs 2] [--out DIR]

Each case injects faults (``faults`` of the scenario config) at the scenario's fault time
(``FAULT_TIME_S``: the arena's approach to the column, the office's pass between two
desks) and flies the whole seeded scenario (haptic operator, odometry, pan on). It
prints JSON: per scenario and case the faults and the metrics the failsafe is judged
by (``uavdiagram/metrics.py``). ``--out`` also writes each run's ``metrics.json``.
"""

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import yaml

from uavdiagram.metrics import metrics_to_json
from uavdiagram.config import load_scenario
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR

#: when the faults start in each scenario [s]
FAULT_TIME_S = {"arena": 37.0, "office": 20.0}

#: case -> faults, as functions of the start time t0 (the ``faults`` list of a config)
CASES = {
    "none": lambda t0: [],
    "textureless_2_5s": lambda t0: [
        {"signal": "camera.color_image", "start_s": t0, "end_s": t0 + 2.5, "value": 128}],
    "frames_missing_1s": lambda t0: [
        {"signal": "camera.color_image", "start_s": t0, "end_s": t0 + 1.0, "missing": True},
        {"signal": "camera.depth_image", "start_s": t0, "end_s": t0 + 1.0, "missing": True}],
    "textureless_5s": lambda t0: [
        {"signal": "camera.color_image", "start_s": t0, "end_s": t0 + 5.0, "value": 128}],
    "gyro_nan_0_1s": lambda t0: [
        {"signal": "imu.omega_m", "start_s": t0, "end_s": t0 + 0.1, "value": float("nan")}],
    "gyro_bias_step": lambda t0: [
        {"signal": "imu.omega_m", "start_s": t0, "end_s": 1e6, "value": 0.05, "offset": True}],
}

#: what the table reports of each run
KEYS = ("collisions", "min_true_obstacle_distance_m", "max_speed_during_estimate_loss_mps",
        "height_error_max_m", "max_velocity_error_mps", "max_velocity_error_outside_faults_mps",
        "failsafe_holds", "failsafe_landings", "final_mode", "velocity_estimate_rmse_mps",
        "odometry_failures", "nan_events")


def case_config(scenario: str, case: str, overrides: tuple = ()):
    """The scenario's config with the case's faults and ``overrides``, no recording."""
    faults = CASES[case](FAULT_TIME_S[scenario])
    return load_scenario(str(SCENARIOS_DIR / f"{scenario}.yaml"),
                         ("output.recording=false",
                          f"faults={yaml.safe_dump(faults, default_flow_style=True).strip()}", *overrides))


def run_case(scenario: str, case: str, out: str | None) -> dict:
    """Flies one case; returns its row of the table."""
    config = case_config(scenario, case)
    metrics = simulate(config).metrics
    if out is not None:
        folder = Path(out) / scenario / case
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metrics.json").write_text(metrics_to_json(metrics) + "\n")
    row = {key: metrics.get(key) for key in KEYS}
    return {"scenario": scenario, "case": case, "faults": CASES[case](FAULT_TIME_S[scenario]), **row}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=list(FAULT_TIME_S), choices=list(FAULT_TIME_S))
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                        help="runs in parallel (default: %(default)s)")
    parser.add_argument("--out", default=None, help="folder for each run's metrics.json")
    args = parser.parse_args(argv)
    runs = [(s, c) for s in args.scenarios for c in args.cases]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        rows = list(pool.map(run_case, *zip(*runs), [args.out] * len(runs)))
    print(metrics_to_json(rows))


if __name__ == "__main__":
    main()
