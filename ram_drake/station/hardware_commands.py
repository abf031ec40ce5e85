"""`ram-drake hardware`: rehearse on the stand-in robot, clear a reflex, serve the stand-in.

ram-drake hardware rehearse [--scenario-name Rehearsal]   # the libfranka drivers on franka-sim
ram-drake hardware recover --robot-ip 172.16.0.2           # clear the robot's errors (explicit)
ram-drake hardware standin                                  # serve the stand-in until Ctrl-C
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

DEFAULT_HARDWARE_SCENARIO = Path(__file__).resolve().parents[2] / "diagrams" / "hardware_libfranka.yaml"


def register(subparsers: argparse._SubParsersAction) -> None:
    hardware = subparsers.add_parser("hardware", help="the real robot: rehearse on a stand-in, recover")
    commands = hardware.add_subparsers(dest="hardware_command", metavar="SUBCOMMAND", required=True)

    rehearse = commands.add_parser(
        "rehearse",
        help="start the stand-in robot (franka-sim on 127.0.0.1) and run a joint move there and back "
        "through the libfranka drivers, the station's ports and the impedance controller",
    )
    rehearse.add_argument("--scenario", type=Path, default=DEFAULT_HARDWARE_SCENARIO)
    rehearse.add_argument("--scenario-name", default="Rehearsal")
    rehearse.add_argument("--scenario-text", default="{}")
    rehearse.add_argument(
        "--goal",
        default="0.3,-0.4,0.2,-2.0,0.1,1.8,0.5",
        help="joint goal (rad, 7 comma-separated values)",
    )
    rehearse.add_argument("--json", action="store_true", help="print the result as one JSON object")
    rehearse.set_defaults(handler=run_rehearse)

    recover = commands.add_parser("recover", help="clear the robot's errors after a reflex (libfranka)")
    recover.add_argument("--robot-ip", required=True, help="the robot's FCI address")
    recover.set_defaults(handler=run_recover)

    standin = commands.add_parser("standin", help="serve the stand-in robot on 127.0.0.1 until Ctrl-C")
    standin.set_defaults(handler=run_standin)


def run_rehearse(args: argparse.Namespace) -> int:
    from ram_drake.station.scenario import load_scenario
    from ram_drake.station.standin import StandinRobot
    from ram_drake.systems.rehearsal import rehearse

    goal = [float(v) for v in args.goal.split(",")]
    scenario = load_scenario(args.scenario, args.scenario_name, args.scenario_text)
    with StandinRobot():
        result = rehearse(scenario, goal)
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"joint move and back on the stand-in: {'OK' if result['ok'] else 'FAILED'}; "
            "largest error at the goal "
            f"{result['error_at_goal_rad']:.4f} rad, back home {result['error_at_home_rad']:.4f} rad; "
            f"real-time factor {result['realtime_factor']:.2f}"
        )
    return 0 if result["ok"] else 1


def run_recover(args: argparse.Namespace) -> None:
    from ram_drake.station.libfranka_arm_loop import recover_robot

    errors = recover_robot(args.robot_ip)
    print(f"recovered the robot at {args.robot_ip}" + (f" (it had: {', '.join(errors)})" if errors else ""))


def run_standin(args: argparse.Namespace) -> None:
    from ram_drake.station.standin import HOST, StandinRobot

    with StandinRobot() as robot:
        print(f"stand-in robot serving on {HOST} (libfranka ports 1337, 1338); Ctrl-C stops it", flush=True)
        try:
            while robot.running:
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
