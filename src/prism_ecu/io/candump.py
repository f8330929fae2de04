"""candump -L log lines, ``(1700000000.123456) vcan0 18EEFF80#0102…``: write and read.

The exact can-utils ``candump -L`` format (no direction suffix), so logs replay with
``canplayer`` and decode with ``cantools decode``. Extended ids print as 8 hex digits.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import TextIO

LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#([0-9A-Fa-f]*)\s*$")


@dataclass(frozen=True)
class LoggedFrame:
    """One logged frame: time (s), interface, id, extended flag, data."""

    timestamp_s: float
    channel: str
    can_id: int
    is_extended: bool
    data: bytes


def format_line(timestamp_s: float, channel: str, can_id: int, data: bytes,
                is_extended: bool = True) -> str:
    """One candump -L line (without newline)."""
    ident = f"{can_id:08X}" if is_extended else f"{can_id:03X}"
    return f"({timestamp_s:.6f}) {channel} {ident}#{bytes(data).hex().upper()}"


class CandumpWriter:
    """Writes frames to an open text file, one line each."""

    def __init__(self, fh: TextIO, channel: str = "vcan0") -> None:
        self.fh = fh
        self.channel = channel
        self.lines = 0

    def write(self, timestamp_s: float, can_id: int, data: bytes,
              is_extended: bool = True) -> None:
        """Append one frame."""
        self.fh.write(format_line(timestamp_s, self.channel, can_id, data, is_extended) + "\n")
        self.lines += 1


def parse_lines(lines: Iterable[str]) -> Iterator[LoggedFrame]:
    """Frames of candump -L lines; a malformed line raises ValueError naming its number."""
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        m = LINE.match(line.strip())
        if m is None:
            raise ValueError(f"line {n}: not a candump -L line: {line.strip()[:60]!r}")
        ts, chan, ident, data = m.groups()
        if len(data) % 2 or len(data) > 16:
            raise ValueError(f"line {n}: bad data field {data!r}")
        yield LoggedFrame(float(ts), chan, int(ident, 16), len(ident) == 8, bytes.fromhex(data))
