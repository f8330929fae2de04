"""Estimators on data they were not tuned on: a tuning set and a held-out set of simulated runs.

Every run's scenario parameters are *drawn* (motion, twist, tilt, IMU error preset, RTS noise,
rate, latency, dropouts, outliers, distance) from a fixed generator, so the spread is wider
than any single default:

- **tuning set**: seeds 0, 1, … with draws from ``np.random.default_rng(TUNING_DRAW_SEED)``.
  Anyone tuning the estimator (process noise, gates, options) may look at these figures only.
- **held-out set**: seeds 1000, 1001, … with draws from
  ``np.random.default_rng(HELDOUT_DRAW_SEED)``.
  Never used for tuning; it is what the targets are judged on.

Per pole run (RMSE_3D of the POI in mm, on the epochs where the ESKF and the floor are valid
and the RTS row is not a simulated outlier; a peer on those of them where it is valid too;
``nan`` = never valid, e.g. a run whose idle calibration never completes): ``eskf`` (C core,
heading found automatically, attitude at its corrected epoch through the pipeline), ``floor``
(the true attitude: only the RTS noise left), ``eskf/floor``, ``fusion`` (x-io Fusion AHRS,
PyPI ``imufusion``, given the true initial yaw; it has no tip constraint, so it goes through
the same pipeline as the others), ``acf`` (the paper's ACF slerped at the epoch), the mean NIS
of the accepted RTS innovations (3 for a consistent filter), and the outliers rejected out of
those simulated. Tractor runs are scored at 5 and 20 Hz RTS. Targets printed at the end: pole
eskf ≤ 1.5 × floor on every run, median ≤ 1.2 ×, eskf ≤ fusion on every run; tractor ≤ 5 mm on
every run.

The ESKF is given the instrument's data-sheet class (1 mm + 1.5 ppm, 1″ or 2 mm + 2 ppm, 2″),
as a user would configure it, never the drawn truth.

Also printed: NEES, the scalar normalised error of the reported POI (:func:`poi_nees`; 1 for a
consistent filter).

Tractor only: ``--calibrated`` configures the ESKF with the two-way installation calibration
of a simulated installation session of the run's own IMU (docs/eskf.md, Installation);
``--oracle-mount`` gives it the simulator's drawn mount instead (an ORACLE, to see what a
perfect calibration would leave; never a reported accuracy).

Usage: ``python benchmarks/heldout.py [--pole 12] [--tractor 3] [--jobs 2] [--set both]
[--no-mount] [--vehicle-mount MM] [--level-roll] [--ablate] [--tractor-only]
[--calibrated [full|parks]] [--oracle-mount]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from prism_ecu.assembly import make_estimator, pipeline_options
from prism_ecu.config.model import parse_config
from prism_ecu.fusion.attitude import AttitudeSeries, run_estimator
from prism_ecu.fusion.eskf.options import (
    ARCSEC_RAD,
    EskfOptions,
    RtsNoiseModel,
    ValidityThresholds,
)
from prism_ecu.fusion.eskf.run import run_eskf
from prism_ecu.fusion.mount_calibration import (
    MountCalibration,
    gyro_tilt_from_turn,
    park_from_samples,
    two_way_mount,
)
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.fusion.rotation import euler_zyx_from_R
from prism_ecu.fusion.samples import ImuSamples
from prism_ecu.native.eskf import run_eskf_c
from prism_ecu.offline.accuracy import interpolate_truth, poi_variance_m2
from prism_ecu.sim import simulate
from prism_ecu.sim.imu_model import PESSIMISTIC, SCH16T_DATASHEET
from prism_ecu.sim.installation import simulate_installation
from prism_ecu.sim.rts_model import RTS_1MM_1P5PPM, RTS_2MM_2PPM
from prism_ecu.sim.run import SimResult

try:  # run as a script (benchmarks/ on sys.path) or imported from the repository root
    from estimators import fusion_series
except ImportError:  # pragma: no cover
    from benchmarks.estimators import fusion_series

TUNING_DRAW_SEED = 20261218
HELDOUT_DRAW_SEED = 77001357
HELDOUT_FIRST_SEED = 1000
POLE_MOTIONS = ("axes", "diagonal", "circling", "mixed", "rocking", "wander", "pumping",
                "pauses", "walkaround", "person")
COLUMNS = ("eskf", "floor", "fusion", "acf")

Job = tuple[str, int, dict[str, Any], str]


def draw_params(rng: np.random.Generator, scenario: str) -> tuple[dict[str, Any], str]:
    """One run's scenario parameters and a short label, drawn from ``rng``."""
    imu_name = "pess" if rng.random() < 0.4 else "sch16t"
    rts_name = "2mm2ppm" if rng.random() < 0.5 else "1mm1.5ppm"
    base = RTS_2MM_2PPM if rts_name == "2mm2ppm" else RTS_1MM_1P5PPM
    events = rng.random() < 0.6
    rts = base.__class__(
        distance_sigma_m=base.distance_sigma_m, distance_sigma_ppm=base.distance_sigma_ppm,
        angle_sigma_arcsec=float(rng.uniform(0.5, 2.0)),
        dropouts_per_min=float(rng.uniform(0.5, 3.0)) if events else 0.0,
        reflection_probability=float(rng.uniform(0.002, 0.01)) if events else 0.0,
        wrong_prism_probability=float(rng.uniform(0.1, 0.4)) if events else 0.0)
    latency = float(rng.uniform(0.020, 0.060))
    p: dict[str, Any] = {
        "imu_errors": PESSIMISTIC if imu_name == "pess" else SCH16T_DATASHEET,
        "rts_errors": rts, "latency_s": latency,
        "latency_jitter_s": float(rng.uniform(0.0, min(0.015, latency)))}
    label = f"{imu_name:<6} {rts_name:<9} {rts.angle_sigma_arcsec:3.1f}″"
    if scenario == "pole":
        p.update(motion=str(rng.choice(POLE_MOTIONS)), twist_deg=float(rng.uniform(0.0, 10.0)),
                 max_tilt_deg=float(rng.uniform(30.0, 60.0)),
                 rts_rate_hz=float(rng.choice([5.0, 10.0, 20.0])),
                 rts_distance_m=float(rng.uniform(5.0, 60.0)))
        label = f"{p['motion']:<10} tw{p['twist_deg']:4.1f} {p['rts_rate_hz']:4.0f}Hz " + label
    else:
        label = label + " (rate set by the job)"
    return p, label


ABLATIONS: dict[str, dict[str, Any]] = {
    "none": {},
    "mount": {"mount_misalignment_deg": 0.0},
    "gyro scale": {"gyro_scale_factor": 0.0},
    "gyro cross-axis": {"gyro_misalignment_deg": 0.0},
    "accel scale+cross": {"accel_scale_factor": 0.0, "accel_misalignment_deg": 0.0},
    "g-sensitivity": {"gyro_g_sensitivity_dps_per_g": 0.0},
    "temperature": {"temperature_ramp_k": 0.0},
    "gyro bias instab.": {"gyro_bias_instability_dph": 0.0},
    # > 0 keeps the Gauss–Markov draw, so the later draws (G, mount) stay the same
    "accel bias instab.": {"accel_bias_instability_m_s2": 1e-30},
    "turn-on biases": {"gyro_turn_on_bias_dps": 0.0, "accel_bias_m_s2": 0.0},
    "white noise": {"gyro_noise_density_dps_rthz": 0.0, "accel_noise_density_m_s2_rthz": 0.0},
}
"""IMU error terms switched off one at a time (``--ablate``). Every value only scales a draw
(a σ of zero still consumes its random numbers), so all other errors of a run stay the same."""


def make_jobs(which: str, n_pole: int, n_tractor: int, no_mount: bool = False,
              ablate: str = "none", vehicle_mount_poi_sigma_m: float | None = None,
              level_roll: bool = False, oracle_mount: bool = False,
              tractor_only: bool = False, calibrated: str = "") -> list[Job]:
    """The runs of the tuning or held-out set (deterministic: fixed draw generators).

    ``no_mount`` sets the IMU mounting misalignment to zero and changes nothing else (it is
    the last draw of the wider IMU errors), to show how much of a gap it explains; ``ablate``
    switches off one of the :data:`ABLATIONS` the same way. Tractor runs only:
    ``vehicle_mount_poi_sigma_m`` runs the ESKF with ``vehicle_mount_states`` and that POI-σ
    validity limit; ``level_roll`` zeroes the roll of the drawn mount (a levelled installation:
    the one component no vehicle measurement observes), every other draw unchanged;
    ``oracle_mount`` gives the ESKF the drawn mount (:func:`oracle_imu`, an oracle);
    ``tractor_only`` draws the pole runs (same tractor seeds and draws) but does not run them;
    ``calibrated`` ("full" or "parks") configures the tractor ESKF with the two-way calibration
    of a simulated installation session (:func:`calibrate`; "parks": without the gyro tilt).
    """
    rng = np.random.default_rng(TUNING_DRAW_SEED if which == "tuning" else HELDOUT_DRAW_SEED)
    first = 0 if which == "tuning" else HELDOUT_FIRST_SEED
    jobs: list[Job] = []
    def draw(scenario: str) -> tuple[dict[str, Any], str]:
        p, label = draw_params(rng, scenario)
        if no_mount:
            p["imu_errors"] = dataclasses.replace(p["imu_errors"], mount_misalignment_deg=0.0)
        if ABLATIONS[ablate]:
            p["imu_errors"] = dataclasses.replace(p["imu_errors"], **ABLATIONS[ablate])
        return p, label

    for k in range(n_pole):
        p, label = draw("pole")
        if not tractor_only:
            jobs.append(("pole", first + k, p, label))
    for k in range(n_tractor):
        p, label = draw("tractor")
        if level_roll:
            p["imu_errors"] = dataclasses.replace(p["imu_errors"],
                                                  mount_axis_scale=(0.0, 1.0, 1.0))
        if oracle_mount:
            p["_oracle_mount"] = True
        if calibrated:
            p["_calibrated"] = calibrated
        if vehicle_mount_poi_sigma_m is not None:
            p["_eskf"] = {"vehicle_mount_states": True, "validity": ValidityThresholds(
                poi_sigma_m=vehicle_mount_poi_sigma_m)}
        for rate in (5.0, 20.0):
            q = {**p, "rts_rate_hz": rate}
            jobs.append(("tractor", first + n_pole + k, q, label.replace(
                "(rate set by the job)", f"{rate:.0f} Hz")))
    return jobs


def _poi(cols: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
    ok = (cols["valid"] > 0.5) & np.isfinite(p).all(axis=1)
    return p, np.asarray(cols["t"], float), ok


BACKEND = {"name": "c"}
"""``--backend python`` runs the Python reference instead of the C core (same maths)."""


def oracle_imu(sim: SimResult) -> ImuSamples:
    """ORACLE (benchmark only, never a reported accuracy): the IMU samples turned back into the
    configured axes with the simulator's drawn mount, ``v_cfg = R_mount·v_imu`` — what an exact
    installation calibration would give the filter."""
    Rm = sim.imu_errors.R_mount if sim.imu_errors is not None else None
    if Rm is None:
        return sim.imu
    return ImuSamples(sim.imu.t_s, sim.imu.gyro_rad_s @ Rm.T, sim.imu.accel_m_s2 @ Rm.T)


def score(sim: SimResult, backend: str = "c", oracle_mount: bool = False,
          **eskf_options: Any) -> dict[str, Any]:
    """RMSE per column, NIS mean and outlier counts for one simulated run (``oracle_mount``:
    the ESKF gets :func:`oracle_imu`)."""
    config = parse_config(sim.config)
    acf_config = parse_config({**sim.config, "attitude": {**sim.config["attitude"],
                                                          "estimator": "acf"}})
    po: PipelineOptions = pipeline_options(config)
    mode = "pole" if sim.scenario == "pole" else "vehicle"
    # the ESKF is told the instrument's data-sheet class (not the drawn angle noise)
    rts = sim.params["rts_errors"]
    nominal = RtsNoiseModel(rts.distance_sigma_m, rts.distance_sigma_ppm,
                            (2.0 if rts.distance_sigma_m >= 2e-3 else 1.0) * ARCSEC_RAD)
    run = run_eskf_c if backend == "c" else run_eskf
    eskf = run(oracle_imu(sim) if oracle_mount else sim.imu, sim.rts, po,
               EskfOptions(mode=mode, rts_noise=nominal, **eskf_options))
    truth = AttitudeSeries.from_matrices(sim.truth.t_s, sim.truth.R_body_to_nav)
    measured = dataclasses.replace(po, epoch_source="measured")
    variants = {
        "eskf": process_epochs(eskf.rts, eskf.attitude, measured),
        "floor": process_epochs(sim.rts, truth, po),
        "fusion": process_epochs(sim.rts, fusion_series(sim.imu, config), po),
        "acf": process_epochs(sim.rts, run_estimator(make_estimator(acf_config), sim.imu), po),
    }
    scored = {k: _poi(v) for k, v in variants.items()}
    outlier = (sim.rts_outlier if sim.rts_outlier is not None
               else np.zeros(len(sim.rts.t_s), bool))
    # scored where the ESKF and the floor are valid; a peer is scored on those of its valid
    # epochs (NaN = never valid there)
    common = scored["eskf"][2] & scored["floor"][2] & ~outlier
    rmse = {}
    for k, (p, t, ok) in scored.items():
        use = common & ok
        if not use.any():
            rmse[k] = math.nan
            continue
        true = interpolate_truth(sim.truth.t_s, sim.truth.p_poi_n_m, t[use])
        rmse[k] = 1000.0 * float(np.sqrt(np.mean(np.sum((p[use] - true) ** 2, axis=1))))
    accepted = eskf.rts_columns["eskf_accepted"] == 1.0
    nis = eskf.rts_columns["eskf_nis"][accepted & ~outlier]
    return {"rmse": rmse, "n": int(common.sum()),
            "nis": float(np.mean(nis)) if nis.size else math.nan,
            "nees": poi_nees(sim, variants["eskf"], common & scored["eskf"][2], nominal),
            "outliers": int(outlier.sum()), "rejected": int((outlier & ~accepted).sum()),
            "good_rejected": int(eskf.counters.get("rts_rejected_nis", 0))
            - int((outlier & ~accepted).sum()),
            "body": body_errors(sim, variants["eskf"], common & scored["eskf"][2])}


def body_errors(sim: SimResult, cols: dict[str, np.ndarray], use: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Mean error of the reported POI in the true body axes (m) and what the drawn IMU mount
    alone predicts, ``μ × ΔL`` (μ its rotation vector, ΔL the prism → POI lever): the POI
    uses the IMU's attitude, ``R_body·Exp(μ)``, where the configured axes were meant."""
    mu = np.zeros(3)
    Rm = sim.imu_errors.R_mount if sim.imu_errors is not None else None
    if Rm is not None:
        mu = 0.5 * np.array([Rm[2, 1] - Rm[1, 2], Rm[0, 2] - Rm[2, 0], Rm[1, 0] - Rm[0, 1]])
    dL = np.asarray(sim.lever_arm_imu_to_poi_m) - np.asarray(sim.lever_arm_imu_to_prism_m)
    if not use.any():
        return np.full(3, math.nan), np.cross(mu, dL)
    t = np.asarray(cols["t"], float)[use]
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])[use]
    e_n = p - interpolate_truth(sim.truth.t_s, sim.truth.p_poi_n_m, t)
    k = np.clip(np.searchsorted(sim.truth.t_s, t), 0, len(sim.truth.t_s) - 1)
    e_b = np.einsum("nji,nj->ni", sim.truth.R_body_to_nav[k], e_n)
    return e_b.mean(axis=0), np.cross(mu, dL)


def poi_nees(sim: SimResult, cols: dict[str, np.ndarray], use: np.ndarray,
             nominal: RtsNoiseModel) -> float:
    """Scalar NEES of the reported POI: mean of ‖e‖² / (σ²_att + tr Σ_RTS) over ``use``.

    ``σ_att`` is the filter's POI σ from its attitude covariance (mount included), ``Σ_RTS`` the
    polar covariance of that epoch's point under the noise model the filter was given; 1 for a
    consistent filter, ≫ 1 when it is overconfident (the truth is what the simulator knows).
    """
    if not use.any():
        return math.nan
    t = np.asarray(cols["t"], float)[use]
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])[use]
    e2 = np.sum((p - interpolate_truth(sim.truth.t_s, sim.truth.p_poi_n_m, t)) ** 2, axis=1)
    var = poi_variance_m2(cols, use, float(sim.helmert.scale), sim.helmert.transform().R,
                          nominal)[use]
    return float(np.mean(e2 / var))


CALIBRATION_SEED = 500_000
"""The installation session of run ``seed`` has its own noise seed ``CALIBRATION_SEED + seed``."""


def calibrate(sim: SimResult, seed: int, gyro_tilt: bool = True) -> MountCalibration:
    """The two-way mount calibration from a simulated installation session of this run's IMU
    (same error draw, its own noise; :mod:`prism_ecu.sim.installation`): what a field engineer
    would configure, its own error included; ``gyro_tilt``: also the gyro's z axis from the
    turn (else the gyro triad is taken as aligned with the accelerometer's)."""
    assert sim.imu_errors is not None
    session = simulate_installation(sim.imu_errors, CALIBRATION_SEED + seed)
    first = park_from_samples(session.first.t_s, session.first.gyro_rad_s,
                              session.first.accel_m_s2, 0.0, session.position_first_n_m)
    second = park_from_samples(session.second.t_s, session.second.gyro_rad_s,
                               session.second.accel_m_s2, session.heading_difference_rad,
                               session.position_second_n_m)
    cal = two_way_mount(first, second)
    if not gyro_tilt:
        return cal
    bias = session.first.gyro_rad_s.mean(axis=0)
    return gyro_tilt_from_turn(session.turn.t_s, session.turn.gyro_rad_s, bias, cal)


def mount_rpy(sim: SimResult) -> tuple[float, float, float]:
    """The drawn mount as ZYX (roll, pitch, yaw), rad (zero without one)."""
    Rm = sim.imu_errors.R_mount if sim.imu_errors is not None else None
    if Rm is None:
        return (0.0, 0.0, 0.0)
    r, p, y = (float(v) for v in euler_zyx_from_R(Rm))
    return (r, p, y)


def run_job(job: Job) -> dict[str, Any]:
    """Simulate and score one job."""
    scenario, seed, params, label = job
    t0 = time.perf_counter()
    params = dict(params)
    backend = params.pop("_backend", "c")
    opts = params.pop("_eskf", {})
    oracle = params.pop("_oracle_mount", False)
    calibrated = params.pop("_calibrated", False)
    sim = simulate(scenario, seed, **params)  # type: ignore[arg-type]
    cal = None
    if calibrated:
        cal = calibrate(sim, seed, gyro_tilt=calibrated == "full")
        opts = {**opts, "vehicle_mount_rpy_rad": (cal.roll_rad, cal.pitch_rad, 0.0),
                "vehicle_gyro_tilt_rad": cal.gyro_tilt_rad}
    row = score(sim, backend, oracle, **opts)
    if cal is not None:
        row["calibration"] = (cal, mount_rpy(sim))
    return {**row, "scenario": scenario, "seed": seed, "label": label,
            "seconds": time.perf_counter() - t0}


def report(name: str, rows: list[dict[str, Any]]) -> list[str]:
    """Print one set's table and verdicts; returns the names of the misses."""
    print(f"\n== {name} set ==")
    head = (f"{'run':<48}" + "".join(f"{c:>8}" for c in COLUMNS)
            + f"{'e/flr':>7}{'NIS':>6}{'NEES':>7}{'out rej':>9}{'n':>5}  verdict")
    print(head)
    print("-" * len(head))
    misses: list[str] = []
    ratios = []
    for row in rows:
        r = row["rmse"]
        ratio = r["eskf"] / r["floor"]
        tag = f"{row['scenario'][:4]} s{row['seed']:<4} {row['label']}"
        if row["scenario"] == "pole":
            ratios.append(ratio)
            ok = ratio <= 1.5 and not r["eskf"] > r["fusion"]  # NaN fusion: never valid
        else:
            ok = r["eskf"] <= 5.0
        if not ok:
            misses.append(tag.split()[1] + ("" if row["scenario"] == "pole"
                                              else " " + row["label"].split()[-2]))
        print(f"{tag:<48}" + "".join(f"{r[c]:>8.2f}" for c in COLUMNS)
              + f"{ratio:>7.2f}{row['nis']:>6.2f}{row['nees']:>7.2f}"
              f"{row['rejected']:>4}/{row['outliers']:<4}"
              f"{row['n']:>5}  {'ok' if ok else 'MISS'}")
    trac = [row for row in rows if row["scenario"] != "pole"]
    if trac:
        print("tractor POI error, mean in the true body axes (fwd, left, up) mm; "
              "drawn mount μ × ΔL predicts:")
        for row in trac:
            mean, pred = row["body"]
            print(f"  s{row['seed']:<5} {row['label']:<32} "
                  + " ".join(f"{1000 * v:6.1f}" for v in mean) + "   predicted "
                  + " ".join(f"{1000 * v:6.1f}" for v in pred))
    cal_rows = [row for row in trac if "calibration" in row]
    if cal_rows:
        print("two-way calibration (deg): calibrated roll, pitch / drawn mount roll, pitch / "
              "terrain roll, pitch / heading change / σ / gyro tilt roll, pitch")
        for row in cal_rows[::2]:
            cal, true = row["calibration"]
            print(f"  s{row['seed']:<5} {math.degrees(cal.roll_rad):7.3f} "
                  f"{math.degrees(cal.pitch_rad):7.3f} / {math.degrees(true[0]):7.3f} "
                  f"{math.degrees(true[1]):7.3f} / {math.degrees(cal.terrain_roll_rad):6.2f} "
                  f"{math.degrees(cal.terrain_pitch_rad):6.2f} / "
                  f"{math.degrees(cal.heading_difference_rad):7.1f} / "
                  f"{math.degrees(cal.tilt_sigma_rad):.4f} / "
                  f"{math.degrees(cal.gyro_tilt_rad[0]):6.3f} "
                  f"{math.degrees(cal.gyro_tilt_rad[1]):6.3f}")
    if ratios:
        print(f"pole eskf/floor: median {np.median(ratios):.2f} (target ≤ 1.2), "
              f"max {np.max(ratios):.2f} (target ≤ 1.5)")
    print(f"{len(rows) - len(misses)}/{len(rows)} runs meet their row targets"
          + (f"; misses: {', '.join(misses)}" if misses else ""))
    return misses


def ablation_table(pool: ProcessPoolExecutor, which: str, n_pole: int, n_tractor: int) -> None:
    """Each IMU error term off in turn: pole eskf/floor per run and tractor RMS (mm)."""
    print(f"\n== {which} set: one IMU error term off at a time ==")
    base = make_jobs(which, n_pole, n_tractor)
    tags = [("p" if j[0] == "pole" else "t") + str(j[1]) + ("" if j[0] == "pole" else
            "/" + str(int(j[2]["rts_rate_hz"]))) + ("*" if j[3].find("pess") >= 0 else "")
            for j in base]
    print(f"{'term off':<20}{'med':>6}{'max':>6}" + "".join(f"{t:>8}" for t in tags))
    print("(pole columns: eskf/floor; tractor columns: eskf mm; * = PESSIMISTIC IMU)")
    for name in ABLATIONS:
        rows = list(pool.map(run_job, make_jobs(which, n_pole, n_tractor, ablate=name)))
        vals = [r["rmse"]["eskf"] / r["rmse"]["floor"] if r["scenario"] == "pole"
                else r["rmse"]["eskf"] for r in rows]
        pole = [v for v, r in zip(vals, rows, strict=True) if r["scenario"] == "pole"]
        print(f"{name:<20}{np.median(pole):>6.2f}{np.max(pole):>6.2f}"
              + "".join(f"{v:>8.2f}" for v in vals), flush=True)


def main() -> int:
    """Run the chosen sets and print their tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pole", type=int, default=12, help="pole runs per set (12)")
    ap.add_argument("--tractor", type=int, default=3,
                    help="tractor runs per set, each at 5 and 20 Hz (3)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (2)")
    ap.add_argument("--set", choices=("tuning", "heldout", "both"), default="both")
    ap.add_argument("--no-mount", action="store_true",
                    help="same runs with the IMU mounting misalignment set to zero")
    ap.add_argument("--vehicle-mount", type=float, metavar="MM", default=None,
                    help="tractor: ESKF with the mount's pitch/yaw states and this POI-σ "
                         "validity limit in mm (default: neither)")
    ap.add_argument("--level-roll", action="store_true",
                    help="tractor: the drawn IMU mount with its roll set to zero")
    ap.add_argument("--tractor-only", action="store_true",
                    help="the same tractor runs without the pole runs")
    ap.add_argument("--calibrated", nargs="?", const="full", default="",
                    choices=("full", "parks"),
                    help="tractor: the ESKF configured with the two-way mount calibration of a "
                         "simulated installation session (same IMU draw, own noise); 'parks': "
                         "the accelerometer's mount only, no gyro tilt from the turn")
    ap.add_argument("--oracle-mount", action="store_true",
                    help="tractor, ORACLE (never a reported accuracy): the ESKF is given the "
                         "simulator's drawn IMU mount")
    ap.add_argument("--ablate", action="store_true",
                    help="instead of the tables: each IMU error term off in turn (tuning set "
                         "unless --set heldout)")
    args = ap.parse_args()
    if args.ablate:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            ablation_table(pool, "heldout" if args.set == "heldout" else "tuning",
                           args.pole, args.tractor)
        return 0
    sets = ("tuning", "heldout") if args.set == "both" else (args.set,)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for name in sets:
            jobs = make_jobs(name, args.pole, args.tractor, args.no_mount,
                             vehicle_mount_poi_sigma_m=(None if args.vehicle_mount is None
                                                        else 1e-3 * args.vehicle_mount),
                             level_roll=args.level_roll, oracle_mount=args.oracle_mount,
                             tractor_only=args.tractor_only, calibrated=args.calibrated)
            rows = list(pool.map(run_job, jobs))
            notes = [n for n, on in (
                ("no IMU mounting misalignment", args.no_mount),
                (f"tractor: vehicle mount states, POI σ limit {args.vehicle_mount} mm",
                 args.vehicle_mount is not None),
                ("tractor: mount roll levelled", args.level_roll),
                ("tractor: ORACLE drawn mount given", args.oracle_mount),
                (f"tractor: two-way calibrated mount ({args.calibrated})",
                 bool(args.calibrated))) if on]
            report(name + (f" ({'; '.join(notes)})" if notes else ""), rows)
    print(f"\n({time.perf_counter() - t0:.1f} s with {args.jobs} jobs; RMSE_3D in mm on the "
          "common valid non-outlier epochs; out rej = simulated outliers the ESKF rejected)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
