"""python-can bus flags (``-i/-c/-b`` via ``can.cli.add_bus_arguments``) with a safe default."""

from __future__ import annotations

import argparse
from pathlib import Path

import can
import can.cli

DEFAULT_VIRTUAL_CHANNEL = "prism-ecu"


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """The standard python-can flags; no interface given → vcan0 if present, else virtual."""
    can.cli.add_bus_arguments(parser, group_title="CAN bus (python-can)")


def vcan0_exists() -> bool:
    """True when the kernel has a vcan0 interface up (Linux)."""
    return Path("/sys/class/net/vcan0").exists()


def resolve_bus_args(args: argparse.Namespace) -> str:
    """Fill in a default interface/channel; returns a description of the bus used."""
    channel = getattr(args, "channel", None)
    if getattr(args, "interface", None) is None:
        if vcan0_exists():
            args.interface, args.channel = "socketcan", channel or "vcan0"
        else:
            args.interface, args.channel = "virtual", channel or DEFAULT_VIRTUAL_CHANNEL
    return f"{args.interface}:{getattr(args, 'channel', None)}"


def open_bus(args: argparse.Namespace) -> can.BusABC:
    """A bus from the parsed flags (call :func:`resolve_bus_args` first)."""
    return can.cli.create_bus_from_namespace(args)
