"""Command line: uavdiagram run, analyze yaw, config, diagram."""

import argparse
import json
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from uavdiagram.config import PROFILES, dump_scenario, load_scenario
from uavdiagram.metrics import metrics_to_json


def _version() -> str:
    try:
        return version("uavdiagram")
    except PackageNotFoundError:  # run from a source tree that was not installed
        return "unknown (not installed)"


class _HelpWithDefaults(argparse.HelpFormatter):
    """Appends an option's default to its help where it has a meaningful one."""

    def _get_help_string(self, action):
        default = action.default
        if default is None or default is False or default == [] or default is argparse.SUPPRESS \
                or "%(default)" in (action.help or ""):
            return action.help
        return f"{action.help} (default: %(default)s)"


def _parser() -> argparse.ArgumentParser:
    formatter = _HelpWithDefaults
    parser = argparse.ArgumentParser(
        prog="uavdiagram", formatter_class=formatter,
        description="Simulate, analyse and inspect the semi-autonomous quadrotor's Drake diagram "
                    "(Stegagno et al., ICRA 2014).",
        epilog="Scenario files hold only what differs from the defaults ('uavdiagram config FILE' "
               "prints every field); model paths are relative to the scenario file's folder, "
               "then to the package's scenarios/.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def scenario_args(p):
        p.add_argument("scenario", help="scenario YAML file")
        p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="override a field, e.g. --set tracker.k_p=[3,3,3] (repeatable)")
        p.add_argument("--profile", choices=sorted(PROFILES), default="realistic",
                       help="sensing profile: the scenario as written (realistic) or the labelled "
                            "best case (ideal_sensing: realism=null); --set applies after it")

    run = sub.add_parser("run", formatter_class=formatter,
                         help="simulate a scenario and write its outputs")
    scenario_args(run)
    run.add_argument("--out", required=True, type=Path, help="output directory")
    run.add_argument("--duration", type=float, help="simulated time [s] (overrides duration_s)")
    run.add_argument("--quiet", action="store_true", help="no progress on stderr")

    analyze = sub.add_parser("analyze", formatter_class=formatter,
                             help="frequency-response analyses")
    analyze.add_argument("loop", choices=["yaw"], help="which loop")
    scenario_args(analyze)
    analyze.add_argument("--out", required=True, type=Path, help="output directory")
    analyze.add_argument("--omega", type=float,
                         help="pan-scanning ω [rad/s] (default: the scenario's reference.generator.omega)")
    analyze.add_argument("--amplitude", type=float,
                         help="pan-scanning A [rad/s] (default: the scenario's reference.generator.A)")

    show = sub.add_parser("config", formatter_class=formatter,
                          help="print the fully resolved scenario (defaults included) as YAML")
    scenario_args(show)

    diagram = sub.add_parser("diagram", formatter_class=formatter,
                             help="draw the diagram (SVG, PNG or PDF; .dot: the Graphviz text)")
    scenario_args(diagram)
    diagram.add_argument("--out", required=True, type=Path,
                         help="output file; its suffix picks the format (.svg, .png, .pdf, .dot)")
    diagram.add_argument("--depth", type=int, default=1, help="nesting depth shown")
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    overrides = [*PROFILES[args.profile], *args.overrides]
    if getattr(args, "duration", None) is not None:
        overrides.append(f"duration_s={args.duration}")
    try:
        config = load_scenario(args.scenario, tuple(overrides))
    except (ValueError, OSError) as err:
        print(f"uavdiagram: {err}", file=sys.stderr)
        return 2
    if args.command == "config":
        from uavdiagram.resolve import resolve

        print(dump_scenario(resolve(config)), end="")
        return 0
    if args.command == "analyze":
        from analysis.yaw_loop import run_yaw_analysis

        generator = config.reference.generator
        omega = generator.omega if args.omega is None else args.omega
        amplitude = generator.A if args.amplitude is None else args.amplitude
        result = run_yaw_analysis(config, args.out, omega, amplitude)
        print(json.dumps(result, indent=2))
        return 0
    if args.command == "run":
        from uavdiagram.run_outputs import run_scenario

        result = run_scenario(config, args.out, progress=not args.quiet)
        print(metrics_to_json(result.metrics))
        return 0
    return _write_diagram(config, args.out, args.depth)


#: drawn formats of ``uavdiagram diagram`` (by the output's suffix), besides ``.dot``
DRAWN_FORMATS = ("svg", "png", "pdf")


def _write_diagram(config, out: Path, depth: int) -> int:
    """The diagram's Graphviz text (``.dot``) or its drawing, laid out by the Graphviz
    that the pygraphviz wheel ships (no system install needed)."""
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in DRAWN_FORMATS + ("dot",):
        print(f"uavdiagram: diagram --out {out}: the suffix must be one of "
              f"{', '.join('.' + f for f in DRAWN_FORMATS + ('dot',))}", file=sys.stderr)
        return 2
    from uavdiagram.diagram import build_simulation_diagram

    dot = build_simulation_diagram(config).diagram.GetGraphvizString(max_depth=depth)
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "dot":
        out.write_text(dot)
    else:
        import pygraphviz

        pygraphviz.AGraph(string=dot).draw(str(out), format=fmt, prog="dot")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
