"""``prism-ecu demo``: the main job on the embedded default: a simulated Smart Prism (tractor
by default) feeding the ECU on a bus (vcan0 if present, else python-can's ``udp_multicast`` on
the loopback, which the tool in another shell reaches too), with a live decoded view of the
bus, and at the end the accuracy of every rapid PGN as sent (and of 129029 at its epoch)
against the simulator's truth."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from prism_ecu.cli import nmea0183, poi
from prism_ecu.cli.busargs import add_bus_arguments, open_bus, resolve_bus_args
from prism_ecu.cli.screen import LiveScreen, console_for
from prism_ecu.nmea2000.pgn129029 import GnssMethod
from prism_ecu.offline.scoring import metres_between

SCORED_PGNS = frozenset({129025, 129026, 129029, 127250, 65267, 65256})


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the subcommand."""
    p = sub.add_parser("demo", help="simulated Smart Prism → ECU → bus, with a live view")
    p.add_argument("--scenario", choices=("pole", "tractor"), default="tractor")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=120.0,
                   help="seconds to run (default 120: the tractor's estimator converges in its "
                        "first headland turn)")
    p.add_argument("--bus-log", type=Path, help="write every bus frame in candump -L format")
    p.add_argument("--fast", action="store_true",
                   help="headless on a simulated clock, as fast as possible")
    p.add_argument("--truth-out", type=Path, metavar="FILE",
                   help="write the simulator's POI truth as CSV t,lat_deg,lon_deg,h_m at the "
                        "IMU rate, t on the --bus-log clock")
    nmea0183.add_argument(p)
    poi.add_argument(p)
    add_bus_arguments(p)
    p.set_defaults(func=run)


class SentLog:
    """Every decoded message with the monitor's receive time and the ECU's σ then."""

    def __init__(self) -> None:
        self.messages: list[tuple[int, dict, float, float | None]] = []
        self.runtime = None  # set at the first tick: the σ the ECU reports

    def on_message(self, source: int, pgn: int, values: dict, now_s: float) -> None:
        """Session callback: keep the position, velocity and heading PGNs (with [[poi]]: of
        the ECU's own receiver only, the scenario's POI the truth is of)."""
        rt = self.runtime
        if rt is not None and rt.receivers is not None and source != rt.stack.address:
            return
        if pgn in SCORED_PGNS:
            sigma = None if self.runtime is None else self.runtime.poi_sigma_h_m
            self.messages.append((pgn, values, now_s, sigma))


def score_session(result, sim, sent: SentLog,  # noqa: ANN001
                  truth_out: Path | None = None) -> list[str]:
    """The end-of-run accuracy lines (every rapid PGN as sent, 129029 at its epoch), and the
    truth CSV on the bus-log clock if asked."""
    from prism_ecu.offline.scoring import TruthScorer, quantization_rms_m, write_truth_csv

    rt = result.runtime
    utc0 = rt.outputs.utc_of(0.0)
    t_utc0 = utc0.timestamp()
    runtime_of_source = -rt.source.source_time(0.0)  # runtime = source time + this
    lines = []
    if truth_out is not None:
        t_end = rt.source.source_time(rt.clock.now_s())
        n = write_truth_csv(truth_out, sim, rt.outputs.geo,
                            lambda t: t + runtime_of_source + result.log_offset_s, t_end)
        lines.append(f"truth: {n} rows to {truth_out} (t on the bus-log clock)")
    scorer = TruthScorer(sim, rt.outputs.geo, lambda t: t - t_utc0)
    for pgn, values, now_s, sigma in sent.messages:
        scorer.add(pgn, values, rt.source.source_time(now_s), sigma)
    if scorer.errors:
        lat0 = rt.outputs.geo.to_geodetic(0.0, 0.0, 0.0)[0]
        lines.append("as sent vs simulator truth (rapid PGNs at their send instant, 129029 at "
                     "its RTS epoch; mm, mm/s, mdeg):")
        lines += scorer.table()
        lines.append(f"  1e-7° quantization alone: {quantization_rms_m(lat0) * 1000:.1f} mm RMS "
                     "horizontal (129025, 65267)")
    if scorer.first_fixed_s is not None:
        t_claim = rt.source.source_time(rt.claimed_at_s) if rt.claimed_at_s is not None else None
        after = ("" if t_claim is None
                 else f", {scorer.first_fixed_s - t_claim:.1f} s after the claim")
        lines.append(f"first 129029 RTK fixed at source time {scorer.first_fixed_s:.1f} s"
                     f"{after}; {scorer.beyond_3_sigma} fixed with a true error beyond 3σ")
    return lines


def run(args: argparse.Namespace) -> int:
    """Run, show, score."""
    from prism_ecu.config.model import parse_config
    from prism_ecu.harness.session import SessionResult, run_session
    from prism_ecu.sim import simulate, truth_at
    from prism_ecu.tool.monitor import BusMonitor

    sim = simulate(args.scenario, seed=args.seed)
    config = poi.with_pois(parse_config(sim.config), args.pois)
    where = resolve_bus_args(args)
    live = not args.fast
    sent = SentLog()
    fixes: list[tuple[float, float, float, float, int]] = []  # (t_utc, lat, lon, h, method)

    heard: dict[int, int] = {}  # messages decoded off the bus, per PGN (any source)

    def on_message(source: int, pgn: int, values: dict, now_s: float) -> None:
        sent.on_message(source, pgn, values, now_s)
        heard[pgn] = heard.get(pgn, 0) + 1
        rt = sent.runtime  # with [[poi]]: only the ECU's own receiver is scored against truth
        ours = rt is None or rt.receivers is None or source == rt.stack.address
        if ours and pgn == 129029 and values["method"] in (GnssMethod.RTK_FIXED,
                                                             GnssMethod.RTK_FLOAT):
            fixes.append((values["date_days"] * 86400.0 + values["time_s"],
                          values["latitude_deg"], values["longitude_deg"], values["altitude_m"],
                          int(values["method"])))

    monitor = BusMonitor()
    seen: dict[str, Any] = {}
    screen = LiveScreen() if live else None
    console = console_for(config)

    def on_tick(runtime, t) -> None:  # noqa: ANN001
        sent.runtime = runtime
        seen.update(runtime=runtime, t=t)
        if screen is None:
            return
        lines = [f"prism-ecu demo — {args.scenario} seed {args.seed} on "
                 f"{args.interface}:{args.channel}   "
                 f"t = {t:5.1f} / {args.duration:.0f} s   (Ctrl-C: stop with the summary)",
                 *console(runtime.status(), t), *poi.receiver_lines(runtime), ""]
        lines += poi.label_sources(monitor.render(runtime.clock.now_s()), runtime)
        screen.show(lines)

    sinks = nmea0183.open_sinks(args, config, "demo")
    ecu_bus, mon_bus = open_bus(args), open_bus(args)
    try:
        result = run_session(config, sim.imu, sim.rts, ecu_bus, mon_bus, args.duration,
                             realtime=live, bus_log=args.bus_log,
                             log_channel=str(args.channel), seed=args.seed, monitor=monitor,
                             on_tick=on_tick, on_message=on_message,
                             runtime_kwargs={"sinks": sinks})
    except KeyboardInterrupt:
        if screen is not None:
            screen.close()
        if "runtime" not in seen:
            print("\nstopped (Ctrl-C) before the ECU started")
            return 0
        print("\nstopped (Ctrl-C)")
        result = SessionResult(seen["runtime"], monitor, seen["t"], 0)
    finally:
        if screen is not None:
            screen.close()
        ecu_bus.shutdown()
        mon_bus.shutdown()
        nmea0183.close_sinks(sinks)

    rt = result.runtime
    utc0 = rt.outputs.utc_of(0.0)
    day0 = (utc0 - utc0.replace(hour=0, minute=0, second=0, microsecond=0)).total_seconds()
    days0 = (utc0.date() - utc0.date().replace(year=1970, month=1, day=1)).days
    errors: dict[int, list[tuple[float, float, float]]] = {}
    for t_utc, lat, lon, h, method in fixes:
        t_src = t_utc - days0 * 86400.0 - day0
        truth = truth_at(sim.trajectory, [t_src], sim.lever_arm_imu_to_prism_m,
                         sim.lever_arm_imu_to_poi_m).p_poi_n_m[0]
        lat_t, lon_t, h_t = rt.outputs.geo.to_geodetic(*map(float, truth))
        dn, de = metres_between(lat, lon, lat_t, lon_t)
        errors.setdefault(method, []).append((de, dn, h - h_t))
    st = rt.status()
    print(f"\n{args.scenario} seed {args.seed} on {where}: {result.duration_s:.1f} s, "
          f"address {st.address} ({st.claim_state}), {st.frames_sent} frames sent, "
          f"{result.frames_logged} logged{f' to {args.bus_log}' if args.bus_log else ''}")
    per_pgn = dict(rt.outputs.counters.sent)
    if "126993" not in per_pgn:  # the heartbeat is sent by the runtime, not the output table
        per_pgn["126993"] = heard.get(126993, 0)
    print("per-PGN messages sent:", ", ".join(f"{k} {v}" for k, v in per_pgn.items()))
    for method, errs in sorted(errors.items()):
        e = np.array(errs) * 1000.0
        rmse = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
        print(f"broadcast 129029 POI vs simulator truth at the RTS epoch, "
              f"{GnssMethod(method).name}: n={len(e)}  mean dE/dN/dU "
              f"{e[:, 0].mean():.1f}/{e[:, 1].mean():.1f}/{e[:, 2].mean():.1f} mm  "
              f"RMSE_3D {rmse:.1f} mm  (estimator {config.attitude.estimator})")
    if not errors:
        print("no 129029 with a position was broadcast (still calibrating?)")
    for line in score_session(result, sim, sent, args.truth_out):
        print(line)
    return 0
