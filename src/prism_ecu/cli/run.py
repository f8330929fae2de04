"""``prism-ecu run``: the ECU on a CAN bus, fed by a simulated Smart Prism (``--sim``) or by
the real inputs (``--rts URL`` / ``--prism URL``, pyserial URLs; docs/inputs.md)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from prism_ecu.cli import nmea0183
from prism_ecu.cli.busargs import add_bus_arguments, open_bus, resolve_bus_args
from prism_ecu.cli.values import parse_assignment, parse_overrides
from prism_ecu.config.model import Config, parse_config, with_overrides

HOLD_S = 2.0  # repeated still window after a --sim scenario's end (≤ its end_still_s of 3 s)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    p = sub.add_parser("run", help="run the ECU: claim an address and broadcast the POI")
    p.add_argument("--config", type=Path, help="configuration TOML (default: the scenario's)")
    p.add_argument("--sim", choices=("pole", "tractor"), default=None,
                   help="simulated Smart Prism scenario feeding the ECU (default tractor; "
                        "not with --rts/--prism)")
    live = p.add_argument_group("live inputs (pyserial URLs: /dev/ttyUSB0, socket://HOST:PORT, "
                                "loop://)")
    live.add_argument("--rts", metavar="URL", help="RTS (CS20) serial link: GSI / GeoCOM lines")
    live.add_argument("--prism", metavar="URL", help="Smart Prism board link (USB-CDC)")
    live.add_argument("--rts-baud", type=int, default=115200,
                      help="RTS link baud rate (default 115200; 8N1)")
    live.add_argument("--prism-baud", type=int, default=115200,
                      help="board link baud rate (default 115200; ignored by USB-CDC; the "
                           "STM32H723 image's UART link runs at 921600: docs/firmware.md)")
    live.add_argument("--rts-path", choices=("auto", "link", "board"), default="auto",
                      help="where RTS lines come from: auto = the board's MCU-stamped lines "
                           "while it forwards them, else the RTS link (default)")
    live.add_argument("--record", type=Path, metavar="LOG",
                      help="record every raw input chunk to a session log (.gz: compressed)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help='override a configuration value, e.g. attitude.estimator="acf"; '
                        "security.key_file=PATH reads that key (relative to --config's folder)")
    p.add_argument("--param", dest="params", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario parameter (TOML value), e.g. rts_rate_hz=20; repeatable")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds to run (default: until stopped; with --fast the scenario's "
                        "length)")
    p.add_argument("--fast", action="store_true",
                   help="simulated clock, as fast as possible (default: real time)")
    p.add_argument("--bus-log", type=Path, help="write every bus frame in candump -L format")
    p.add_argument("--truth-out", type=Path, metavar="FILE",
                   help="--sim only: the simulator's POI truth as CSV t,lat_deg,lon_deg,h_m at "
                        "the IMU rate, t on the --bus-log clock")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.add_argument("--allow-backup", action="store_true",
                   help="start on the last good copy (.bak) when --config is unusable "
                        "(default: refuse, saying why)")
    nmea0183.add_argument(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


def load_with_store(path: Path, allow_backup: bool = False,
                    overrides: Sequence[str] = ()) -> tuple[Config, dict[str, Any]]:
    """The configuration through its atomic store with the ``--set`` overrides applied, and the
    runtime's store/security arguments. The security policy (the key) comes from the overridden
    configuration, so ``--set security.key_file=...`` acts exactly as the file's line would
    (relative to the configuration's folder). An unusable file is a one-line error; its last
    good copy (.bak) is used only when ``allow_backup`` (then loudly)."""
    from prism_ecu.cli.errors import UserError
    from prism_ecu.config.security import policy_from_config
    from prism_ecu.config.store import ConfigStore, LoadSource, StoreError

    store = ConfigStore(path)
    try:
        loaded = store.load()
    except StoreError as exc:
        raise UserError(str(exc)) from None
    if loaded.source is LoadSource.BACKUP and not allow_backup:
        why = "; ".join(q for q in loaded.problems if not q.startswith("using the last good"))
        raise UserError(f"{why}; a last good copy {store.backup_path} exists: fix the file, or "
                        "start on the copy with --allow-backup")
    for problem in loaded.problems:
        print(f"prism-ecu run: warning: {problem}", file=sys.stderr)
    print(f"prism-ecu run: configuration {loaded.path} (`config save` writes {store.path}, the "
          f"previous copy to {store.backup_path.name})", file=sys.stderr)
    config = loaded.config
    if overrides:
        config = with_overrides(config, parse_overrides(list(overrides)))
    security = policy_from_config(config, path.parent)
    if security.key is None:
        print("prism-ecu run: no [security] key_file: configuration writes over CAN are "
              "refused" + (" (insecure_allow_writes is on)" if security.insecure_allow_writes
                           else ""), file=sys.stderr)
    return config, {"store": store, "security": security,
                    "loaded_from_backup": loaded.from_backup}


def sim_config(data: Mapping[str, Any],
               overrides: Sequence[str] = ()) -> tuple[Config, dict[str, Any]]:
    """A scenario's own configuration with the ``--set`` overrides, and the runtime's security
    argument when an override touches ``[security]`` (a relative key_file: from the working
    folder, as there is no configuration file)."""
    from prism_ecu.config.security import policy_from_config

    config = parse_config(data)
    if not overrides:
        return config, {}
    parsed = parse_overrides(list(overrides))
    config = with_overrides(config, parsed)
    return config, ({"security": policy_from_config(config)} if "security" in parsed else {})


def run(args: argparse.Namespace) -> int:
    """Simulate, start the runtime, print a status line every second."""
    from prism_ecu.harness.session import run_session
    from prism_ecu.sim import simulate

    if args.rts or args.prism:
        return run_live(args)
    if args.record:
        raise ValueError("--record needs live inputs (--rts and/or --prism)")
    from prism_ecu.cli.demo import SentLog, score_session
    from prism_ecu.tool.monitor import BusMonitor
    args.sim = args.sim or "tractor"
    sim = simulate(args.sim, seed=args.seed,
                   **dict(parse_assignment(item) for item in args.params))
    config, runtime_kwargs = (load_with_store(args.config, args.allow_backup, args.overrides)
                              if args.config else sim_config(sim.config, args.overrides))
    where = resolve_bus_args(args)
    length = float(sim.truth.t_s[-1] - sim.truth.t_s[0])
    # Real time runs until stopped (or --duration): after the scenario the simulated machine
    # stands still and its data keeps coming. --fast stops at the scenario's end by default.
    duration = args.duration if args.duration is not None else (length if args.fast
                                                                 else math.inf)
    hold_s = min(HOLD_S, sim.still_tail_s) if duration > length else None
    if hold_s is not None and hold_s <= 0.0:
        raise ValueError(f"--duration {duration:g} s outlasts the {length:.0f} s scenario, "
                         "which has no still end to hold (end_still_s = 0)")
    sink = nmea0183.open_sink(args, config, "run")
    runtime_kwargs = {**runtime_kwargs, "sinks": [sink] if sink is not None else []}
    ecu_bus = open_bus(args)
    # The in-process monitor decodes every frame: only for the bus log and the end-of-run
    # accuracy (--bus-log, --truth-out or --fast), not for a plain real-time run.
    scored = bool(args.bus_log or args.truth_out or args.fast)
    mon_bus = open_bus(args) if scored else None
    monitor = BusMonitor() if scored else None

    sent = SentLog()

    seen: dict[str, Any] = {}
    status_tick = status_view(args, config, seen)

    screen = status_tick.screen

    def tick(runtime, t) -> None:  # noqa: ANN001
        sent.runtime = runtime
        status_tick(runtime, t)

    how_long = "until stopped" if math.isinf(duration) else f"for {duration:.0f} s"
    held = (f"; after its {length:.0f} s the machine stands still" if hold_s is not None
            else "")
    print(f"prism-ecu run: {args.sim} seed {args.seed} on {where} {how_long}"
          f"{' (fast)' if args.fast else ''}{held}", file=sys.stderr)
    try:
        result = run_session(config, sim.imu, sim.rts, ecu_bus, mon_bus, duration,
                             realtime=not args.fast,
                             bus_log=args.bus_log, log_channel=str(args.channel),
                             seed=args.seed, on_tick=tick, runtime_kwargs=runtime_kwargs,
                             hold_s=hold_s, monitor=monitor,
                             on_message=sent.on_message if monitor is not None else None)
    except KeyboardInterrupt:
        if screen is not None:
            screen.close()
        return interrupted(seen)
    finally:
        if screen is not None:
            screen.close()
        ecu_bus.shutdown()
        if mon_bus is not None:
            mon_bus.shutdown()
        nmea0183.close_sink(sink)
    st = result.runtime.status()
    print(f"done: {st.frames_sent} frames sent, address {st.address}, "
          f"{result.frames_logged} frames logged")
    latency_line(result.runtime)
    late = result.runtime.send_lateness_s
    if late:
        p50, p99, worst = np.percentile(np.array(late) * 1000.0, [50, 99, 100])
        print(f"rapid PGN send − slot: p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {worst:.2f} ms "
              f"(n={len(late)})")
    for line in score_session(result, sim, sent, args.truth_out):
        print(line)
    return 0


def status_view(args: argparse.Namespace, config: Config, seen: dict[str, Any]) -> Any:
    """The per-second status: the console block redrawn in place on a terminal, else one
    plain line per second (pipes, logs); nothing with --quiet. Remembers the runtime in
    ``seen`` for the Ctrl-C summary."""
    from prism_ecu.cli.screen import LiveScreen, console_for

    screen = LiveScreen() if not args.quiet else None
    console = console_for(config)

    def tick(runtime, t) -> None:  # noqa: ANN001
        seen.update(runtime=runtime, t=t)
        if screen is None:
            return
        if screen.redraw:
            screen.show([f"prism-ecu run   {t:6.1f} s   (Ctrl-C: stop with the summary)",
                         *console(runtime.status(), t)])
        else:
            print(f"[{t:6.1f} s] {runtime.status().line()}", flush=True)
    tick.screen = screen  # type: ignore[attr-defined]  # a function attribute the caller reads
    return tick


def interrupted(seen: dict[str, Any]) -> int:
    """Ctrl-C: the normal way to stop a run; the summary of what was sent, exit 0."""
    runtime = seen.get("runtime")
    if runtime is None:
        print("\nstopped (Ctrl-C) before the ECU started", file=sys.stderr)
        return 0
    st = runtime.status()
    print(f"\nstopped (Ctrl-C) after {seen['t']:.0f} s: {st.frames_sent} frames sent, address "
          f"{st.address} ({st.claim_state}), {st.imu_samples} IMU and {st.rts_samples} RTS "
          "samples")
    print("per-PGN messages sent: " + ", ".join(
        f"{k} {v}" for k, v in runtime.outputs.counters.sent.items()))
    latency_line(runtime)
    return 0


def latency_line(runtime: Any) -> None:
    """The RTS → 129025 latency percentiles, if any 129025 was sent."""
    lat = runtime.rts_to_129025_latency_s
    if lat:
        p50, p99 = np.percentile(np.array(lat) * 1000.0, [50, 99])
        print(f"RTS sample → 129025 latency: p50 {p50:.1f} ms, p99 {p99:.1f} ms (n={len(lat)})")


def run_live(args: argparse.Namespace) -> int:
    """The ECU on live links (optionally recorded) until --duration or Ctrl-C."""
    from datetime import UTC, datetime

    from prism_ecu import __version__
    from prism_ecu.cli.replay import input_status_line
    from prism_ecu.clock import MonotonicClock
    from prism_ecu.drivers.live import LiveSource
    from prism_ecu.drivers.serial_port import SerialLink, SerialSettings
    from prism_ecu.drivers.session_log import META_UTC, SessionLogWriter
    from prism_ecu.harness.session import run_source_session
    from prism_ecu.sources.decoder import InputConfig

    if args.sim or args.params:
        raise ValueError("--sim/--param and --rts/--prism exclude each other")
    if args.truth_out:
        raise ValueError("--truth-out needs a simulated source (--sim)")
    if args.fast:
        raise ValueError("--fast needs a simulated source (--sim) or 'prism-ecu replay'")
    if args.config is None:
        raise ValueError("--config is required with --rts/--prism")
    config, runtime_kwargs = load_with_store(args.config, args.allow_backup, args.overrides)
    clock = MonotonicClock()
    recorder = None
    if args.record:
        meta = {"prism_ecu": __version__, "config": str(args.config),
                META_UTC: f"{datetime.now(UTC).isoformat()} {clock.now_s()!r}",
                "rts_baud": str(args.rts_baud), "prism_baud": str(args.prism_baud)}
        meta |= {k: v for k, v in (("rts", args.rts), ("board", args.prism)) if v}
        recorder = SessionLogWriter(args.record, meta)
    rts = (SerialLink(args.rts, name="rts", settings=SerialSettings(baudrate=args.rts_baud))
           if args.rts else None)
    board = (SerialLink(args.prism, name="board",
                        settings=SerialSettings(baudrate=args.prism_baud))
             if args.prism else None)
    board_source = config.attitude.source == "board"  # the board fuses; its POI is broadcast
    if board_source and board is None:
        raise ValueError('[attitude] source = "board" needs the board link (--prism)')
    source = LiveSource(rts, board, config=InputConfig(rts_path=args.rts_path,
                                                       board_poi=board_source),
                        recorder=recorder, clock=clock.now_s)
    where = resolve_bus_args(args)
    sink = nmea0183.open_sink(args, config, "run")
    runtime_kwargs = {**runtime_kwargs, "sinks": [sink] if sink is not None else []}
    ecu_bus, mon_bus = open_bus(args), open_bus(args)
    duration = args.duration if args.duration is not None else float("inf")

    seen: dict[str, Any] = {}
    tick = status_view(args, config, seen)

    links = ", ".join(f"{k} {v}" for k, v in (("RTS", args.rts), ("board", args.prism)) if v)
    print(f"prism-ecu run: {links} on {where}"
          f"{f', recording to {args.record}' if args.record else ''}", file=sys.stderr)
    try:
        result = run_source_session(config, source, clock, ecu_bus, mon_bus, duration,
                                    bus_log=args.bus_log, log_channel=str(args.channel),
                                    seed=args.seed, on_tick=tick,
                                    runtime_kwargs=runtime_kwargs)
    except KeyboardInterrupt:
        if tick.screen is not None:
            tick.screen.close()
        return interrupted(seen)
    finally:
        if tick.screen is not None:
            tick.screen.close()
        source.close()
        ecu_bus.shutdown()
        mon_bus.shutdown()
        nmea0183.close_sink(sink)
    st = result.runtime.status()
    print(f"done: {result.duration_s:.1f} s, {st.frames_sent} frames sent, address "
          f"{st.address}, {st.imu_samples} IMU and {st.rts_samples} RTS samples")
    print(input_status_line(source, clock.now_s()))
    return 0
