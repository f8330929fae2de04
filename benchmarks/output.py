"""Output benchmark: what the tractor receives. Every rapid PGN (and 129029) decoded off the
bus by an independent decoder (the DBC through cantools; the table decoder for 129029) and
compared with the simulator's truth at its bus timestamp; intervals, lateness against the
slot, and the CPU of the ECU's thread — tractor (20 Hz RTS) and pole in real time on
python-can's ``virtual`` bus, then once more under a flood of foreign frames at full bus load.

The ECU runs in this process's main thread (``run_source_session`` on a monotonic clock, its
monitor on an empty channel); a second thread logs the bus, a third floods it. CPU is the main
thread's ``time.thread_time()``; the simulated source's own calls (replay of the recorded
samples) are timed in line and subtracted, so "ECU CPU" is the runtime alone (the logger and
the flooder run in other threads). 129542's σ is decoded off the bus with the 129029 of the
same SID, so every method-4 129029 is checked against 3σ of what the ECU broadcast. The
machine is shared: the load average is printed with every figure.

Usage: ``python benchmarks/output.py [--duration 120] [--scenarios tractor pole]
[--flood tractor] [--propagation auto]``; on vcan0 in the QEMU guest (docs/vcan.md), the
scenarios simulated on the host first: ``--sim-cache build --prepare``, then
``scripts/vcan-run .venv/bin/python benchmarks/output.py --interface socketcan --channel vcan0
--sim-cache build --duration 60``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import pickle
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools
import numpy as np

from prism_ecu.clock import MonotonicClock, SimulatedClock
from prism_ecu.config.model import parse_config
from prism_ecu.ecu.runtime import EcuRuntime
from prism_ecu.harness.session import REALTIME_SWITCH_INTERVAL_S, run_source_session
from prism_ecu.harness.simulated import SimulatedSource
from prism_ecu.isobus.fast_packet import FastPacketReceiver
from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.nmea2000.pgn129029 import decode_129029
from prism_ecu.offline.scoring import TruthScorer, quantization_rms_m
from prism_ecu.sim import SimResult, simulate
from prism_ecu.sources.events import Event

DBC = Path(__file__).resolve().parents[1] / "dbc" / "prism_ecu.dbc"
RAPID = (129025, 129026, 127250, 65267, 65256)
PERIOD_S = {129025: 0.1, 129026: 0.1, 127250: 0.1, 65267: 0.2, 65256: 0.2, 129029: 1.0}
BITRATE_BPS = 250_000  # ISO 11783-2
FRAME_BITS = 67 + 64 + 24  # an 8-byte extended frame with typical stuffing (≈ 155 bits)
FLOOD_FRAMES_PER_S = BITRATE_BPS / FRAME_BITS  # full bus load: ≈ 1600 frames/s
FLOOD_BATCH_S = 0.005
FLOOD_ID = J1939Id(6, 0x1FF00, 0x42).to_can_id()  # a proprietary PGN from another node
_channels = itertools.count()


class TimedSource(SimulatedSource):
    """The simulated source, its calls' thread CPU time summed (subtracted from the ECU's)."""

    cpu_s = 0.0

    def poll(self, now_s: float) -> list[Event]:
        """The base poll, timed."""
        t0 = time.thread_time()
        try:
            return super().poll(now_s)
        finally:
            self.cpu_s += time.thread_time() - t0

    def source_time(self, now_s: float) -> float:
        """The base clock mapping, timed."""
        t0 = time.thread_time()
        try:
            return super().source_time(now_s)
        finally:
            self.cpu_s += time.thread_time() - t0


@dataclass
class Logged:
    """Frames as the bus delivered them: (bus timestamp, id, data)."""

    frames: list[tuple[float, int, bytes]] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)


def _log(bus: can.BusABC, out: Logged) -> None:
    while not out.stop.is_set():
        msg = bus.recv(0.05)
        if msg is not None and msg.is_extended_id:
            out.frames.append((msg.timestamp, msg.arbitration_id, bytes(msg.data)))


def _flood(bus: can.BusABC, stop: threading.Event, sent: list[int]) -> None:
    per_batch = round(FLOOD_FRAMES_PER_S * FLOOD_BATCH_S)
    msg = can.Message(arbitration_id=FLOOD_ID, data=bytes(range(8)), is_extended_id=True)
    t_next = time.monotonic()
    while not stop.is_set():
        for _ in range(per_batch):
            bus.send(msg)
        sent[0] += per_batch
        t_next += FLOOD_BATCH_S
        time.sleep(max(0.0, t_next - time.monotonic()))


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} ({os.cpu_count()} CPUs)"


def score_bus(frames: list[tuple[float, int, bytes]], rt: EcuRuntime, sim: SimResult,
              utc0: float, source_time_of_bus: Callable[[float], float],
              ) -> tuple[TruthScorer, dict[int, list[float]], list[float]]:
    """Decode the ECU's frames (bus timestamp, id, data) with the independent decoders and
    score them against the truth: the scorer, the bus times per PGN and the 129542 σ_h's."""
    sa = rt.stack.address
    db = cantools.database.load_file(str(DBC), frame_id_mask=0x3FFFF00)
    scorer = TruthScorer(sim, rt.outputs.geo, lambda t: t - utc0)
    fast = FastPacketReceiver({129029, 129542})
    times: dict[int, list[float]] = {pgn: [] for pgn in PERIOD_S}
    waiting: dict[int, tuple[dict, float]] = {}  # 129029 by SID until its 129542 comes
    sigmas = []
    for t_bus, can_id, data in frames:
        ident = J1939Id.from_can_id(can_id)
        if ident.source != sa:
            continue
        t_src = source_time_of_bus(t_bus)
        if ident.pgn in RAPID:
            values = db.get_message_by_frame_id(can_id).decode(data, decode_choices=False)
            scorer.add(ident.pgn, dict(values), t_src)
            times[ident.pgn].append(t_bus)
        elif ident.pgn in (129029, 129542):
            msg = fast.on_frame(CanFrame(can_id, data), t_bus)
            if msg is None:
                continue
            if msg.pgn == 129029:
                d = decode_129029(msg.payload)
                for sid in list(waiting):  # a 129029 whose 129542 never came
                    scorer.add(129029, *waiting.pop(sid))
                waiting[d.sid] = ({k: getattr(d, k) for k in d.__dataclass_fields__}, t_src)
                times[129029].append(t_bus)
            else:
                noise = db.get_message_by_name("GnssNoiseStatistics").decode(
                    msg.payload, decode_choices=False)
                rms = noise["rms_position_uncertainty"]
                rms = None if rms > 655.33 else float(rms)  # 0xFFFF: not available
                if noise["sid"] in waiting:
                    values, t_fix = waiting.pop(noise["sid"])
                    scorer.add(129029, values, t_fix, sigma_h_m=rms)
                if rms is not None:
                    sigmas.append(rms)
    for values, t_fix in waiting.values():
        scorer.add(129029, values, t_fix)
    return scorer, times, sigmas


def simulated(scenario: str, params: dict, cache: Path | None) -> SimResult:
    """The scenario's simulation (seed 0), from ``cache`` when it holds it: the QEMU guest is
    ×16–55 slower than the host, so it is simulated on the host first (``--prepare``)."""
    path = None if cache is None else cache / f"output-{scenario}.pkl"
    if path is not None and path.exists():
        with open(path, "rb") as fh:
            sim: SimResult = pickle.load(fh)
        return sim
    sim = simulate(scenario, seed=0, **params)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            pickle.dump(sim, fh)
    return sim


def run_case(scenario: str, duration_s: float, flood: bool, propagation: str,
             interface: str = "virtual", channel: str | None = None,
             cache: Path | None = None) -> None:
    """One real-time run, then its tables; on ``interface``/``channel`` (python-can) when
    given (e.g. socketcan vcan0: bus timestamps are then the kernel's), else a private
    ``virtual`` channel."""
    params = {"rts_rate_hz": 20} if scenario == "tractor" else {}
    sim = simulated(scenario, params, cache)
    config = parse_config(sim.config)
    chan = channel or f"bench-output-{os.getpid()}-{next(_channels)}"
    ecu_bus = can.Bus(interface=interface, channel=chan)
    log_bus = can.Bus(interface=interface, channel=chan)
    flood_bus = can.Bus(interface=interface, channel=chan)
    null_bus = can.Bus(interface="virtual", channel=f"{chan}-monitor-{os.getpid()}")
    logged = Logged()
    flood_stop, flood_sent = threading.Event(), [0]
    threads = [threading.Thread(target=_log, args=(log_bus, logged), daemon=True)]
    if flood:
        threads.append(threading.Thread(target=_flood, args=(flood_bus, flood_stop, flood_sent),
                                        daemon=True))
    load_before = _load()
    clock = MonotonicClock()
    offset_s = time.time() - time.monotonic()  # bus timestamps are wall clock
    source = TimedSource(sim.imu, sim.rts, clock.now_s())
    for t in threads:
        t.start()
    cpu0 = time.thread_time()
    try:
        result = run_source_session(config, source, clock, ecu_bus, null_bus, duration_s,
                                    runtime_kwargs={"propagation": propagation})
    finally:
        cpu = time.thread_time() - cpu0
        flood_stop.set()
        logged.stop.set()
        for t in threads:
            t.join(2.0)
        for b in (ecu_bus, log_bus, flood_bus, null_bus):
            b.shutdown()
    rt = result.runtime
    utc0 = rt.outputs.utc_of(0.0).timestamp()
    scorer, times, sigmas = score_bus(logged.frames, rt, sim, utc0,
                                      lambda t_bus: source.source_time(t_bus - offset_s))
    flood_text = f", flood of {FLOOD_FRAMES_PER_S:.0f} foreign frames/s" if flood else ""
    bus_text = "virtual bus" if channel is None else f"{interface} {channel}"
    title = (f"{scenario}{' (20 Hz RTS)' if params else ''}, {duration_s:.0f} s real time, "
             f"{bus_text}{flood_text}, propagation {propagation}")
    if os.environ.get("BENCH_DEBUG"):
        print("129029 intervals", np.round(np.diff(times[129029]), 3).tolist())
    print(f"\n## {title}\nbefore: {load_before}; after: {_load()}")
    print("accuracy as sent vs truth at the bus timestamp (mm, mm/s, mdeg):")
    for line in scorer.table():
        print(line)
    lat0 = rt.outputs.geo.to_geodetic(0.0, 0.0, 0.0)[0]
    print(f"  1e-7° quantization alone: {quantization_rms_m(lat0) * 1000:.1f} mm RMS horizontal")
    print("intervals (ms): PGN  n  mean  sd  p99 |Δ − period|  max |Δ − period|")
    for pgn, ts in times.items():
        if len(ts) > 3:
            d = np.diff(ts[1:]) * 1000.0  # the first one after the claim is off its slot
            dev = np.abs(d - PERIOD_S[pgn] * 1000.0)
            print(f"  {pgn:6d} {len(ts):5d} {d.mean():8.2f} {d.std():6.2f} "
                  f"{np.percentile(dev, 99):7.2f} {dev.max():8.2f}")
    late = np.array(rt.send_lateness_s) * 1000.0
    if late.size:
        print(f"rapid send − slot (ms, at the port): p50 {np.percentile(late, 50):.3f}  "
              f"p99 {np.percentile(late, 99):.3f}  max {late.max():.3f}  (n={late.size}, "
              f"{rt.prebuilt_sent} sent as pre-built)")
    ecu_cpu = cpu - source.cpu_s
    print(f"ECU CPU (thread CPU {cpu:.2f} s − source replay {source.cpu_s:.2f} s) = "
          f"{ecu_cpu:.2f} s in {result.duration_s:.0f} s = "
          f"{100.0 * ecu_cpu / result.duration_s:.2f} % of one core "
          f"(estimator {config.attitude.estimator}, backend {config.attitude.backend}); "
          f"frames received {rt.stack.counters.frames_in}, flood sent {flood_sent[0]}, "
          f"samples dropped {rt.samples_dropped}")
    if sigmas:
        print(f"129542 σ_h as sent: {len(sigmas)} messages, median {np.median(sigmas) * 1000:.0f}"
              f" mm, max {max(sigmas) * 1000:.0f} mm")
    if scorer.first_fixed_s is not None and rt.claimed_at_s is not None:
        print(f"first method 4: {scorer.first_fixed_s - source.source_time(rt.claimed_at_s):.1f}"
              f" s after the claim; method-4 129029 whose true error exceeded 3σ of its 129542:"
              f" {scorer.beyond_3_sigma}")


def first_fix(scenario: str, seed: int, prior_deg: float, duration_s: float) -> tuple[
        float | None, int, int]:
    """One run on a simulated clock: (first method 4 after the claim in s or None, method-4
    129029 beyond 3σ of their 129542, method-4 129029 in all). ``prior_deg`` > 0: the configured
    heading is the truth plus an error drawn with that σ (the seed's own draw), stated as its σ."""
    params = {"rts_rate_hz": 20} if scenario == "tractor" else {}
    sim = simulate(scenario, seed=seed, **params)
    cfg = dict(sim.config)
    if prior_deg > 0.0:
        error = np.random.default_rng([seed, 12]).normal(0.0, math.radians(prior_deg))
        cfg["attitude"] = {**cfg["attitude"], "initial_yaw_rad": float(sim.truth.yaw_rad[0])
                           + float(error), "initial_yaw_sigma_rad": math.radians(prior_deg)}
    config = parse_config(cfg)
    chan = f"bench-first-fix-{os.getpid()}-{next(_channels)}"
    ecu_bus, mon_bus = (can.Bus(interface="virtual", channel=chan) for _ in range(2))
    frames: list[tuple[float, int, bytes]] = []

    class Collect:
        def feed(self, frame: CanFrame, now_s: float) -> None:
            frames.append((now_s, frame.can_id, frame.data))

    clock = SimulatedClock()
    source = SimulatedSource(sim.imu, sim.rts, clock.now_s())
    try:
        result = run_source_session(config, source, clock, ecu_bus, mon_bus, duration_s,
                                    monitor=Collect())
    finally:
        ecu_bus.shutdown()
        mon_bus.shutdown()
    rt = result.runtime
    scorer, _, _ = score_bus(frames, rt, sim, rt.outputs.utc_of(0.0).timestamp(),
                             source.source_time)
    n_fixed = len(scorer.errors.get("129029 RTK_FIXED horizontal (mm)", []))
    first = (None if scorer.first_fixed_s is None or rt.claimed_at_s is None
             else scorer.first_fixed_s - source.source_time(rt.claimed_at_s))
    return first, scorer.beyond_3_sigma, n_fixed


def first_fix_table(seeds: list[int], priors: list[float], duration_s: float) -> None:
    """First method 4 after the claim with and without a heading prior, per scenario."""
    print(f"\n## first method 4 after the claim (simulated clock, {duration_s:.0f} s, seeds "
          f"{seeds[0]}..{seeds[-1]}; prior = configured heading, truth + N(0, σ), σ stated)")
    for scenario in ("tractor", "pole"):
        for prior in priors:
            firsts, beyond, fixed = [], 0, 0
            for seed in seeds:
                f, b, n = first_fix(scenario, seed, prior, duration_s)
                firsts.append(math.inf if f is None else f)
                beyond += b
                fixed += n
            a = np.array(firsts)
            label = "no prior" if prior <= 0.0 else f"prior σ {prior:g}°"
            print(f"  {scenario:7s} {label:14s} median {np.median(a):5.1f} s  max {a.max():5.1f} s"
                  f"  ≤ 15 s: {int(np.sum(a <= 15.0))}/{len(a)}  method-4 129029 {fixed}, "
                  f"beyond 3σ of their 129542: {beyond}   ({' '.join(f'{v:.1f}' for v in a)})")


def main() -> int:
    """Run every case and print its tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--scenarios", nargs="*", default=["tractor", "pole"])
    ap.add_argument("--flood", nargs="*", default=["tractor"],
                    help="scenarios run once more under a full-load flood")
    ap.add_argument("--propagation", choices=("auto", "filter", "fit"), default="auto")
    ap.add_argument("--first-fix", nargs="*", type=int, metavar="SEED",
                    help="only the first-fix table on a simulated clock for these seeds "
                         "(held-out: 1000 …)")
    ap.add_argument("--prior-deg", nargs="*", type=float, default=[0.0, 0.5, 1.0],
                    help="heading-prior σ's of the first-fix table (0: none)")
    ap.add_argument("--interface", default="virtual",
                    help="python-can interface of the bus (socketcan: with --channel vcan0)")
    ap.add_argument("--channel", default=None, help="python-can channel (default: private)")
    ap.add_argument("--sim-cache", type=Path, default=None,
                    help="directory of simulated scenarios (reused; see --prepare)")
    ap.add_argument("--prepare", action="store_true",
                    help="only simulate the scenarios into --sim-cache (on the host)")
    args = ap.parse_args()
    if args.prepare:
        if args.sim_cache is None:
            ap.error("--prepare needs --sim-cache DIR")
        for scenario in {*args.scenarios, *args.flood}:
            simulated(scenario, {"rts_rate_hz": 20} if scenario == "tractor" else {},
                      args.sim_cache)
        return 0
    if args.first_fix:
        first_fix_table(args.first_fix, args.prior_deg, args.duration)
        return 0
    print(f"benchmarks/output.py — {_load()}; the machine may be shared with other work; "
          f"the session's interpreter switch interval {REALTIME_SWITCH_INTERVAL_S * 1000:.1f} ms "
          f"(Python's default {sys.getswitchinterval() * 1000:.1f} ms)")
    for scenario in args.scenarios:
        run_case(scenario, args.duration, False, args.propagation, args.interface,
                 args.channel, args.sim_cache)
    for scenario in args.flood:
        run_case(scenario, args.duration, True, args.propagation, args.interface,
                 args.channel, args.sim_cache)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
