"""Several POIs benchmark: the second receiver's GGA and 129025 as sent vs the truth of its own
POI, and the CPU a second receiver adds to the ECU.

The tractor (or pole) scenario runs on the simulated clock (``run_session``, as ``--fast``)
twice with the same seed: once with the scenario's POI only, once with ``[[poi]]`` = that POI
plus a front hitch (lever arm ``--hitch``), whose NMEA 0183 stream goes to a UDP socket nobody
reads. Every hitch GGA is decoded with pynmea2 and compared with the truth of the hitch at the
UTC it states; the hitch receiver's 129025 (its own source address) is decoded off the bus and
compared at its send instant. CPU: the thread CPU clock inside the second receiver's steps (its
claim, requests, outputs, NMEA), and ``time.process_time()`` of each whole run (noisy on a
shared machine: the load average is printed).

Usage: ``python benchmarks/multi_poi.py [--scenario tractor] [--duration 120] [--seed 0]``
"""

from __future__ import annotations

import argparse
import os
import socket
import time
from datetime import datetime
from typing import Any

import can
import pynmea2

from nmea0183 import horizontal_error_m, stats_line  # the sibling benchmark's scoring
from prism_ecu.config.model import config_to_dict, parse_config
from prism_ecu.drivers.nmea0183_out import Nmea0183Sink, UdpDestination
from prism_ecu.ecu.receivers import PoiSink, ReceiverGroup
from prism_ecu.harness.session import run_session
from prism_ecu.isobus.frame import CanFrame
from prism_ecu.nmea0183.stream import Nmea0183Stream
from prism_ecu.nmea2000 import dbc
from prism_ecu.sim import simulate

RATES = {"GGA": 10.0, "RMC": 1.0, "VTG": 10.0, "GST": 1.0, "HDT": 10.0, "ZDA": 1.0}
STEP_CPU_NS = [0, 0]  # thread CPU inside ReceiverGroup.step, number of steps


def _timed_steps() -> None:
    """Count the thread CPU of every further receiver's step."""
    plain = ReceiverGroup.step

    def step(self: ReceiverGroup, index: int) -> None:
        t0 = time.thread_time_ns()
        plain(self, index)
        STEP_CPU_NS[0] += time.thread_time_ns() - t0
        STEP_CPU_NS[1] += 1
    ReceiverGroup.step = step  # type: ignore[method-assign]


class Recording(UdpDestination):
    """A UDP destination (to a socket nobody reads) that also keeps what it wrote."""

    def __init__(self, port: int) -> None:
        super().__init__("127.0.0.1", port)
        self.sent: list[bytes] = []

    def write(self, data: bytes) -> None:
        """Send as the real one does, and remember."""
        super().write(data)
        self.sent.append(data)


def _run(args: argparse.Namespace, two: bool) -> tuple[float, Any]:
    sim = simulate(args.scenario, seed=args.seed)
    config = parse_config(sim.config)
    sinks: list[Any] = []
    dest = None
    reader = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # bound, never read
    reader.bind(("127.0.0.1", 0))
    if two:
        d = config_to_dict(config)
        rear = d["geometry"].pop("lever_arm_imu_to_poi_m")
        d["poi"] = [{"name": "rear axle", "lever_arm_imu_to_poi_m": rear},
                    {"name": "front hitch", "lever_arm_imu_to_poi_m": list(args.hitch)}]
        config = parse_config(d)
        dest = Recording(reader.getsockname()[1])
        sinks = [PoiSink(Nmea0183Sink(Nmea0183Stream("GP", RATES), dest), 1)]
    chan = f"multi-poi-bench-{two}-{os.getpid()}"
    ecu_bus = can.Bus(interface="virtual", channel=chan)
    mon_bus = can.Bus(interface="virtual", channel=chan)
    frames: list[tuple[float, CanFrame]] = []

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
    return cpu, (sim, result, frames, dest)


def main() -> None:
    """Run both, print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", choices=("tractor", "pole"), default="tractor")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hitch", type=float, nargs=3, default=(2.4, 0.0, -2.6),
                    metavar=("X", "Y", "Z"), help="IMU → second POI lever arm, body frame (m)")
    args = ap.parse_args()
    _timed_steps()
    cpu_one, _ = _run(args, two=False)
    cpu_two, (sim, result, frames, dest) = _run(args, two=True)
    rt = result.runtime
    second = rt.receivers.receivers[1]
    geo, utc0 = rt.outputs.geo, rt.outputs.utc_of(0.0)
    gga: dict[int, list[float]] = {}
    for chunk in dest.sent:
        for line in chunk.decode("ascii").splitlines():
            m = pynmea2.parse(line, check=True)
            if m.sentence_type != "GGA" or m.gps_qual == 0:
                continue
            t_src = (datetime.combine(utc0.date(), m.timestamp) - utc0).total_seconds()
            if t_src < -43200.0:  # the run crossed UTC midnight
                t_src += 86400.0
            gga.setdefault(m.gps_qual, []).append(
                horizontal_error_m(sim, geo, t_src, m.latitude, m.longitude, args.hitch))
    can_errs: dict[int, list[float]] = {}
    levers = {rt.stack.address: sim.lever_arm_imu_to_poi_m, second.stack.address: args.hitch}
    for now, f in frames:
        sa = f.can_id & 0xFF
        if (f.can_id >> 8) & 0x3FFFF == 129025 and sa in levers:
            v = dbc.decode_payload(129025, f.data)
            can_errs.setdefault(sa, []).append(horizontal_error_m(
                sim, geo, rt.source.source_time(now), v["latitude"], v["longitude"],
                levers[sa]))
    load = os.getloadavg()
    print(f"several POIs benchmark: {args.scenario} seed {args.seed}, {args.duration:.0f} s on "
          f"the simulated clock (estimator {rt.config.attitude.estimator}), second POI lever "
          f"{tuple(args.hitch)} m, load avg {load[0]:.1f}/{load[1]:.1f}")
    print("second POI as sent vs the truth of that POI (horizontal):")
    names = {4: "GGA quality 4 (RTK fixed)", 5: "GGA quality 5 (RTK float)"}
    for q, errs in sorted(gga.items()):
        print(stats_line(f"{names.get(q, f'GGA quality {q}')}, POI 2", errs, 40))
    for sa, errs in sorted(can_errs.items()):
        print(stats_line(f"129025 from SA {sa} "
                         f"({'POI 1' if sa == rt.stack.address else 'POI 2'})", errs, 40))
    in_steps = STEP_CPU_NS[0] / 1e9
    print(f"CPU of the second receiver (thread CPU in its steps): {in_steps * 1000:.1f} ms for "
          f"{args.duration:.0f} s = {100.0 * in_steps / args.duration:.3f} % of one core, "
          f"{1e6 * in_steps / max(STEP_CPU_NS[1], 1):.1f} µs per step ({STEP_CPU_NS[1]} steps; "
          "claim, requests, outputs, its NMEA 0183)")
    print(f"whole run (process CPU, noisy on a shared machine): {cpu_one:.2f} s with one "
          f"receiver, {cpu_two:.2f} s with two ({cpu_two - cpu_one:+.2f} s)")


if __name__ == "__main__":
    main()
