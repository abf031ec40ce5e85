"""`ram-drake simulate` and `ram-drake diagram`: run or draw a scenario's station."""

import argparse
from pathlib import Path

DEFAULT_SCENARIO_FILE = Path(__file__).resolve().parents[2] / "diagrams" / "default.yaml"


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--scenario", type=Path, default=DEFAULT_SCENARIO_FILE,
        help="scenario YAML file (default: diagrams/default.yaml)",
    )
    parser.add_argument("--scenario-name", default="Default", help="named scenario in the file")
    parser.add_argument(
        "--scenario-text", default="{}", help='inline YAML overrides, e.g. "{simulation_duration: 0.5}"'
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    simulate = subparsers.add_parser(
        "simulate", help="simulate a scenario and write its result and a Meshcat recording"
    )
    add_scenario_arguments(simulate)
    simulate.add_argument("--out", type=Path, default=Path("out/simulate"), help="output directory")
    simulate.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    simulate.add_argument(
        "--no-meshcat", action="store_true", help="skip Meshcat (no server, no recording)"
    )
    simulate.add_argument("--json", action="store_true", help="print the result as one JSON object")
    simulate.set_defaults(handler=run_simulate)

    diagram = subparsers.add_parser("diagram", help="draw a scenario's station diagram (SVG or DOT)")
    add_scenario_arguments(diagram)
    diagram.add_argument("--out", type=Path, required=True, help="output file: NAME.svg or NAME.dot")
    diagram.add_argument("--depth", type=int, default=1, help="levels of subdiagrams to expand")
    diagram.set_defaults(handler=run_diagram)


def run_simulate(args: argparse.Namespace) -> None:
    import json

    from ram_drake.station.scenario import load_scenario
    from ram_drake.station.simulate import simulate_station

    scenario = load_scenario(args.scenario, args.scenario_name, args.scenario_text)
    result = simulate_station(
        scenario, out_dir=args.out, duration=args.duration, record_meshcat=not args.no_meshcat
    )
    if args.json:
        print(json.dumps(result))
        return
    print(f"simulated {result['duration_s']:.2f} s in {result['wall_s']:.2f} s wall time")
    print(f"TCP drift: {1000 * result['tcp_drift_m']:.3f} mm")
    for name, path in result["outputs"].items():
        print(f"{name}: {path}")


def run_diagram(args: argparse.Namespace) -> None:
    from ram_drake.station.scenario import load_scenario
    from ram_drake.station.station import MakeStation
    from ram_drake.systems.graphviz import write_diagram_graph

    scenario = load_scenario(args.scenario, args.scenario_name, args.scenario_text)
    write_diagram_graph(MakeStation(scenario), args.out, depth=args.depth)
    print(f"wrote {args.out}")
