"""ECU runtime benchmark: RTS → 129025 latency (p50/p99), 10 Hz send jitter, CPU use of
``prism-ecu run`` with 100 Hz IMU + 20 Hz RTS, and the bus load at 250 kbit/s.

Runs ``prism-ecu run`` in real time in a child process (python-can ``virtual`` bus, its own
in-process monitor writing a candump -L log), measures the child's CPU time, and analyses the
log. Usage: ``python benchmarks/ecu.py [--duration 60]``.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from prism_ecu.io.candump import parse_lines
from prism_ecu.isobus.frame import J1939Id

BITRATE_BPS = 250_000  # ISO 11783-2
# Extended data frame without stuffing: SOF 1, id 11+SRR+IDE+18, RTR 1, r1 r0 2, DLC 4,
# CRC 15 + delimiter 1, ACK 2, EOF 7, IFS 3 = 67 bits + 8 per data byte. Stuff bits add at
# most one per four bits of the 54 + 8n stuffed bits (worst case).
FRAME_OVERHEAD_BITS = 67
STUFFED_SPAN_BITS = 54


def frame_bits(dlc: int, worst_case_stuffing: bool) -> float:
    """Bits on the wire of one extended frame."""
    bits = FRAME_OVERHEAD_BITS + 8 * dlc
    if worst_case_stuffing:
        bits += (STUFFED_SPAN_BITS + 8 * dlc - 1) // 4
    return bits


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    log = Path(tempfile.mkdtemp(prefix="prism-ecu-bench-")) / "bus.log"
    cmd = [sys.executable, "-m", "prism_ecu.cli.main", "run", "--sim", "tractor",
           "--param", "rts_rate_hz=20", "--duration", str(args.duration), "--quiet",
           "--bus-log", str(log), "-i", "virtual", "-c", "bench"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    out = proc.stdout.read() if proc.stdout else ""
    if os.waitstatus_to_exitcode(status) != 0:
        print(out)
        return 1
    cpu = usage.ru_utime + usage.ru_stime
    print(f"prism-ecu run, tractor, 100 Hz IMU + 20 Hz RTS, {args.duration:.0f} s real time")
    m = re.search(r"latency: p50 ([\d.]+) ms, p99 ([\d.]+) ms \(n=(\d+)\)", out)
    if m:
        print(f"  RTS sample entering the ECU → its 129025 leaving: p50 {m[1]} ms, "
              f"p99 {m[2]} ms (n={m[3]}; 129025 goes out on a fixed 10 Hz schedule)")
    print(f"  CPU: {cpu:.2f} s of {wall:.1f} s wall = {100 * cpu / wall:.1f} % of one core "
          f"(includes start-up, the simulation and the in-process monitor/logger)")
    frames = list(parse_lines(log.read_text().splitlines()))
    t = np.array([f.timestamp_s for f in frames
                  if J1939Id.from_can_id(f.can_id).pgn == 129025])
    gaps_ms = np.diff(t) * 1000.0
    dev = np.abs(gaps_ms - 100.0)
    print(f"  129025 send interval: mean {gaps_ms.mean():.2f} ms, sd {gaps_ms.std():.2f} ms, "
          f"|Δ−100 ms| p99 {np.percentile(dev, 99):.2f} ms, max {dev.max():.2f} ms "
          f"(n={len(gaps_ms)})")
    span = frames[-1].timestamp_s - frames[0].timestamp_s
    steady = [f for f in frames if f.timestamp_s > frames[0].timestamp_s + 20.0]
    s_span = steady[-1].timestamp_s - steady[0].timestamp_s
    for label, worst in (("nominal", False), ("worst-case stuffing", True)):
        bits = sum(frame_bits(len(f.data), worst) for f in steady)
        print(f"  bus load at 250 kbit/s ({label}): {100 * bits / s_span / BITRATE_BPS:.2f} %"
              f"  ({len(steady) / s_span:.1f} frames/s in steady state)")
    print(f"  ({len(frames)} frames over {span:.1f} s; log {log})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
