"""Benchmark: how fast the closed loop of a scenario simulates, stage by stage.

    python -m analysis.bench_sim --json [--duration 20] [--scenario scenarios/arena.yaml]
                                 [--set KEY=VALUE ...]
    python -m analysis.bench_sim --profile [--duration 12] [--top 30] [--set KEY=VALUE ...]

``--json`` flies the first ``--duration`` seconds of the scenario (no landing) once per
stage, each stage enabling one more part of the loop on top of the previous one:

1. ``core``: plant, IMU, attitude filter, tracker, supervisor and the operator (the
   haptic chain for a haptic scenario); no camera, the labelled ideal velocity source;
2. ``render``: + the RgbdSensor at the scenario's camera (30 Hz, 240 x 320 by default)
   and the depth-noise model;
3. ``obstacles``: + obstacle sectors, the particle map (eq. 14), the floor below and
   the avoidance (eq. 7);
4. ``visual_feedback``: + the pan compensator, the operator view and its video;
5. ``odometry``: + the RGB-D odometry flying the vehicle (Sec. IV) with the 1-euro
   filter and eqs. 10-13;
6. ``velocity_source``: the scenario's own velocity source instead: in the shipped
   scenarios the odometry with the whole-state filter (``error_state_filter``): the
   full loop.

It prints JSON: per stage the wall seconds per simulated second and what the stage
added to the previous one, and the keys of the earlier versions of this benchmark:
``no_camera`` (stage 1), ``rgbd`` (stage 4: camera, obstacles and visual feedback on
the ideal velocity source), ``full_loop`` (stage 6) and ``full_loop_rtf``. Build time
is excluded: the wall time is that of the simulation loop, as in ``metrics.json``.

``--set`` applies config overrides to every stage (as ``uavdiagram run --set``), e.g.
``library_threads=null`` for the libraries' own thread pools.

``--profile`` runs the full loop under cProfile and prints the functions with the most
own time and the most cumulative time, so that one sees where the time goes.
"""

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import tempfile
from pathlib import Path

from uavdiagram.config import NO_CAMERA, load_scenario
from uavdiagram.run import simulate
from uavdiagram.world import SCENARIOS_DIR

#: (stage, what it adds, overrides that switch the loop up to that stage on).
STAGES = (
    ("core", "plant, IMU, attitude filter, tracker, supervisor, operator; no camera",
     NO_CAMERA),
    ("render", "RgbdSensor render + depth noise",
     ("camera.enabled=true", "obstacles.enabled=false", "visual_feedback.enabled=false",
      "velocity_source=!IdealVelocityParams {}")),
    ("obstacles", "obstacle sectors, map, floor below, avoidance",
     ("camera.enabled=true", "obstacles.enabled=true", "visual_feedback.enabled=false",
      "velocity_source=!IdealVelocityParams {}")),
    ("visual_feedback", "pan compensator, operator view, video",
     ("camera.enabled=true", "obstacles.enabled=true", "visual_feedback.enabled=true",
      "velocity_source=!IdealVelocityParams {}")),
    ("odometry", "the dense RGB-D odometry flying the vehicle with the 1-euro filter and "
                 "eqs. 10-13",
     ("camera.enabled=true", "obstacles.enabled=true", "visual_feedback.enabled=true",
      "velocity_source=!RgbdOdometryParams {error_state_filter: null}")),
    ("velocity_source", "the scenario's own velocity source: in the shipped scenarios the "
                        "odometry with the whole-state filter (full loop)",
     ("camera.enabled=true", "obstacles.enabled=true", "visual_feedback.enabled=true")),
)


def stage_config(scenario: str, duration: float, overrides: tuple, extra: tuple = ()):
    """The scenario flown for ``duration`` s without landing or recording, with the
    stage's ``overrides`` and the user's ``extra`` ones."""
    return load_scenario(scenario, (f"duration_s={duration}", "output.recording=false",
                                    "supervisor.landing_time_s=null", *overrides, *extra))


def run_stage(scenario: str, duration: float, overrides: tuple, extra: tuple = ()) -> dict:
    """Simulates one stage (with the operator video written to a scratch folder)."""
    config = stage_config(scenario, duration, overrides, extra)
    with tempfile.TemporaryDirectory() as video_dir:
        metrics = simulate(config, video_dir=Path(video_dir)).metrics
    result = {"sim_s": metrics["sim_time_s"], "wall_s": round(metrics["wall_time_s"], 3),
              "realtime_factor": round(metrics["realtime_factor"], 2),
              "wall_per_sim_s": round(metrics["wall_time_s"] / metrics["sim_time_s"], 3)}
    if config.camera.enabled:
        rgbd = config.camera.rgbd
        result.update(resolution=f"{rgbd.width}x{rgbd.height}", fps=rgbd.fps)
    return result


def bench(scenario: str, duration: float, extra: tuple = ()) -> dict:
    """Every stage in turn, with the added cost of each."""
    stages, previous = [], 0.0
    for name, adds, overrides in STAGES:
        result = run_stage(scenario, duration, overrides, extra)
        result.update(stage=name, adds=adds,
                      added_wall_per_sim_s=round(result["wall_per_sim_s"] - previous, 3))
        previous = result["wall_per_sim_s"]
        stages.append(result)
    by_name = {s["stage"]: s for s in stages}
    return {"stages": stages, "no_camera": by_name["core"], "rgbd": by_name["visual_feedback"],
            "full_loop": by_name["velocity_source"],
            "full_loop_rtf": by_name["velocity_source"]["realtime_factor"]}


def profile(scenario: str, duration: float, top: int, extra: tuple = ()) -> str:
    """cProfile of the full loop: the ``top`` functions by own and by cumulative time."""
    config = stage_config(scenario, duration, STAGES[-1][2], extra)
    profiler = cProfile.Profile()
    with tempfile.TemporaryDirectory() as video_dir:
        profiler.enable()
        metrics = simulate(config, video_dir=Path(video_dir)).metrics
        profiler.disable()
    out = io.StringIO()
    print(f"full loop, {metrics['sim_time_s']} s of {os.path.basename(scenario)}: "
          f"{metrics['wall_time_s']:.1f} s wall under the profiler "
          f"({metrics['realtime_factor']:.2f}x real time; the profiler slows Python code)", file=out)
    stats = pstats.Stats(profiler, stream=out)
    for key in ("tottime", "cumulative"):
        print(f"\n== top {top} by {key} ==", file=out)
        stats.sort_stats(key).print_stats(top)
    return out.getvalue()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--json", action="store_true", help="stage table as JSON (the default)")
    mode.add_argument("--profile", action="store_true", help="cProfile of the full loop instead")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated flight [s] (default 20, 12 with --profile)")
    parser.add_argument("--scenario", default=str(SCENARIOS_DIR / "arena.yaml"))
    parser.add_argument("--top", type=int, default=30, help="functions listed by --profile")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="config override for every stage (repeatable)")
    args = parser.parse_args(argv)
    extra = tuple(args.set)
    if args.profile:
        print(profile(args.scenario, args.duration or 12.0, args.top, extra))
        return 0
    report = {"benchmark": "bench_sim", "scenario": os.path.basename(args.scenario),
              "duration_s": args.duration or 20.0,
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
              "overrides": list(extra)}
    report.update(bench(args.scenario, args.duration or 20.0, extra))
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
