"""``prism-ecu replay LOG``: a recorded session played back into the ECU on a CAN bus.

Also home of :func:`run_source_session`, the run loop of ``run`` (live links) and ``replay``
(a session log): :func:`prism_ecu.ecu.session.run_session` for any ``Source`` and clock.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import TextIO

import can

from prism_ecu.cli.busargs import add_bus_arguments, open_bus, resolve_bus_args
from prism_ecu.config.model import Config, load_config
from prism_ecu.ecu.bus import BusPort, from_message
from prism_ecu.ecu.clock import MonotonicClock, SimulatedClock
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.ecu.session import FAST_STEP_S, REALTIME_POLL_S, SessionResult
from prism_ecu.io.candump import CandumpWriter
from prism_ecu.sources.events import Source
from prism_ecu.tool.monitor import BusMonitor

TickFn = Callable[[EcuRuntime, BusMonitor, float], None]
MessageFn = Callable[[int, int, dict, float], None]


def run_source_session(config: Config, source: Source, clock: MonotonicClock | SimulatedClock,
                       ecu_bus: can.BusABC, monitor_bus: can.BusABC, duration_s: float, *,
                       bus_log: Path | None = None, log_channel: str = "vcan0", seed: int = 0,
                       on_tick: TickFn | None = None, tick_s: float = 1.0,
                       on_message: MessageFn | None = None, utc_start: datetime | None = None,
                       stop_when_finished: bool = False,
                       should_stop: Callable[[], bool] | None = None) -> SessionResult:
    """Run the ECU on ``source`` for ``duration_s`` clock seconds (``math.inf``: until
    ``should_stop()`` or Ctrl-C); a SimulatedClock advances 1 ms per pass (as fast as possible),
    a MonotonicClock is real time. The monitor and candump log work as in ``run_session``."""
    realtime = isinstance(clock, MonotonicClock)
    t_start = clock.now_s()
    runtime = EcuRuntime(config, BusPort(ecu_bus), clock, source, rng=random.Random(seed),
                         utc_start=utc_start)
    monitor = BusMonitor()
    log_file: TextIO | None = open(bus_log, "w") if bus_log else None  # noqa: SIM115
    writer = CandumpWriter(log_file, channel=log_channel) if log_file else None
    logged = 0
    next_tick = t_start + tick_s
    try:
        runtime.start()
        while (now := clock.now_s()) - t_start < duration_s:
            if should_stop is not None and should_stop():
                break
            runtime.step(REALTIME_POLL_S if realtime else 0.0)
            while (msg := monitor_bus.recv(0.0)) is not None:
                now = clock.now_s()
                if writer is not None:
                    writer.write(msg.timestamp if realtime else now, msg.arbitration_id,
                                 bytes(msg.data), msg.is_extended_id)
                    logged += 1
                frame = from_message(msg, now)
                decoded = monitor.feed(frame, now) if frame is not None else None
                if decoded is not None and on_message is not None and frame is not None:
                    on_message(frame.can_id & 0xFF, decoded[0], decoded[1], now)
            if on_tick is not None and now >= next_tick:
                next_tick += tick_s
                on_tick(runtime, monitor, now - t_start)
            if stop_when_finished and source.finished:
                break
            if not realtime:
                clock.advance(FAST_STEP_S)
            elif source.finished:
                time.sleep(REALTIME_POLL_S)  # nothing more to read: do not spin
    finally:
        if log_file is not None:
            log_file.close()
    return SessionResult(runtime, monitor, clock.now_s() - t_start, logged)


def input_status_line(source: object, now_s: float) -> str:
    """The source's link status line, when it has one (live and replay sources)."""
    status = getattr(source, "status", None)
    return "" if status is None else status(now_s).line()


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    p = sub.add_parser("replay", help="play a recorded session log into the ECU on a CAN bus")
    p.add_argument("log", type=Path, help="session log written by 'prism-ecu run --record'")
    p.add_argument("--config", type=Path, required=True, help="configuration TOML")
    p.add_argument("--fast", action="store_true",
                   help="simulated clock, as fast as possible (default: original speed)")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds of the log to play (default: all of it)")
    p.add_argument("--bus-log", type=Path, help="write every bus frame in candump -L format")
    p.add_argument("--quiet", action="store_true", help="no status line")
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Load the log, replay it, print what was broadcast."""
    from prism_ecu.sources.session_log import ReplaySource, log_utc_at, read_session_log

    config = load_config(args.config)
    log = read_session_log(args.log)
    if not log.records:
        raise ValueError(f"{args.log}: no records")
    duration = log.duration_s if args.duration is None else min(args.duration, log.duration_s)
    clock: MonotonicClock | SimulatedClock = SimulatedClock() if args.fast else MonotonicClock()
    source = ReplaySource(log, clock.now_s())
    where = resolve_bus_args(args)
    ecu_bus, mon_bus = open_bus(args), open_bus(args)

    def tick(runtime: EcuRuntime, monitor: BusMonitor, t: float) -> None:
        if not args.quiet:
            now = runtime.clock.now_s()
            print(f"[{t:6.1f} s] {runtime.status().line()}\n           "
                  f"{input_status_line(runtime.source, now)}", flush=True)

    print(f"prism-ecu replay: {args.log} ({len(log.records)} records, {log.duration_s:.1f} s) "
          f"on {where}{' (fast)' if args.fast else ''}", file=sys.stderr)
    t_wall = time.monotonic()
    try:
        result = run_source_session(config, source, clock, ecu_bus, mon_bus, duration + 0.5,
                                    bus_log=args.bus_log, log_channel=str(args.channel),
                                    on_tick=tick, tick_s=1.0 if not args.fast else math.inf,
                                    utc_start=log_utc_at(log, log.records[0].t_s))
    except KeyboardInterrupt:
        return 130
    finally:
        ecu_bus.shutdown()
        mon_bus.shutdown()
    st = result.runtime.status()
    print(f"done: {result.duration_s:.1f} s of log in {time.monotonic() - t_wall:.1f} s, "
          f"{st.frames_sent} frames sent, {st.imu_samples} IMU and {st.rts_samples} RTS "
          f"samples, {result.frames_logged} frames logged")
    print(input_status_line(source, clock.now_s()))
    return 0
