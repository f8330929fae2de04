"""``prism-ecu sim``: write a simulated scenario as the offline CSV contract."""

from __future__ import annotations

import argparse
from pathlib import Path

from prism_ecu.cli.values import parse_assignment


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    p = sub.add_parser("sim", help="simulate a scenario and write imu.csv, rts.csv, truth.csv, "
                                   "config.toml")
    p.add_argument("--scenario", choices=("pole", "tractor"), default="pole")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="output directory (created)")
    p.add_argument("--param", dest="params", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario parameter (TOML value), e.g. motion=\"axes\" or "
                        "max_tilt_rate_deg_s=15; repeatable")
    p.add_argument("--ideal", action="store_true",
                   help="noise-free sensors and zero latency (closed-loop checks)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Simulate and write the files."""
    from prism_ecu.sim import simulate, write_outputs

    params = dict(parse_assignment(item) for item in args.params)
    result = simulate(args.scenario, seed=args.seed, ideal=args.ideal, **params)
    args.out.mkdir(parents=True, exist_ok=True)
    write_outputs(result, args.out)
    print(f"{args.scenario} seed {args.seed}: {len(result.imu)} IMU samples, "
          f"{len(result.rts)} RTS epochs → {args.out}/")
    return 0
