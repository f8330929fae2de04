"""``--nmea0183 URL`` for ``run`` and ``demo``: NMEA 0183 beside CAN (docs/nmea0183.md)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from prism_ecu.config.model import Config


def add_argument(p: argparse.ArgumentParser) -> None:
    """The flag (it overrides ``[nmea0183] destination`` of the configuration)."""
    p.add_argument("--nmea0183", metavar="URL", default=None,
                   help="also send NMEA 0183 (GGA, RMC, VTG, GST, HDT, ZDA at the [nmea0183] "
                        "rates) to udp://HOST:PORT (AgOpenGPS' AgIO: port 9999), "
                        "tcp://[HOST]:PORT (server), /dev/ttyUSB0, serial:///dev/X?baud=N "
                        "or socket://HOST:PORT")


def open_sink(args: argparse.Namespace, config: Config, command: str) -> Any:
    """The sink of ``--nmea0183`` (else the configuration's destination), opened, or None;
    a bad URL is a ValueError with one line (exit 2) before anything runs."""
    from prism_ecu.drivers.nmea0183_out import open_sink as open_nmea

    nmea = config.nmea0183
    url = args.nmea0183 or nmea.destination
    if not url:
        return None
    sink = open_nmea(url, nmea.talker, nmea.rates_hz())
    on = ", ".join(f"{k} {r:g} Hz" for k, r in nmea.rates_hz().items() if r > 0) or "nothing"
    print(f"prism-ecu {command}: NMEA 0183 ({nmea.talker}) {on} to "
          f"{sink.destination.describe()}", file=sys.stderr)
    return sink


def close_sink(sink: Any) -> None:
    """Close it and print its one-line summary (what went where, what was dropped)."""
    if sink is None:
        return
    sink.close()
    print(sink.summary())


def open_sinks(args: argparse.Namespace, config: Config, command: str) -> list[Any]:
    """:func:`open_sink` and one stream per ``[[poi]]`` entry with an
    ``nmea0183_destination`` (its talker, else ``[nmea0183] talker``; the ``[nmea0183]``
    rates), each fed from that POI's receiver (docs/multi_poi.md). All opened or none."""
    from prism_ecu.drivers.nmea0183_out import open_sink as open_nmea
    from prism_ecu.ecu.receivers import PoiSink

    sinks: list[Any] = []
    try:
        first = open_sink(args, config, command)
        if first is not None:
            sinks.append(first)
        rates = config.nmea0183.rates_hz()
        for i, poi in enumerate(config.poi):
            if poi.nmea0183_destination is None:
                continue
            talker = poi.nmea0183_talker or config.nmea0183.talker
            sink = open_nmea(poi.nmea0183_destination, talker, rates)
            print(f"prism-ecu {command}: NMEA 0183 ({talker}) of POI {poi.name!r} to "
                  f"{sink.destination.describe()}", file=sys.stderr)
            sinks.append(sink if i == 0 else PoiSink(sink, i))
    except Exception:
        close_sinks(sinks)
        raise
    return sinks


def close_sinks(sinks: list[Any]) -> None:
    """:func:`close_sink` of each (a POI's stream as well)."""
    for s in sinks:
        close_sink(getattr(s, "sink", s))
