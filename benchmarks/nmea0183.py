"""NMEA 0183 benchmark: GGA as sent vs the simulator's truth (the CAN 129025 of the same run
beside it), and the CPU the NMEA 0183 output adds to the ECU.

The tractor (or pole) scenario runs on the simulated clock (``run_session``, as ``--fast``)
twice with the same seed: once with an NMEA 0183 sink writing to a UDP socket nobody reads
(every byte goes through the kernel, as in the field), once without. Every GGA written is
decoded with pynmea2 and compared with the truth at the UTC it states; 129025 is decoded off the
bus and compared with the truth at its send instant. CPU is ``time.process_time()`` of the
whole run; the difference is what the sentences cost (encoding, the fix, the writes), given per
second of ECU operation and per GGA epoch. The machine is shared: the load average is printed.

Usage: ``python benchmarks/nmea0183.py [--scenario tractor] [--duration 120] [--seed 0]``
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import time
from datetime import datetime
from typing import Any

import can
import numpy as np
import pynmea2

from prism_ecu.config.model import parse_config
from prism_ecu.drivers.nmea0183_out import Nmea0183Sink, UdpDestination
from prism_ecu.harness.session import run_session
from prism_ecu.isobus.frame import CanFrame
from prism_ecu.nmea0183.stream import Nmea0183Stream
from prism_ecu.nmea2000 import dbc
from prism_ecu.offline.scoring import metres_between
from prism_ecu.sim import simulate, truth_at

RATES = {"GGA": 10.0, "RMC": 1.0, "VTG": 10.0, "GST": 1.0, "HDT": 10.0, "ZDA": 1.0}


class TimedSink(Nmea0183Sink):
    """The real sink, with the CPU of each poll (fix, encoding, writes) summed."""

    cpu_ns = 0

    def poll(self, now_s: float, report: Any) -> None:
        """As the real one, timed with the thread's CPU clock."""
        t0 = time.thread_time_ns()
        super().poll(now_s, report)
        self.cpu_ns += time.thread_time_ns() - t0


class Recording(UdpDestination):
    """A UDP destination (to a socket nobody reads) that also keeps what it wrote."""

    def __init__(self, port: int) -> None:
        super().__init__("127.0.0.1", port)
        self.sent: list[bytes] = []

    def write(self, data: bytes) -> None:
        """Send as the real one does, and remember."""
        super().write(data)
        self.sent.append(data)


def _run(args: argparse.Namespace, with_nmea: bool) -> tuple[float, Any, Recording | None]:
    sim = simulate(args.scenario, seed=args.seed)
    config = parse_config(sim.config)
    chan = f"nmea-bench-{with_nmea}-{os.getpid()}"
    ecu_bus = can.Bus(interface="virtual", channel=chan)
    mon_bus = can.Bus(interface="virtual", channel=chan)
    frames: list[tuple[float, can.Message]] = []
    dest = None
    sinks = []
    reader = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # bound, never read
    reader.bind(("127.0.0.1", 0))
    if with_nmea:
        dest = Recording(reader.getsockname()[1])
        sinks = [TimedSink(Nmea0183Stream("GP", RATES), dest)]

    class Keep:  # the session's monitor hook: every frame with its runtime time
        def feed(self, frame: CanFrame, now_s: float) -> None:
            frames.append((now_s, frame))

    t0 = time.process_time()
    result = run_session(config, sim.imu, sim.rts, ecu_bus, mon_bus, args.duration,
                         realtime=False, seed=args.seed, monitor=Keep(),
                         runtime_kwargs={"sinks": sinks})
    cpu = time.process_time() - t0
    ecu_bus.shutdown()
    mon_bus.shutdown()
    reader.close()
    return cpu, (sim, result, frames), dest


def horizontal_error_m(sim: Any, geo: Any, t_src: float, lat: float, lon: float,
                       lever_imu_m: Any = None) -> float:
    """Horizontal distance (m) of (lat, lon) from the truth at ``t_src`` of the point at
    ``lever_imu_m`` in the IMU's axes (default: the scenario's POI)."""
    lever = sim.lever_arm_imu_to_poi_m if lever_imu_m is None else lever_imu_m
    tr = truth_at(sim.trajectory, [t_src], sim.lever_arm_imu_to_prism_m,
                  sim.lever_arm_imu_to_poi_m)
    p = tr.p_imu_n_m[0] + tr.R_body_to_nav[0] @ np.asarray(lever, float)
    lat_t, lon_t, _ = geo.to_geodetic(*map(float, p))
    dn, de = metres_between(lat, lon, lat_t, lon_t)
    return math.hypot(dn, de)


def stats_line(name: str, errs: list[float], width: int = 34) -> str:
    """One table row: n, RMS, p99 and max of ``errs`` (m) in mm."""
    e = np.array(errs) * 1000.0
    if not len(e):
        return f"  {name:<{width}} n=0"
    rms = float(np.sqrt(np.mean(e**2)))
    return (f"  {name:<{width}} n={len(e):5d}  RMS {rms:7.2f}  p99 {np.percentile(e, 99):7.2f}"
            f"  max {e.max():7.2f} mm")


def main() -> None:
    """Run both, print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", choices=("tractor", "pole"), default="tractor")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cpu_off, _, _ = _run(args, with_nmea=False)
    cpu_on, (sim, result, frames), dest = _run(args, with_nmea=True)
    assert dest is not None
    rt = result.runtime
    geo, utc0 = rt.outputs.geo, rt.outputs.utc_of(0.0)
    gga: dict[int, list[float]] = {}
    for chunk in dest.sent:
        for line in chunk.decode("ascii").splitlines():
            m = pynmea2.parse(line, check=True)
            if m.sentence_type != "GGA" or m.gps_qual == 0:
                continue
            stamp = datetime.combine(utc0.date(), m.timestamp)
            t_src = (stamp - utc0).total_seconds()
            if t_src < -43200.0:  # the run crossed UTC midnight
                t_src += 86400.0
            gga.setdefault(m.gps_qual, []).append(
                horizontal_error_m(sim, geo, t_src, m.latitude, m.longitude))
    can_errs = []
    for now, f in frames:
        if (f.can_id >> 8) & 0x3FFFF == 129025:
            v = dbc.decode_payload(129025, f.data)
            if v["latitude"] is not None:
                can_errs.append(horizontal_error_m(sim, geo, rt.source.source_time(now),
                                                   v["latitude"], v["longitude"]))
    load = os.getloadavg()
    print(f"NMEA 0183 benchmark: {args.scenario} seed {args.seed}, {args.duration:.0f} s on the "
          f"simulated clock (estimator {rt.config.attitude.estimator}), load avg "
          f"{load[0]:.1f}/{load[1]:.1f}")
    print("as sent vs simulator truth (horizontal, at the time each states / its send instant):")
    names = {4: "GGA quality 4 (RTK fixed)", 5: "GGA quality 5 (RTK float)"}
    for q, errs in sorted(gga.items()):
        print(stats_line(names.get(q, f"GGA quality {q}"), errs))
    print(stats_line("129025 (CAN, same run)", can_errs))
    built = " ".join(f"{k} {n}" for k, n in rt.sinks[0].stream.built.items())
    c = dest.counters
    print(f"sentences: {built}; {c.written} bytes written, {c.dropped} dropped")
    polls = rt.sinks[0]
    in_polls = polls.cpu_ns / 1e9
    print(f"CPU in the sink's polls (thread CPU clock): {in_polls * 1000:.1f} ms for "
          f"{args.duration:.0f} s = {100.0 * in_polls / args.duration:.3f} % of one core, "
          f"{1e6 * in_polls / max(polls.polls, 1):.0f} µs per poll ({polls.polls} polls; "
          f"fix + encoding + writes)")
    print(f"whole run (process CPU, noisy on a shared machine): {cpu_off:.2f} s without, "
          f"{cpu_on:.2f} s with NMEA 0183 ({cpu_on - cpu_off:+.2f} s)")


if __name__ == "__main__":
    main()
