"""The velocity estimators side by side: the 1-euro filter with eqs. 10-13 (Sec. IV)
against the whole-state error-state filter (``systems/error_state_filter.py``).

    python -m analysis.estimator_table [--scenarios arena office]
                                       [--cases none frames_missing_1s textureless_2_5s]
                                       [--jobs 2] [--markdown]

Each run flies the whole seeded scenario (haptic operator, odometry, pan on, realistic
sensing) with one estimator in the loop and one case of ``analysis/fault_table.py``:
``none``, a burst of failed frames (``frames_missing_1s``: neither image arrives for
1 s) or a textureless stretch (``textureless_2_5s``: the colour image uniform for
2.5 s), at the scenario's fault time. Prints JSON rows (scenario, case, estimator and
the metrics of ``KEYS``); ``--markdown`` the README's table instead.
"""

import argparse
import os
from concurrent.futures import ProcessPoolExecutor

from analysis.fault_table import CASES, FAULT_TIME_S, case_config
from uavdiagram.metrics import metrics_to_json
from uavdiagram.run import simulate

#: estimator -> the overrides that choose it
ESTIMATORS = {
    "one_euro": ("velocity_source.error_state_filter=null",),
    "error_state": ("velocity_source.error_state_filter={}",),
}

#: what the table compares (metric, column label, digits)
KEYS = (("velocity_estimate_rmse_mps", "v_hat RMSE, settled flying [m/s]", 4),
        ("velocity_estimate_rmse_airborne_mps", "v_hat RMSE, airborne [m/s]", 4),
        ("max_velocity_error_in_faults_mps", "max v_hat error in the fault + 0.5 s [m/s]", 3),
        ("max_velocity_error_outside_faults_mps", "max v_hat error elsewhere, airborne [m/s]", 3),
        ("max_speed_during_estimate_loss_mps", "max speed while untrusted [m/s]", 3),
        ("collisions", "collisions", 0),
        ("min_true_obstacle_distance_m", "min true distance [m]", 3),
        ("failsafe_holds", "failsafe holds", 0),
        ("final_mode", "final mode", None))


def run_case(scenario: str, case: str, estimator: str) -> dict:
    """Flies one scenario, case and estimator; returns its row."""
    metrics = simulate(case_config(scenario, case, ESTIMATORS[estimator])).metrics
    return {"scenario": scenario, "case": case, "estimator": estimator,
            **{key: metrics.get(key) for key, _, _ in KEYS}}


def _cell(value, digits) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return "—"
    return str(value) if digits is None else f"{value:.{digits}f}"


def markdown(rows: list[dict]) -> str:
    """One line per scenario and case, the estimators' values side by side (1-euro | ESKF)."""
    by_run = {(r["scenario"], r["case"], r["estimator"]): r for r in rows}
    runs = sorted({(r["scenario"], r["case"]) for r in rows}, key=lambda sc: (sc[0], list(CASES).index(sc[1])))
    head = "| run | " + " | ".join(label for _, label, _ in KEYS) + " |"
    lines = [head, "|" + "---|" * (len(KEYS) + 1)]
    for scenario, case in runs:
        cells = []
        for key, _, digits in KEYS:
            values = [_cell(by_run[(scenario, case, e)][key], digits) if (scenario, case, e) in by_run else "—"
                      for e in ESTIMATORS]
            cells.append(" \\| ".join(values))
        lines.append(f"| {scenario}, {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=list(FAULT_TIME_S), choices=list(FAULT_TIME_S))
    parser.add_argument("--cases", nargs="+", default=["none", "frames_missing_1s", "textureless_2_5s"],
                        choices=list(CASES))
    parser.add_argument("--estimators", nargs="+", default=list(ESTIMATORS), choices=list(ESTIMATORS))
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                        help="runs in parallel (default: %(default)s)")
    parser.add_argument("--markdown", action="store_true", help="print the README's table instead of JSON")
    args = parser.parse_args(argv)
    runs = [(s, c, e) for s in args.scenarios for c in args.cases for e in args.estimators]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        rows = list(pool.map(run_case, *zip(*runs)))
    print(markdown(rows) if args.markdown else metrics_to_json(rows))


if __name__ == "__main__":
    main()
