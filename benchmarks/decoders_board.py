"""Board link benchmark: decoder throughput (frames/s) and clock-sync error after 10 minutes.

Decoder: a realistic board stream (IMU_SAMPLE + ATTITUDE at 100 Hz, RTS_LINE at 10 Hz, STATUS at
1 Hz) fed in 64-byte (USB full-speed packet) and 4096-byte (OS read) chunks.
Clock sync: 10 simulated minutes per seed, MCU clock ±50/±100 ppm off, latency 0.2–3 ms uniform
plus 1 % 20 ms outliers; error = to_host − (true send time + 0.2 ms floor) after 30 s.
Usage: ``python benchmarks/decoders_board.py [--seconds 120] [--seeds 5]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from prism_ecu.sources.board_link import BoardLinkDecoder, BoardLinkEncoder, encode_frame
from prism_ecu.sources.board_messages import Attitude, ImuSample, RtsLine, Status
from prism_ecu.sources.clock_sync import ClockSync, ClockSyncConfig

GSI16 = (b"*110001+0000000000000001 21.322+0000000012345670 22.322+0000000009012340 "
         b"31..06+0000000000123456 51....+0000000000000000 87..16+0000000000015000 \r\n")
FLOOR_S = 0.2e-3


def board_stream(seconds: float, seed: int = 0) -> tuple[bytes, int]:
    """Encoded bytes of ``seconds`` of board output and the number of frames in it."""
    rng = np.random.default_rng(seed)
    enc = BoardLinkEncoder()
    out: list[bytes] = []
    for k in range(int(seconds * 100)):
        t_us = 10_000 * k
        g = rng.normal(0.0, 0.05, 3)
        a = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.02, 3)
        out.append(enc.encode(ImuSample.from_si(t_us, g, a, 31.5, 0x100)))
        out.append(enc.encode(Attitude(t_us, *rng.integers(-10**6, 10**6, 3).tolist(), 9000, 3)))
        if k % 10 == 0:
            out.append(enc.encode(RtsLine(t_us + 2_000, 11_500, 0, 0, GSI16)))
        if k % 100 == 0:
            out.append(enc.encode(Status(t_us, 7, k, 0, 0, 0, k // 10, 0, 1, 0, 0x2D, 0)))
    return b"".join(out), len(out)


def decoder_throughput(seconds: float) -> None:
    """Print frames/s and MB/s of the streaming decoder for two chunk sizes."""
    data, n_frames = board_stream(seconds)
    print(f"decoder: {n_frames} frames, {len(data) / 1e6:.2f} MB "
          f"({seconds:.0f} s of board output, {n_frames / seconds:.0f} frames/s on the wire)")
    for chunk in (64, 4096):
        dec = BoardLinkDecoder()
        t0 = time.perf_counter()
        got = 0
        for i in range(0, len(data), chunk):
            got += len(dec.feed(data[i:i + chunk], i * 1e-6))
        dt = time.perf_counter() - t0
        assert got == n_frames and dec.counters.errors == 0
        rate = got / dt
        print(f"  chunks of {chunk:4d} B: {rate:9.0f} frames/s  {len(data) / dt / 1e6:6.2f} MB/s"
              f"  ({1e6 / rate:5.1f} µs/frame, {rate / (n_frames / seconds):5.0f}× real time)")
    msg = ImuSample.from_si(123456789, (0.1, 0.2, 0.3), (0.0, 0.0, 9.81))
    t0 = time.perf_counter()
    reps = 20_000
    for i in range(reps):
        encode_frame(msg, i & 0xFF)
    dt = time.perf_counter() - t0
    print(f"  encoder (IMU_SAMPLE): {reps / dt:9.0f} frames/s")


def simulate_link(seed: int, drift_ppm: float, duration_s: float = 600.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mcu_us, true send time, host receive time) at 100 Hz."""
    rng = np.random.default_rng(seed)
    n = int(duration_s * 100)
    t = np.arange(n) / 100.0 + rng.uniform(-50e-6, 50e-6, n)
    mcu = 3_000_000 + np.round(t * (1.0 + drift_ppm * 1e-6) * 1e6).astype(np.int64)
    latency = rng.uniform(FLOOR_S, 3e-3, n) + np.where(rng.random(n) < 0.01, 20e-3, 0.0)
    return mcu, 5000.0 + t, 5000.0 + t + latency


def clock_sync_error(seeds: int) -> None:
    """Print the clock-sync error statistics after 10 minutes of simulated drift."""
    print("clock sync: 10 min, latency 0.2–3 ms + 1 % 20 ms outliers, error after 30 s [µs]")
    print(f"  {'seed':>4} {'drift':>7} {'mean':>7} {'p99':>7} {'max':>7} {'σ_rep':>7} "
          f"{'drift est':>10} {'synced@':>8} {'µs/obs':>7}")
    all_err = []
    for seed in range(seeds):
        for drift in (50.0, -50.0, 100.0, -100.0):
            mcu, h_true, h_rx = simulate_link(seed, drift)
            cs = ClockSync(ClockSyncConfig(latency_floor_s=FLOOR_S))
            err, synced_at = [], None
            t0 = time.perf_counter()
            for m, ht, hr in zip(mcu.tolist(), h_true.tolist(), h_rx.tolist(), strict=True):
                cs.observe(m, hr)
                if synced_at is None and cs.status.synced:
                    synced_at = ht - h_true[0]
                if ht - h_true[0] >= 30.0:
                    err.append(cs.to_host(m) - ht)
            per_obs = (time.perf_counter() - t0) / len(mcu) * 1e6
            e = np.array(err) * 1e6
            all_err.append(e)
            st = cs.status
            print(f"  {seed:4d} {drift:+7.0f} {e.mean():7.1f} {np.percentile(np.abs(e), 99):7.1f} "
                  f"{np.abs(e).max():7.1f} {st.uncertainty_s * 1e6:7.1f} {st.drift_ppm:+10.2f} "
                  f"{synced_at if synced_at is not None else float('nan'):7.1f}s {per_obs:7.1f}")
    e = np.concatenate(all_err)
    print(f"  all: mean {e.mean():.1f} µs, p99 |err| {np.percentile(np.abs(e), 99):.1f} µs, "
          f"max |err| {np.abs(e).max():.1f} µs over {len(e)} samples")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="board stream length (s)")
    ap.add_argument("--seeds", type=int, default=3, help="clock-sync seeds (× 4 drifts)")
    args = ap.parse_args()
    decoder_throughput(args.seconds)
    clock_sync_error(args.seeds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
