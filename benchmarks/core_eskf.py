"""ESKF cost, C core vs the Python reference, on the same simulated recordings (figures printed,
not a timed test): µs per IMU sample with the RTS updates (and their re-propagation) amortised,
for the C batch call (run_eskf_c), the C filter fed per call through the binding
(CErrorStateKalmanFilter, as the live ECU does), and the Python reference (run_eskf); plus the
extra cost of one RTS update (run with RTS minus IMU-only run, per RTS epoch); and, in the
same run, x-io Fusion's C AHRS (PyPI imufusion, attitude only, no RTS) fed per call on the
same IMU samples, as the reference the C batch should not be slower than.

    .venv/bin/python benchmarks/core_eskf.py [--seconds 60] [--runs 3]

The machine's load average is printed with every table (wall times on a shared machine move
with it); with ``--runs N`` the whole table is measured N times and the median of each column
printed last. benchmarks/eskf_instructions.py gives the load-independent figure (callgrind
instructions per sample, for imufusion too).

Target (firmware/core): C ESKF ≤ 10 µs per IMU sample in batch, and no slower per sample than
imufusion's AHRS (the ``C/imufusion`` column: ≤ 1).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from prism_ecu.fusion.eskf.filter import ErrorStateKalmanFilter
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.eskf.run import run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions
from prism_ecu.native.eskf import CErrorStateKalmanFilter, run_eskf_c
from prism_ecu.sim import SimResult, simulate


def best_of(fn: Callable[[], Any], repeat: int) -> float:
    """Smallest wall time of ``repeat`` runs (s)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def per_call(cls: type, s: SimResult, opts: EskfOptions) -> tuple[float, float, int]:
    """Feed a filter sample by sample in arrival order, as the live ECU does; returns the time
    (s) spent in ``update`` and in ``update_rts`` (update + re-propagation), and the RTS count."""
    f = cls(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, opts)
    h = s.helmert.transform()
    order = np.argsort(s.rts.t_arrival_s, kind="stable")
    imu, rts = s.imu, s.rts
    rows = [(float(rts.t_s[r]), float(rts.t_arrival_s[r]), float(rts.D_m[r]),
             float(rts.Hz_rad[r]), float(rts.V_rad[r]), h) for r in order]
    j, m, t_imu, t_rts = 0, len(order), 0.0, 0.0
    clock = time.perf_counter
    for i in range(len(imu)):
        t = float(imu.t_s[i])
        t0 = clock()
        f.update(t, imu.gyro_rad_s[i], imu.accel_m_s2[i])
        t_imu += clock() - t0
        while j < m and rows[j][1] <= t:
            t0 = clock()
            f.update_rts(*rows[j])
            t_rts += clock() - t0
            j += 1
    return t_imu, t_rts, m


def imufusion_per_call(s: SimResult, g_m_s2: float) -> float | None:
    """Time (s) of x-io Fusion's AHRS (imufusion.Ahrs, update_no_magnetometer + get_quaternion,
    read, per sample as the live ECU would call it) on the recording; None if not installed."""
    try:
        import imufusion  # type: ignore[import-not-found]
    except ImportError:
        return None
    imu = s.imu
    deg = np.degrees(imu.gyro_rad_s)
    acc_g = imu.accel_m_s2 / g_m_s2
    t = imu.t_s
    ahrs = imufusion.Ahrs()
    t0 = time.perf_counter()
    for i in range(1, len(imu)):
        ahrs.set_sample_period(float(t[i] - t[i - 1]))
        ahrs.update_no_magnetometer(deg[i], acc_g[i])
        ahrs.get_quaternion()
    return time.perf_counter() - t0


COLUMNS = ("C batch", "C call", "imufusion", "Py call", "Py batch", "C/RTS", "Py/RTS",
           "py/C batch", "C/imufusion")


def row(s: SimResult, opts: EskfOptions) -> tuple[int, int, list[float]]:
    """One table row: samples, RTS count and the timings of one scenario (COLUMNS)."""
    po = PipelineOptions(tuple(s.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                         tuple(s.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                         s.helmert.transform())
    n = len(s.imu)
    t_cb = best_of(lambda: run_eskf_c(s.imu, s.rts, po, opts), 5)
    ci, cr, m = min((per_call(CErrorStateKalmanFilter, s, opts) for _ in range(2)),
                    key=lambda r: r[0] + r[1])
    pi, pr, _ = per_call(ErrorStateKalmanFilter, s, opts)
    t_pb = best_of(lambda: run_eskf(s.imu, s.rts, po, opts), 1)
    t_f = [imufusion_per_call(s, opts.gravity_m_s2) for _ in range(3)]
    us_f = float("nan") if t_f[0] is None else min(t for t in t_f if t is not None) / (n - 1) * 1e6
    us_cb = t_cb / n * 1e6
    return n, m, [us_cb, (ci + cr) / n * 1e6, us_f, (pi + pr) / n * 1e6,
                  t_pb / n * 1e6, cr / m * 1e6, pr / m * 1e6, t_pb / t_cb, us_cb / us_f]


def table(title: str, rows: list[tuple[str, int, int, list[float]]]) -> None:
    """Print one table (a run, or the medians)."""
    print(title)
    print(f"{'scenario':8} {'samples':>7} {'RTS':>4} {'C batch':>8} {'C call':>7} "
          f"{'imufusion':>9} {'Py call':>8} {'Py batch':>9} {'C/RTS':>6} {'Py/RTS':>7} "
          f"{'py/C batch':>10} {'C/imufusion':>11}")
    for name, n, m, v in rows:
        print(f"{name:8} {n:7d} {m:4d} {v[0]:8.2f} {v[1]:7.2f} {v[2]:9.2f} {v[3]:8.1f} "
              f"{v[4]:9.1f} {v[5]:6.1f} {v[6]:7.0f} {v[7]:9.0f}× {v[8]:11.2f}")


def load() -> str:
    """The machine's 1/5/15-minute load averages."""
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="motion per scenario (s)")
    ap.add_argument("--runs", type=int, default=1, help="measure the table this many times")
    args = ap.parse_args()
    cases = [("pole", simulate("pole", 0, motion="circling", idle_s=12.0,
                               duration_s=args.seconds + 12.0), "pole"),
             ("tractor", simulate("tractor", 0, passes=2, duration_s=max(args.seconds, 80.0)),
              "vehicle")]
    print(f"{os.cpu_count()} CPUs. µs per IMU sample, RTS updates amortised (batch: whole run; "
          "per call: update and update_rts calls, timed apart; imufusion: AHRS per call, no RTS)")
    runs: list[list[tuple[str, int, int, list[float]]]] = []
    for k in range(args.runs):
        before = load()
        rows = [(name, *row(s, EskfOptions(mode=mode))) for name, s, mode in cases]
        runs.append(rows)
        table(f"run {k + 1}/{args.runs} ({before} before, {load()} after)", rows)
    if args.runs > 1:
        med = [(name, n, m, [statistics.median(r[i][3][c] for r in runs)
                             for c in range(len(COLUMNS))])
               for i, (name, n, m, _) in enumerate(runs[0])]
        table(f"median of {args.runs} runs", med)
    print("C/RTS, Py/RTS: µs per update_rts call (the update and the re-propagation of the "
          "samples after its epoch). C/imufusion: C batch µs over imufusion µs per sample in the "
          "same run (target: <= 1). Best of 5 (C batch), 2 (C per call), 3 (imufusion), "
          "1 (Python) within a run.")


if __name__ == "__main__":
    main()
