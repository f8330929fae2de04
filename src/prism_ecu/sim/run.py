"""Entry points of the simulator: :func:`simulate` a scenario, :func:`write_outputs` to disk.

Randomness is split into independent streams (trajectory, geometry, IMU errors, IMU noise,
RTS) from ``np.random.SeedSequence(seed)``, so for a given seed the truth is identical with and
without ``ideal`` and sensor settings never change the motion.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.samples import ImuSamples, RtsObservations
from prism_ecu.io.csv_files import write_columns, write_imu_csv, write_rts_csv
from prism_ecu.io.toml_write import dump_toml
from prism_ecu.sim import pole, tractor
from prism_ecu.sim.imu_model import (
    ImuErrorModel,
    ImuErrors,
    corrupt_imu,
    draw_imu_errors,
    ideal_imu,
)
from prism_ecu.sim.rts_model import RtsErrorModel, draw_rts_events, rts_epochs, simulate_rts
from prism_ecu.sim.trajectory import Trajectory
from prism_ecu.sim.truth import Truth, truth_at

Array = NDArray[np.float64]
Scenario = Literal["pole", "tractor"]

COMMON_DEFAULTS: dict[str, Any] = {
    "idle_s": 14.0, "end_still_s": 3.0, "imu_rate_hz": 100.0, "imu_time_offset_s": 0.004,
    "rts_rate_hz": 5.0, "latency_s": 0.030, "latency_jitter_s": 0.010, "g_m_s2": 9.80665,
    "imu_errors": ImuErrorModel(), "rts_errors": RtsErrorModel(),
}
DEFAULTS: dict[str, dict[str, Any]] = {
    "pole": {**COMMON_DEFAULTS, "duration_s": 90.0, "motion": "mixed", "twist_deg": 2.0,
             "max_tilt_deg": 60.0, "max_tilt_rate_deg_s": 55.0, "poi_n_m": None,
             "rts_distance_m": 10.0, "instrument_height_m": 1.5, "tip_moves": (),
             "lever_arm_imu_to_prism_m": pole.LEVER_ARM_IMU_TO_PRISM_M,
             "lever_arm_imu_to_poi_m": pole.LEVER_ARM_IMU_TO_POI_M},
    "tractor": {**COMMON_DEFAULTS, "duration_s": 160.0, "passes": 4, "speed_mps": None,
                "turn_speed_mps": None, "turn_radius_m": None, "max_accel_m_s2": 0.7,
                "standoff_m": None, "instrument_height_m": 1.6,
                "lever_arm_imu_to_prism_m": tractor.LEVER_ARM_IMU_TO_PRISM_M,
                "lever_arm_imu_to_poi_m": tractor.LEVER_ARM_IMU_TO_POI_M},
}
"""Every accepted keyword of :func:`simulate` per scenario, with its default."""


@dataclass(frozen=True)
class HelmertParams:
    """RTS → N similarity ``P_N = s·R·P_RTS + t``, EPSG position-vector angles (docs/frames.md)."""

    scale: float
    rotation_rad: Array
    translation_m: Array

    def transform(self) -> Helmert:
        """The :class:`~prism_ecu.fusion.helmert.Helmert` of these parameters."""
        return Helmert.from_parameters(self.scale, self.rotation_rad, self.translation_m,
                                       convention="position_vector")


@dataclass(frozen=True, eq=False)
class SimResult:
    """A simulated run: sensor streams, exact truth, and the configuration to process it."""

    scenario: str
    seed: int
    imu: ImuSamples
    rts: RtsObservations
    """``t_s`` true measurement epochs (IMU clock), ``t_arrival_s`` receive times."""
    truth: Truth
    """Truth at the IMU sample times."""
    truth_at_rts: Truth
    """Exact truth at the RTS measurement epochs (evaluated, not interpolated)."""
    lever_arm_imu_to_prism_m: Array
    lever_arm_imu_to_poi_m: Array
    helmert: HelmertParams
    initial_yaw_rad: float
    """Truth ZYX yaw at the end of the idle phase."""
    config: dict[str, dict[str, object]]
    trajectory: Trajectory
    """The analytic truth motion, to evaluate truth at any other times."""
    ideal: bool = False
    params: dict[str, Any] = field(default_factory=dict)
    """All scenario parameters as used (defaults filled in)."""
    imu_errors: ImuErrors | None = None
    """The IMU error realisation (None when ideal)."""
    rts_outlier: NDArray[np.bool_] | None = None
    """Per RTS row: a simulated outlier (reflection, wrong prism); None when none were drawn."""

    @property
    def still_tail_s(self) -> float:
        """Seconds the run ends standing still (``end_still_s``): a source may repeat them."""
        return float(self.params.get("end_still_s", 0.0))


def _resolve(scenario: str, params: dict[str, Any]) -> dict[str, Any]:
    if scenario not in DEFAULTS:
        raise ValueError(f"unknown scenario {scenario!r}; known: {', '.join(DEFAULTS)}")
    unknown = sorted(set(params) - set(DEFAULTS[scenario]))
    if unknown:
        raise ValueError(f"simulate({scenario!r}): unknown parameter(s) {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(DEFAULTS[scenario]))}")
    p = {**DEFAULTS[scenario], **params}
    if not 5.0 <= float(p["rts_rate_hz"]) <= 20.0:
        raise ValueError(f"rts_rate_hz must be within [5, 20], got {p['rts_rate_hz']}")
    if float(p["idle_s"]) < 12.0:
        raise ValueError(f"idle_s must be ≥ 12 s (gyro bias calibration), got {p['idle_s']}")
    for key in ("latency_s", "latency_jitter_s", "end_still_s"):
        if float(p[key]) < 0.0:
            raise ValueError(f"{key} must be ≥ 0, got {p[key]}")
    if float(p["latency_jitter_s"]) > float(p["latency_s"]):
        raise ValueError("latency_jitter_s must not exceed latency_s (arrival before epoch)")
    return p


def _pole(rng: np.random.Generator, geo: np.random.Generator, p: dict[str, Any]
          ) -> tuple[Trajectory, HelmertParams]:
    if p["poi_n_m"] is None:  # N = RTS frame: instrument at the origin, POI on the ground
        beta = geo.uniform(-np.pi, np.pi)
        d = float(p["rts_distance_m"])
        poi = np.array([d * np.cos(beta), d * np.sin(beta), -float(p["instrument_height_m"])])
    else:
        poi = np.asarray(p["poi_n_m"], dtype=float)
    traj = pole.make_pole(rng, motion=p["motion"], duration_s=float(p["duration_s"]),
                          idle_s=float(p["idle_s"]), end_still_s=float(p["end_still_s"]),
                          twist_deg=float(p["twist_deg"]), max_tilt_deg=float(p["max_tilt_deg"]),
                          max_tilt_rate_deg_s=float(p["max_tilt_rate_deg_s"]), poi_n_m=poi,
                          tip_moves=tuple(tuple(m) for m in p["tip_moves"]))
    return traj, HelmertParams(1.0, np.zeros(3), np.zeros(3))


def _tractor(rng: np.random.Generator, geo: np.random.Generator, p: dict[str, Any]
             ) -> tuple[Trajectory, HelmertParams]:
    traj, station = tractor.make_tractor(
        rng, duration_s=float(p["duration_s"]), idle_s=float(p["idle_s"]),
        end_still_s=float(p["end_still_s"]), passes=int(p["passes"]), speed_mps=p["speed_mps"],
        turn_speed_mps=p["turn_speed_mps"], turn_radius_m=p["turn_radius_m"],
        max_accel_m_s2=float(p["max_accel_m_s2"]), standoff_m=p["standoff_m"],
        instrument_height_m=float(p["instrument_height_m"]))
    rot = np.array([geo.normal(0.0, 1e-5), geo.normal(0.0, 1e-5), geo.uniform(-np.pi, np.pi)])
    return traj, HelmertParams(1.0 + geo.normal(0.0, 3e-6), rot, station)


def simulate(scenario: Scenario, seed: int = 0, *, ideal: bool = False,
             **params: Any) -> SimResult:
    """Simulate ``scenario`` ("pole" or "tractor") for ``seed``.

    ``ideal=True`` gives exact IMU outputs, noise-free RTS observations, zero latency and
    jitter (closed-loop tests). ``params`` override :data:`DEFAULTS`; unknown names raise
    ValueError naming them.
    """
    p = _resolve(scenario, params)
    # Streams 0–4 are the historical ones (spawn children do not depend on the count);
    # 5 and 6 feed the wider IMU errors and the RTS events, so defaults stay bit-identical.
    (traj_ss, geo_ss, err_ss, noise_ss, rts_ss, imu_extra_ss,
     rts_event_ss) = np.random.SeedSequence(seed).spawn(7)
    build = _pole if scenario == "pole" else _tractor
    traj, hp = build(np.random.default_rng(traj_ss), np.random.default_rng(geo_ss), p)
    L_prism = np.asarray(p["lever_arm_imu_to_prism_m"], dtype=float).reshape(3)
    L_poi = np.asarray(p["lever_arm_imu_to_poi_m"], dtype=float).reshape(3)
    fs = float(p["imu_rate_hz"])
    n = round(float(p["duration_s"]) * fs)
    t = float(p["imu_time_offset_s"]) + np.arange(n) / fs
    imu = ideal_imu(traj, t, L_poi, float(p["g_m_s2"]))
    errors = None
    if not ideal:
        errors = draw_imu_errors(np.random.default_rng(err_ss), p["imu_errors"], n, fs,
                                 np.random.default_rng(imu_extra_ss))
        imu = corrupt_imu(imu, errors, np.random.default_rng(noise_ss))
    rts_rng = np.random.default_rng(rts_ss)
    rts_model: RtsErrorModel = p["rts_errors"]
    t_rts = rts_epochs(rts_rng, t, float(p["rts_rate_hz"]), rts_model.sampling_jitter_s, ideal)
    events = None
    if rts_model.has_events and not ideal:
        events = draw_rts_events(np.random.default_rng(rts_event_ss), t_rts, rts_model,
                                 traj.idle_end_s)
        t_rts = t_rts[events.keep]
    truth_rts = truth_at(traj, t_rts, L_prism, L_poi)
    latency = 0.0 if ideal else float(p["latency_s"])
    p_observed = truth_rts.p_prism_n_m
    if events is not None:  # a wrong prism stands still where the right one was plus offset
        p_observed = p_observed.copy()
        off = events.wrong_prism_offset_m
        for o in np.unique(off[np.any(off != 0.0, axis=1)], axis=0):
            rows = np.flatnonzero(np.all(off == o, axis=1))
            p_observed[rows] = truth_rts.p_prism_n_m[rows[0]] + o
    rts = simulate_rts(rts_rng, t_rts, p_observed, hp.transform(), rts_model,
                       latency, float(p["latency_jitter_s"]), ideal)
    outlier = None
    if events is not None:
        rts = dataclasses.replace(rts, D_m=rts.D_m + events.reflection_m)
        outlier = events.outlier
    truth = truth_at(traj, t, L_prism, L_poi)
    yaw0 = float(truth_at(traj, [traj.idle_end_s], L_prism, L_poi).yaw_rad[0])
    config: dict[str, dict[str, object]] = {
        "geometry": {"lever_arm_imu_to_prism_m": L_prism.tolist(),
                     "lever_arm_imu_to_poi_m": L_poi.tolist()},
        "attitude": {"estimator": "eskf", "mode": "pole" if scenario == "pole" else "vehicle",
                     "initial_yaw_rad": yaw0},
        "rts": {"latency_s": latency,
                "latency_jitter_s": 0.0 if ideal else float(p["latency_jitter_s"])},
        "helmert": {"scale": float(hp.scale), "rotation_rad": hp.rotation_rad.tolist(),
                    "translation_m": hp.translation_m.tolist(), "convention": "position_vector"},
        # N is a local east-north-up plane at a made-up site (Freising, Bavaria), so the
        # simulated POI can be broadcast as lat/lon by the ECU.
        "geo": {"mode": "enu", "origin": list(SIM_GEO_ORIGIN)},
    }
    return SimResult(scenario, int(seed), imu, rts, truth, truth_rts, L_prism, L_poi, hp, yaw0,
                     config, traj, ideal, p, errors, outlier)


SIM_GEO_ORIGIN = (48.4015, 11.7235, 490.0)  # lat_deg, lon_deg, ellipsoidal h_m (WGS 84)


def write_outputs(result: SimResult, out_dir: Path) -> None:
    """Write ``imu.csv``, ``rts.csv`` (with ``t_arrival``), ``truth.csv`` and ``config.toml``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_imu_csv(out / "imu.csv", result.imu)
    write_rts_csv(out / "rts.csv", result.rts)
    write_columns(out / "truth.csv", result.truth.columns())
    header = (f"prism-ecu simulator: scenario {result.scenario}, seed {result.seed}"
              f"{', ideal sensors' if result.ideal else ''}.\n"
              "Processes imu.csv and rts.csv of this directory; truth.csv holds the truth.")
    (out / "config.toml").write_text(dump_toml(result.config, header=header))
