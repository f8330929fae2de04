"""Throughput of the RTS line decoder (lines/s) for GSI-16 polar, GSI-16 Cartesian, GSI-8 polar
and GeoCOM TMC_GetSimpleMea lines, fed in 64-byte chunks as a serial port returns them.

Usage: ``python benchmarks/decoders_rts.py [--lines 20000] [--chunk 64] [--repeat 3]``.
Prints the best of ``--repeat`` runs per format; a CS20 streams 5–20 lines/s.
"""

from __future__ import annotations

import argparse
import math
import random
import time

from prism_ecu.sources import geocom, gsi
from prism_ecu.sources.rts_lines import RtsLineDecoder


def make_lines(kind: str, n: int, seed: int = 1) -> bytes:
    """``n`` CR/LF-terminated lines of one format with random in-range values."""
    rnd = random.Random(seed)
    out = []
    for i in range(n):
        hz, v, d = rnd.uniform(0, 2 * math.pi), rnd.uniform(1.2, 1.9), rnd.uniform(2, 800)
        if kind == "GSI-16 polar":
            line = gsi.format_polar_block(str(i), hz, v, d, reflector_height_m=1.5,
                                          block_number=i % 10_000)
        elif kind == "GSI-16 Cartesian":
            line = gsi.format_cartesian_block(str(i), d * math.sin(hz), d * math.cos(hz),
                                              d * math.cos(v), reflector_height_m=1.5)
        elif kind == "GSI-8 polar":
            line = gsi.format_polar_block(str(i), hz, v, d, gsi16=False,
                                          angle_unit=gsi.GsiUnit.DMS, reflector_height_m=1.5)
        else:
            line = geocom.format_reply(0, (f"{hz:.9f}", f"{v:.9f}", f"{d:.4f}"))
        out.append(line.encode() + b"\r\n")
    return b"".join(out)


def lines_per_second(data: bytes, n: int, chunk: int) -> float:
    """Feed ``data`` in ``chunk``-byte pieces; every line must decode."""
    dec = RtsLineDecoder()
    t0 = time.perf_counter()
    events = 0
    for i in range(0, len(data), chunk):
        events += len(dec.feed(data[i:i + chunk], float(i)))
    elapsed = time.perf_counter() - t0
    if events != n:
        raise RuntimeError(f"{events} of {n} lines decoded: {dec.counters}")
    return n / elapsed


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=20_000, help="lines per format")
    ap.add_argument("--chunk", type=int, default=64, help="bytes per feed() call")
    ap.add_argument("--repeat", type=int, default=3, help="runs per format (best is shown)")
    args = ap.parse_args()
    print(f"RTS line decoder throughput, {args.lines} lines per format, "
          f"{args.chunk}-byte chunks, best of {args.repeat}")
    print(f"{'format':<20}{'bytes/line':>12}{'lines/s':>12}{'µs/line':>10}")
    for kind in ("GSI-16 polar", "GSI-16 Cartesian", "GSI-8 polar", "GeoCOM 2108"):
        data = make_lines(kind, args.lines)
        rate = max(lines_per_second(data, args.lines, args.chunk) for _ in range(args.repeat))
        print(f"{kind:<20}{len(data) / args.lines:>12.0f}{rate:>12,.0f}{1e6 / rate:>10.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
