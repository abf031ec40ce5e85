"""The `ram-drake` command.

Each area of the package contributes its subcommands through a light `commands` module with a
`register(subparsers)` function; heavy imports (Drake, torch) happen inside the handlers, so
`ram-drake --help` stays fast. Library code reports through `logging` (ram_drake.* loggers); the
command shows their warnings on stderr as "ram-drake: warning: ..." lines.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from ram_drake import __version__

COMMAND_MODULES = (
    "ram_drake.station.commands",
    "ram_drake.station.hardware_commands",
    "ram_drake.evaluation.commands",
    "ram_drake.evaluation.diagnose_commands",
    "ram_drake.memory.commands",
    "ram_drake.perception.commands",
    "ram_drake.tasks.commands",
)


class CommandError(Exception):
    """A user-facing failure: printed as one line, exit status 2."""


class StderrHandler(logging.StreamHandler):
    """Writes each record to sys.stderr as it is at that moment (a redirected or captured stream)."""

    def __init__(self) -> None:
        super().__init__()
        self.setLevel(logging.WARNING)
        self.setFormatter(CommandFormatter())

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler assigns it; the stream is always sys.stderr
        pass


class CommandFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"ram-drake: {record.levelname.lower()}: {record.getMessage()}"


def show_library_warnings() -> None:
    """Route the ram_drake.* loggers' warnings to stderr (once per process)."""
    logger = logging.getLogger("ram_drake")
    if not any(isinstance(handler, StderrHandler) for handler in logger.handlers):
        logger.addHandler(StderrHandler())


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ram-drake",
        description="Retrieval-based affordance transfer (RAM) on a Drake-simulated Franka Panda.",
    )
    parser.add_argument("--version", action="version", version=f"ram-drake {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name != name:
                raise
            continue
        module.register(subparsers)
    return parser


# torch's CPU allocator backs its buffers of 2 MB or more with transparent huge pages when this is set
# (read at its first such allocation). An encoder pass allocates its activations afresh, and on a
# virtual machine each 4 KiB page fault is expensive: on the project's 2-core machine the 640x480
# encoder pass took ~55 ms with huge pages and ~95 ms without. A value the user set is kept ("0": off).
TORCH_HUGE_PAGES = ("THP_MEM_ALLOC_ENABLE", "1")


# Where the command modules' subparsers put the name of the subcommand chosen.
SUBCOMMAND_DESTS = (
    "memory_command",
    "tasks_command",
    "hardware_command",
    "diagnose_area",
    "perf_area",
    "export_format",
)


def command_name(args: argparse.Namespace) -> str:
    """The command as typed, e.g. "ram-drake memory add-custom" (for its error lines)."""
    chosen = [getattr(args, dest) for dest in SUBCOMMAND_DESTS if getattr(args, dest, None)]
    return " ".join(["ram-drake", args.command, *chosen])


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault(*TORCH_HUGE_PAGES)  # before any torch allocation; worker processes inherit it
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return 1
    show_library_warnings()
    try:
        result = args.handler(args)
        sys.stdout.flush()  # here, so that a closed pipe is met below and not at interpreter exit
    except BrokenPipeError:
        # The reader went away (`ram-drake memory inspect DIR | head`): stop quietly, as cat does.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except (CommandError, FileNotFoundError, ValueError, RuntimeError) as error:
        # Library errors are typed and say what is wrong; show them without a traceback.
        print(f"{command_name(args)}: error: {error}", file=sys.stderr)
        return 2
    return 0 if result is None else int(result)


if __name__ == "__main__":
    sys.exit(main())
