"""Entry point of ``prism-ecu``: builds the subcommand parsers and maps errors to exit codes."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from prism_ecu import __version__
from prism_ecu.cli import (
    analyze,
    demo,
    experiment,
    export,
    process,
    replay,
    run,
    sim,
    simdev,
    tool,
)
from prism_ecu.config.model import ConfigError
from prism_ecu.io.csv_files import CsvFormatError

SUBCOMMANDS = (sim, process, analyze, experiment, demo, run, tool, simdev, replay, export)

EXIT_USAGE = 2  # argparse's own code for bad flags; reused for bad input files/config


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per subcommand module."""
    parser = argparse.ArgumentParser(
        prog="prism-ecu",
        description="Smart Prism: RTS + IMU tilt compensation, offline tools and the ECU.")
    parser.add_argument("--version", action="version", version=f"prism-ecu {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand; input errors print one line, exit 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ConfigError, CsvFormatError, FileNotFoundError, ValueError) as exc:
        print(f"prism-ecu {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
