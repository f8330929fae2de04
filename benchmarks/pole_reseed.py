"""Pole mode when the operator carries the pole to a new point: ``pole_reseed`` off and on.

Two tables, both through the C core and the same pipeline as ``benchmarks/heldout.py``:

- **moved tip**: simulated pole runs where the operator walks the tip 1, 3 or 5 m away at
  t = 45 s (``simulate(..., tip_moves=...)``: a minimum-jerk walk, the tip lifted 0.1 m,
  the RTS tracking throughout) and sets it down again. Per run: the re-seeds, the RMSE of
  the reported POI from 20 s after the move on, the largest error of a valid fix over its σ
  (``σ² = σ²_att + tr Σ_RTS``, as ``heldout.poi_nees``) after the move, and when the fix is
  valid again.
- **tuning set** (the pole runs of ``heldout.py``'s tuning set: no tip moves): eskf RMSE with
  the option off and on, and the re-seeds — there the re-seed must not fire, or must not make
  a run worse.

Also :func:`nis_summary`, the robust NIS figures (median, count above the gate) that
``heldout.py`` can print beside the mean.

Usage: ``python benchmarks/pole_reseed.py [--pole 12] [--jobs 2] [--no-tuning] [--no-moves]
[--no-mount-states]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from prism_ecu.assembly import pipeline_options
from prism_ecu.config.model import parse_config
from prism_ecu.fusion.attitude import AttitudeSeries
from prism_ecu.fusion.eskf.options import ARCSEC_RAD, EskfOptions, RtsNoiseModel
from prism_ecu.fusion.pipeline import process_epochs
from prism_ecu.native.eskf import run_eskf_c
from prism_ecu.offline.accuracy import interpolate_truth, poi_variance_m2
from prism_ecu.sim import simulate
from prism_ecu.sim.run import SimResult

T_MOVE_S = 45.0
MOVES = ((8, "mixed"), (3, "rocking"), (11, "wander"), (5, "person"), (2, "circling"))
"""(seed, motion) of the moved-tip runs; each is walked 1, 3 and 5 m."""
DISTANCES_M = (1.0, 3.0, 5.0)


def tip_move(d_m: float, t_s: float = T_MOVE_S) -> tuple[float, float, float, float]:
    """A walk of ``d_m`` (towards +x+y, 0.8/0.6) at ~1.2 m/s plus 1 s to lift and set down."""
    return (t_s, 1.0 + d_m / 1.2, 0.8 * d_m, 0.6 * d_m)


def nis_summary(nis: np.ndarray, gate_nis: float) -> dict[str, float]:
    """Mean, median and the count above ``gate_nis`` of the NIS of accepted innovations.

    The updates forced after a run of rejections (``max_consecutive_rejections``) are accepted
    with the gate suspended, so one of them can carry a NIS of 10⁴ and dominate the mean; the
    median and that count say whether the filter is inconsistent or had a few forced pulls.
    """
    v = np.asarray(nis, float)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"mean": math.nan, "median": math.nan, "above_gate": 0, "n": 0}
    return {"mean": float(np.mean(v)), "median": float(np.median(v)),
            "above_gate": int(np.sum(v > gate_nis)), "n": int(v.size)}


def _nominal(sim: SimResult) -> RtsNoiseModel:
    rts = sim.params["rts_errors"]
    return RtsNoiseModel(rts.distance_sigma_m, rts.distance_sigma_ppm,
                         (2.0 if rts.distance_sigma_m >= 2e-3 else 1.0) * ARCSEC_RAD)


def run_variant(sim: SimResult, reseed: bool, mount_states: bool = True) -> dict[str, Any]:
    """ESKF (C core) through the pipeline: per RTS epoch error, σ, validity; counters."""
    po = pipeline_options(parse_config(sim.config))
    nominal = _nominal(sim)
    r = run_eskf_c(sim.imu, sim.rts, po, EskfOptions(
        mode="pole", rts_noise=nominal, pole_reseed=reseed,
        estimate_mount_misalignment=mount_states))
    cols = process_epochs(r.rts, r.attitude, dataclasses.replace(po, epoch_source="measured"))
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
    t = np.asarray(cols["t"], float)
    ok = (np.asarray(cols["valid"]) > 0.5) & np.isfinite(p).all(axis=1)
    err = np.full(len(t), math.nan)
    H = sim.helmert.transform()
    idx = np.flatnonzero(ok)
    err[idx] = np.linalg.norm(p[idx] - interpolate_truth(sim.truth.t_s, sim.truth.p_poi_n_m,
                                                         t[idx]), axis=1)
    var = poi_variance_m2(cols, ok, float(H.scale), H.R, nominal)
    return {"t": t, "ok": ok, "err": err, "z": err / np.sqrt(var), "counters": r.counters,
            "nis": r.rts_columns["eskf_nis"][r.rts_columns["eskf_accepted"] == 1.0]}


def floor_ok(sim: SimResult) -> np.ndarray:
    """Epochs where the floor (true attitude) is valid and the row is not an outlier."""
    po = pipeline_options(parse_config(sim.config))
    truth = AttitudeSeries.from_matrices(sim.truth.t_s, sim.truth.R_body_to_nav)
    cols = process_epochs(sim.rts, truth, po)
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
    ok = (np.asarray(cols["valid"]) > 0.5) & np.isfinite(p).all(axis=1)
    if sim.rts_outlier is not None:
        ok &= ~sim.rts_outlier
    return ok


def moved_job(job: tuple[int, str, float]) -> dict[str, Any]:
    """One moved-tip run, the option off and on."""
    seed, motion, d = job
    sim = simulate("pole", seed, motion=motion, duration_s=90.0, tip_moves=(tip_move(d),))
    row: dict[str, Any] = {"seed": seed, "motion": motion, "d": d}
    for reseed in (False, True):
        v = run_variant(sim, reseed)
        t, ok = v["t"], v["ok"]
        after, late = ok & (t >= T_MOVE_S), ok & (t > T_MOVE_S + 20.0)
        back = t[ok & (t > T_MOVE_S + tip_move(d)[1])]
        row[reseed] = {
            "reseeds": v["counters"]["pole_reseeds"],
            "late_mm": 1000.0 * float(np.sqrt(np.mean(v["err"][late] ** 2)))
            if late.any() else math.nan,
            "max_z": float(np.max(v["z"][after])) if after.any() else math.nan,
            "n_over_3": int(np.sum(v["z"][after] > 3.0)),
            "back_s": float(back[0] - T_MOVE_S) if back.size else math.nan}
    return row


def tuning_job(job: tuple[str, int, dict[str, Any], str, bool]) -> dict[str, Any]:
    """One tuning-set pole run (heldout.py's draws), the option off and on."""
    _scenario, seed, params, label, mount_states = job
    sim = simulate("pole", seed, **{k: v for k, v in params.items() if not k.startswith("_")})
    fl = floor_ok(sim)
    row: dict[str, Any] = {"seed": seed, "label": label}
    for reseed in (False, True):
        v = run_variant(sim, reseed, mount_states)
        use = v["ok"] & fl
        row[reseed] = {"reseeds": v["counters"]["pole_reseeds"], "n": int(use.sum()),
                       "mm": 1000.0 * float(np.sqrt(np.mean(v["err"][use] ** 2)))
                       if use.any() else math.nan,
                       "rejected": v["counters"]["rts_rejected_nis"]}
    return row


def main() -> int:
    """Print the moved-tip and the tuning-set tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pole", type=int, default=12, help="tuning-set pole runs (12)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    ap.add_argument("--no-tuning", action="store_true")
    ap.add_argument("--set", choices=("tuning", "heldout"), default="tuning",
                    help="which pole set of heldout.py for the no-move table (tuning)")
    ap.add_argument("--no-moves", action="store_true")
    ap.add_argument("--no-mount-states", action="store_true",
                    help="tuning set: the ESKF without its mount states, so a crooked IMU "
                         "makes it inconsistent (long runs of rejections, forced updates)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        if not args.no_moves:
            print("== moved tip (walked at t = 45 s): pole_reseed off | on ==")
            print(f"{'run':<22}{'reseeds':>8}{'late mm':>9}{'max e/σ':>8}{'>3σ':>5}"
                  f"{'back s':>7} |{'reseeds':>8}{'late mm':>9}{'max e/σ':>8}{'>3σ':>5}"
                  f"{'back s':>7}")
            jobs = [(s, m, d) for s, m in MOVES for d in DISTANCES_M]
            for row in pool.map(moved_job, jobs):
                cells = "".join(
                    f"{row[v]['reseeds']:>8}{row[v]['late_mm']:>9.2f}{row[v]['max_z']:>8.2f}"
                    f"{row[v]['n_over_3']:>5}{row[v]['back_s']:>7.1f}"
                    + (" |" if not v else "") for v in (False, True))
                print(f"s{row['seed']:<3} {row['motion']:<10} {row['d']:3.0f} m" + cells,
                      flush=True)
        if not args.no_tuning:
            try:  # run as a script (benchmarks/ on sys.path) or imported from the repository
                from heldout import make_jobs
            except ImportError:  # pragma: no cover
                from benchmarks.heldout import make_jobs
            print(f"\n== {args.set} set (no tip moves): eskf RMSE mm, pole_reseed off | on"
                  + (", ESKF without mount states ==" if args.no_mount_states else " =="))
            print(f"{'run':<58}{'off':>7}{'on':>7}{'reseeds':>8}{'n off':>6}{'n on':>6}"
                  f"{'rej':>5}")
            worse = 0
            jobs_t = [(*j, not args.no_mount_states) for j in make_jobs(args.set, args.pole, 0)]
            for row in pool.map(tuning_job, jobs_t):
                a, b = row[False], row[True]
                worse += int(b["mm"] > a["mm"] + 0.005)
                print(f"s{row['seed']:<4} {row['label']:<52}{a['mm']:>7.3f}{b['mm']:>7.3f}"
                      f"{b['reseeds']:>8}{a['n']:>6}{b['n']:>6}{b['rejected']:>5}", flush=True)
            print(f"runs worse by more than 0.005 mm with the option on: {worse}")
    print(f"\n({time.perf_counter() - t0:.1f} s with {args.jobs} jobs)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
