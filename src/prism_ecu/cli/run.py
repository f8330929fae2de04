"""``prism-ecu run``: the ECU on a CAN bus, fed by a simulated Smart Prism (serial inputs: #5)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from prism_ecu.cli.busargs import add_bus_arguments, open_bus, resolve_bus_args
from prism_ecu.cli.values import parse_assignment
from prism_ecu.config.model import load_config, parse_config


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    p = sub.add_parser("run", help="run the ECU: claim an address and broadcast the POI")
    p.add_argument("--config", type=Path, help="configuration TOML (default: the scenario's)")
    p.add_argument("--sim", choices=("pole", "tractor"), default="tractor",
                   help="simulated Smart Prism scenario feeding the ECU (default tractor)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", dest="params", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario parameter (TOML value), e.g. rts_rate_hz=20; repeatable")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds to run (default: the scenario's length)")
    p.add_argument("--fast", action="store_true",
                   help="simulated clock, as fast as possible (default: real time)")
    p.add_argument("--bus-log", type=Path, help="write every bus frame in candump -L format")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate, start the runtime, print a status line every second."""
    from prism_ecu.ecu.session import run_session
    from prism_ecu.sim import simulate

    sim = simulate(args.sim, seed=args.seed,
                   **dict(parse_assignment(item) for item in args.params))
    config = load_config(args.config) if args.config else parse_config(sim.config)
    where = resolve_bus_args(args)
    ecu_bus, mon_bus = open_bus(args), open_bus(args)
    duration = args.duration or float(sim.truth.t_s[-1] - sim.truth.t_s[0])

    def tick(runtime, monitor, t) -> None:  # noqa: ANN001
        if not args.quiet:
            print(f"[{t:6.1f} s] {runtime.status().line()}", flush=True)

    print(f"prism-ecu run: {args.sim} seed {args.seed} on {where} for {duration:.0f} s"
          f"{' (fast)' if args.fast else ''}", file=sys.stderr)
    try:
        result = run_session(config, sim, ecu_bus, mon_bus, duration, realtime=not args.fast,
                             bus_log=args.bus_log, log_channel=str(args.channel),
                             seed=args.seed, on_tick=tick)
    except KeyboardInterrupt:
        return 130
    finally:
        ecu_bus.shutdown()
        mon_bus.shutdown()
    st = result.runtime.status()
    print(f"done: {st.frames_sent} frames sent, address {st.address}, "
          f"{result.frames_logged} frames logged")
    lat = result.runtime.rts_to_129025_latency_s
    if lat:
        p50, p99 = np.percentile(np.array(lat) * 1000.0, [50, 99])
        print(f"RTS sample → 129025 latency: p50 {p50:.1f} ms, p99 {p99:.1f} ms (n={len(lat)})")
    return 0
