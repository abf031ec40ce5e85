"""`ram-drake diagram`: draw a scenario's station; the scenario arguments other commands share."""

import argparse
from pathlib import Path

from ram_drake import arguments

DEFAULT_SCENARIO_FILE = Path(__file__).resolve().parents[2] / "diagrams" / "default.yaml"


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario",
        type=Path,
        default=DEFAULT_SCENARIO_FILE,
        help="scenario YAML file (default: diagrams/default.yaml)",
    )
    parser.add_argument("--scenario-name", default="Default", help="named scenario in the file")
    parser.add_argument(
        "--scenario-text", default="{}", help='inline YAML overrides, e.g. "{simulation_duration: 0.5}"'
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    diagram = subparsers.add_parser("diagram", help="draw a scenario's station diagram (SVG or DOT)")
    add_scenario_arguments(diagram)
    diagram.add_argument("--out", type=diagram_file, required=True, help="output file: NAME.svg or NAME.dot")
    diagram.add_argument(
        "--depth", type=arguments.bounded_int(0), default=1, help="levels of subdiagrams to expand"
    )
    diagram.set_defaults(handler=run_diagram)


def diagram_file(text: str) -> Path:
    path = arguments.output_file(text)
    if path.suffix not in (".svg", ".dot"):
        raise argparse.ArgumentTypeError(f"{text} must end in .svg or .dot")
    return path


def run_diagram(args: argparse.Namespace) -> None:
    from ram_drake.station.scenario import load_scenario
    from ram_drake.station.station import MakeStation
    from ram_drake.systems.graphviz import write_diagram_graph

    scenario = load_scenario(args.scenario, args.scenario_name, args.scenario_text)
    write_diagram_graph(MakeStation(scenario), args.out, depth=args.depth)
    print(f"wrote {args.out}")
