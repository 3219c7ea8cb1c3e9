"""The README's results table of the paper's experiments, written from runs.

    python -m analysis.results_table [--jobs 2] [--seeds 2 3 4] [--out DIR]

Flies ``scenarios/arena.yaml`` and ``scenarios/office.yaml`` as they are (haptic
operator, odometry, pan-scanning on, their own seeds, recording off: the metrics do not
depend on it), in each sensing profile (``uavdiagram.config.PROFILES``: realistic, and
the labelled ideal_sensing best case), and prints the markdown table of the README's
"Results" section with the machine it ran on. With ``--seeds``, the arena is flown again with each of those
master seeds (``seed``: every random source: IMU, depth and velocity noise) and a
second table gives the range of the key metrics over its own seed and those. ``--out`` keeps each
run's ``metrics.json``.
"""

import argparse
import os
import platform
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from uavdiagram.config import PROFILES, load_scenario
from uavdiagram.metrics import metrics_to_json
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR


def run(scenario: str, seed: int | None = None, out: str | None = None, profile: str = "realistic") -> dict:
    """The metrics of one paper run in ``profile`` (with ``seed`` instead of the
    scenario's, if given)."""
    overrides = (*PROFILES[profile], "output.recording=false") + ((f"seed={seed}",) if seed is not None else ())
    config = load_scenario(SCENARIOS_DIR / f"{scenario}.yaml", overrides)
    metrics = simulate(config).metrics
    metrics["seed"] = config.seed
    if out is not None:
        name = scenario if profile == "realistic" else f"{scenario}_{profile}"
        folder = Path(out) / (name if seed is None else f"{name}_seed{seed}")
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metrics.json").write_text(metrics_to_json(metrics) + "\n")
    return metrics


def _f(value, digits: int = 3, unit: str = "") -> str:
    return "—" if value is None or value != value else f"{value:.{digits}f}{unit}"


#: (metric cell label, cell of one run's metrics, what the paper reports)
ROWS = (
    ("`collisions`", lambda m: str(m["collisions"]),
     'no contact; "the quadrotor is pushed back from the obstacle"'),
    ("`min_true_obstacle_distance_m` (d_safe 0.45)", lambda m: _f(m["min_true_obstacle_distance_m"]),
     "reaches d_safe, then pushed back (Fig. 8)"),
    ("`distance_underestimate_fraction` (strict: estimated ≤ true), `distance_overestimate_max_m`",
     lambda m: f'{_f(m["distance_underestimate_fraction"])}, {_f(m["distance_overestimate_max_m"])} m',
     '"the estimated distance always underestimates the real distance"'),
    ("`distance_underestimate_fraction_map_only` (the map's particles without the floor below)",
     lambda m: _f(m["distance_underestimate_fraction_map_only"]), ""),
    ("`min_estimated_obstacle_distance_m`", lambda m: _f(m["min_estimated_obstacle_distance_m"]), ""),
    ("`velocity_estimate_rmse_mps` (settled FLYING; `..._airborne_mps`: take-off and landing too)",
     lambda m: f'{_f(m["velocity_estimate_rmse_mps"], 4)} ({_f(m["velocity_estimate_rmse_airborne_mps"], 4)})',
     '"the velocity estimate is very similar to the ground truth" (Fig. 6)'),
    ("`velocity_tracking_rmse_mps` (v_r vs true; includes the push-backs; airborne in brackets)",
     lambda m: f'{_f(m["velocity_tracking_rmse_mps"])} ({_f(m["velocity_tracking_rmse_airborne_mps"])})',
     '"reproduces quite faithfully the commanded velocity and yaw rate"'),
    ("`attitude_estimate_rmse_deg`", lambda m: _f(m["attitude_estimate_rmse_deg"], 2), ""),
    ("`odometry_failures`, `nan_events`", lambda m: f'{m["odometry_failures"]}, {m["nan_events"]}', ""),
    ("`pan_convergence_s` (from entering FLYING to ω̂ within 2 % of ω for good), `pan_frequency_error_rel`",
     lambda m: f'{_f(m["pan_convergence_s"], 1, " s")}, {_f(100 * m["pan_frequency_error_rel"], 2, " %")}',
     "(the compensator's frequency estimator, Sec. VI-B)"),
    ("`operator_view_residual_yaw_deg`, `..._p95_deg` (every flying sample from one period after the "
     "first lock, turns included), `..._coverage`",
     lambda m: f'{_f(m["operator_view_residual_yaw_deg"], 2, "°")}, '
               f'{_f(m["operator_view_residual_p95_deg"], 2, "°")}, {_f(m["operator_view_residual_coverage"], 2)}',
     '"an oscillation-free frame that is subject to the operator commands only"'),
    ("`map_azimuth_coverage_deg`", lambda m: _f(m["map_azimuth_coverage_deg"], 0),
     'the map and the pan "extend the FOV of the camera" (≈ 45° horizontal)'),
    ("`haptic_force_max_N` at `haptic_force_max_time_s`",
     lambda m: f'{_f(m["haptic_force_max_N"], 1, " N")} at {_f(m["haptic_force_max_time_s"], 1, " s")}',
     '"the operator feels high opposing forces" during the pushes'),
    ("`final_mode`", lambda m: m["final_mode"], "lands"),
    ("`unknown_motion_limited_s` (\"no data, no go\" acting)", lambda m: _f(m["unknown_motion_limited_s"], 1), ""),
    ("`wall_time_s` (`realtime_factor`)",
     lambda m: f'{_f(m["wall_time_s"], 0, " s")} ({_f(m["realtime_factor"], 2)})', "(real time, on the real vehicle)"),
)

#: metrics whose range over seeds is reported: (key, digits)
SEED_METRICS = (("collisions", 0), ("min_true_obstacle_distance_m", 3), ("velocity_estimate_rmse_mps", 4),
                ("distance_underestimate_fraction", 3), ("operator_view_residual_yaw_deg", 2),
                ("pan_convergence_s", 1), ("haptic_force_max_N", 2))


def machine() -> str:
    return (f"{os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}, "
            f"{platform.system()}")


def results_table(columns: dict[str, dict], jobs: int = 1) -> str:
    """The table with one column per run: ``columns`` maps a heading (e.g. "arena",
    "office, ideal_sensing") to that run's metrics."""
    seeds = ", ".join(f"{name} seed {m['seed']}" for name, m in columns.items())
    lines = [f"Runs: {seeds}; {machine()}; {jobs} run(s) at a time.", "",
             f"| metric | {' | '.join(columns)} | the paper |", "|---" * (len(columns) + 2) + "|"]
    lines += [f"| {label} | {' | '.join(cell(m) for m in columns.values())} | {paper} |"
              for label, cell, paper in ROWS]
    return "\n".join(lines)


def seed_table(runs: list[dict]) -> str:
    seeds = ", ".join(str(m["seed"]) for m in runs)
    lines = [f"Arena over seeds {seeds}:", "", "| metric | min | max |", "|---|---|---|"]
    for key, digits in SEED_METRICS:
        values = [m[key] for m in runs if m[key] is not None and m[key] == m[key]]
        lines.append(f"| `{key}` | {_f(min(values), digits)} | {_f(max(values), digits)} |" if values
                     else f"| `{key}` | — | — |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel (default: %(default)s)")
    parser.add_argument("--seeds", type=int, nargs="*", default=[],
                        help="master seeds of extra arena runs for the seed table")
    parser.add_argument("--out", default=None, help="folder for each run's metrics.json")
    parser.add_argument("--profiles", nargs="+", choices=sorted(PROFILES), default=["realistic", "ideal_sensing"],
                        help="sensing profiles, a column each (the seed table flies the first)")
    args = parser.parse_args(argv)
    arena_seed = load_scenario(SCENARIOS_DIR / "arena.yaml").seed
    extra = sorted(set(args.seeds) - {arena_seed})  # the arena's own seed is flown already
    runs = [(scenario, None, args.out, profile) for profile in args.profiles for scenario in ("arena", "office")]
    runs += [("arena", s, args.out, args.profiles[0]) for s in extra]
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        metrics = list(pool.map(run, *zip(*runs)))
    columns = {(scenario if profile == "realistic" else f"{scenario}, {profile}"): m
               for (scenario, seed, _, profile), m in zip(runs, metrics) if seed is None}
    print(results_table(columns, args.jobs))
    if extra:
        print()
        print(f"Profile {args.profiles[0]}. ", end="")
        print(seed_table([metrics[0]] + metrics[2 * len(args.profiles):]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
