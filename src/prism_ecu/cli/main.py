"""Entry point of ``prism-ecu``: builds the subcommand parsers and maps errors to exit codes.

Start-up is lazy: only the module of the subcommand being run is imported (numpy, pyproj,
python-can and cantools cost ≈ 0.5 s on a laptop and tens of seconds in an emulated guest), so
``prism-ecu scan`` does not pay for ``demo``. ``prism-ecu --help`` lists every subcommand from
the table below without importing any of them.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys
from collections.abc import Sequence
from types import ModuleType

from prism_ecu import __version__

COMMANDS: dict[str, tuple[str, str]] = {
    # subcommand: (module under prism_ecu.cli that registers it, one-line help)
    "sim": ("sim", "simulate a scenario and write imu.csv, rts.csv, truth.csv, config.toml"),
    "process": ("process", "compute the POI for every RTS epoch of recorded data"),
    "analyze": ("analyze", "accuracy table (mm) and PNG figure of a poi.csv"),
    "experiment": ("experiment", "offline accuracy experiment on simulated data"),
    "demo": ("demo", "simulated Smart Prism → ECU → bus, with a live view"),
    "run": ("run", "run the ECU: claim an address and broadcast the POI"),
    "scan": ("tool", "list every device on the bus"),
    "monitor": ("tool", "live view of every position source"),
    "status": ("tool", "status and fault counters"),
    "identify": ("tool", "make the ECU identify itself"),
    "config": ("tool", "read or change the ECU configuration"),
    "yaw": ("tool", "yaw reset"),
    "helmert": ("tool", "RTS → navigation-frame transform"),
    "simdev": ("simdev",
               "serve a simulated CS20 (GSI-16) and Smart Prism board on 127.0.0.1 TCP ports"),
    "replay": ("replay", "play a recorded session log into the ECU on a CAN bus"),
    "export": ("export", "decode a session log into imu.csv, rts.csv (and poi.csv)"),
    "mount-calibration": ("mount", "two-way IMU mount calibration from a recorded imu.csv: "
                                   "TOML lines"),
}

EXIT_USAGE = 2  # argparse's own code for bad flags; reused for bad input files/config


class CliParser(argparse.ArgumentParser):
    """argparse that reads any negative number as a value, not an option.

    Python 3.11/3.12's argparse takes only ``-5`` and ``-0.5`` for numbers, so a value that
    ``config get`` prints as ``-5.0957e-05`` was refused as an unknown option. This is the rule
    of Python ≥ 3.13's argparse (a ``-`` followed by a digit or ``.digit`` is a number while no
    option of the parser looks like one); subparsers inherit the class.
    """

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]  # argparse's own signature, passed through
        self._negative_number_matcher = re.compile(r"^-\.?\d")


def command_module(name: str) -> ModuleType:
    """The CLI module that registers subcommand ``name`` (imported now)."""
    return importlib.import_module(f"prism_ecu.cli.{COMMANDS[name][0]}")


def _chosen(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is not an option), if known."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(command: str | None = None, *, full: bool = False) -> argparse.ArgumentParser:
    """The top-level parser. The subcommand ``command`` (every one with ``full``) gets its real
    parser; the others are listed with their help line only, so they cost no import."""
    parser = CliParser(
        prog="prism-ecu",
        description="Smart Prism: RTS + IMU tilt compensation, offline tools and the ECU.")
    parser.add_argument("--version", action="version", version=f"prism-ecu {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error (default: one line)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = set(COMMANDS) if full else ({command} if command else set())
    modules = {COMMANDS[name][0] for name in wanted}
    for module_name in sorted(modules):
        importlib.import_module(f"prism_ecu.cli.{module_name}").add_parser(sub)
    for name, (module_name, helptext) in COMMANDS.items():
        if module_name not in modules:
            sub.add_parser(name, help=helptext, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen subcommand. A user error prints one line and exits
    with its code (``prism_ecu.cli.errors``); ``--debug`` shows the traceback instead."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(_chosen(argv)).parse_args(argv)
    from prism_ecu.cli.errors import UserError
    from prism_ecu.config.model import ConfigError
    from prism_ecu.io.csv_files import CsvFormatError

    try:
        return int(args.func(args))
    except BrokenPipeError:  # `prism-ecu config get | head`: the reader left, nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"prism-ecu {args.command}: interrupted", file=sys.stderr)
        return 130
    except UserError as exc:
        if args.debug:
            raise
        print(f"prism-ecu {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (ConfigError, CsvFormatError, OSError, ValueError) as exc:
        if args.debug:
            raise
        print(f"prism-ecu {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE


def _one_line(exc: BaseException) -> str:
    """An exception as one line: ``OSError`` without its errno tuple, the file named."""
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
