"""Pole mode, the operator moves the pole to a new point: with ``pole_reseed`` the filter
searches the tip again instead of pulling the old tip over, whether the lock is lost on the
way or the walk is tracked; an IMU gap or a wrong prism standing still is no new point — the
same decisions in the Python reference and in the C core."""

from __future__ import annotations

import dataclasses
import math
from functools import cache

import numpy as np
import pytest
from numpy.typing import NDArray

from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.eskf.run import EskfResult, run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.fusion.polar import cartesian_to_polar, polar_to_cartesian
from prism_ecu.fusion.samples import ImuSamples, RtsObservations
from prism_ecu.native.eskf import run_eskf_c
from prism_ecu.offline.accuracy import interpolate_truth, poi_variance_m2
from prism_ecu.sim import SimResult, simulate
from prism_ecu.sim.rts_model import RtsErrorModel

Array = NDArray[np.float64]

T_MOVE_S = 45.0
MOVE_N_M = np.array([0.8, -0.5, 0.0])


@cache
def _moved() -> tuple[SimResult, RtsObservations, np.ndarray]:
    """RTS rows after T_MOVE_S see the prism 0.94 m away (N = RTS frame here), 1 s gap."""
    s = simulate("pole", 8, motion="mixed", duration_s=90.0)
    r = s.rts
    keep = ~((r.t_s > T_MOVE_S - 1.0) & (r.t_s < T_MOVE_S))
    xyz = np.array([polar_to_cartesian(d, h, v) for d, h, v in zip(r.D_m, r.Hz_rad, r.V_rad,
                                                                    strict=True)])
    moved = r.t_s >= T_MOVE_S
    xyz[moved] += MOVE_N_M
    D, Hz, V = cartesian_to_polar(xyz)
    obs = RtsObservations(r.t_s[keep], D[keep], Hz[keep], V[keep], r.t_arrival_s[keep])
    true_poi = s.truth.p_poi_n_m + np.where(s.truth.t_s[:, None] >= T_MOVE_S, MOVE_N_M, 0.0)
    return s, obs, true_poi


def _po(s: SimResult) -> PipelineOptions:
    return PipelineOptions(tuple(s.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                           tuple(s.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                           s.helmert.transform(), latency_s=0.03)


def _late_error_m(r: EskfResult, true_poi: np.ndarray, t_s: np.ndarray) -> tuple[float, int]:
    ok = r.attitude.valid & (t_s > T_MOVE_S + 15.0)
    p = np.column_stack([r.attitude.extras[f"eskf_poi_{a}"] for a in "xyz"])
    if not ok.any():
        return float("inf"), 0
    return float(np.sqrt(np.mean(np.sum((p[ok] - true_poi[ok]) ** 2, axis=1)))), int(ok.sum())


def test_reseed_finds_the_new_point() -> None:
    s, obs, true_poi = _moved()
    new = run_eskf_c(s.imu, obs, _po(s), EskfOptions(mode="pole", pole_reseed=True))
    err, n = _late_error_m(new, true_poi, s.truth.t_s)
    assert n > 1000 and err < 0.005
    old = run_eskf_c(s.imu, obs, _po(s), EskfOptions(mode="pole", pole_reseed=False))  # pulled
    err_old, n_old = _late_error_m(old, true_poi, s.truth.t_s)
    assert n_old == 0 or err_old > 3.0 * err  # pulled, not re-seeded


def test_reseed_same_in_python_and_c() -> None:
    s, obs, _ = _moved()
    o = EskfOptions(mode="pole", pole_reseed=True)
    ref, got = run_eskf(s.imu, obs, _po(s), o), run_eskf_c(s.imu, obs, _po(s), o)
    assert ref.counters == got.counters
    assert np.array_equal(ref.attitude.valid, got.attitude.valid)
    ok = ref.attitude.valid
    for name in ("roll_rad", "pitch_rad", "yaw_rad"):
        d = getattr(ref.attitude, name)[ok] - getattr(got.attitude, name)[ok]
        assert np.max(np.abs(np.arctan2(np.sin(d), np.cos(d)))) <= 1e-9


# --- the operator walks the pole to a new point (simulated walk, the IMU sees it) -------------

T_WALK_S = 45.0
WALKS = ((8, "mixed", 3.0), (3, "rocking", 1.0), (11, "wander", 5.0))
"""(seed, motion, distance m) of the walked runs (benchmarks/pole_reseed.py has more)."""


def _walk(d_m: float) -> tuple[float, float, float, float]:
    return (T_WALK_S, 1.0 + d_m / 1.2, 0.8 * d_m, 0.6 * d_m)


@cache
def _walked(seed: int, motion: str, d_m: float) -> SimResult:
    return simulate("pole", seed, motion=motion, duration_s=90.0, tip_moves=(_walk(d_m),))


def _scored(s: SimResult, r: EskfResult, o: EskfOptions) -> tuple[Array, Array, Array]:
    """Per RTS epoch of the reported POI: time, validity, error over its σ (σ² = σ²_att +
    tr Σ_RTS, the filter's own figures)."""
    po = _po(s)
    cols = process_epochs(r.rts, r.attitude, dataclasses.replace(po, epoch_source="measured"))
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
    t = np.asarray(cols["t"], float)
    ok = (np.asarray(cols["valid"]) > 0.5) & np.isfinite(p).all(axis=1)
    z = np.full(len(t), np.nan)
    h = s.helmert.transform()
    var = poi_variance_m2(cols, ok, h.scale, h.R, o.rts_noise)
    for k in np.flatnonzero(ok):
        true = interpolate_truth(s.truth.t_s, s.truth.p_poi_n_m, t[k:k + 1])[0]
        z[k] = float(np.linalg.norm(p[k] - true)) / np.sqrt(var[k])
    return t, ok, z


def test_walked_to_a_new_point_is_reseeded_never_valid_beyond_3_sigma() -> None:
    o = EskfOptions(mode="pole", pole_reseed=True)
    for seed, motion, d in WALKS:
        s = _walked(seed, motion, d)
        r = run_eskf_c(s.imu, s.rts, _po(s), o)
        assert r.counters["pole_reseeds"] == 1, (seed, motion, d)
        t, ok, z = _scored(s, r, o)
        after = ok & (t >= T_WALK_S)
        assert np.max(z[after]) <= 3.0, (seed, motion, d)  # through the walk and after
        assert np.sum(ok & (t > T_WALK_S + 20.0)) > 100  # and the fix is back
        off = run_eskf_c(s.imu, s.rts, _po(s), EskfOptions(mode="pole", pole_reseed=False))
        t0, ok0, z0 = _scored(s, off, o)
        assert np.max(z0[ok0 & (t0 >= T_WALK_S)]) > 50.0  # pulled over: wrong by metres


def test_walked_same_in_python_and_c() -> None:
    s = _walked(*WALKS[1])
    o = EskfOptions(mode="pole", pole_reseed=True)
    ref, got = run_eskf(s.imu, s.rts, _po(s), o), run_eskf_c(s.imu, s.rts, _po(s), o)
    assert ref.counters == got.counters and ref.counters["pole_reseeds"] == 1
    assert np.array_equal(ref.attitude.valid, got.attitude.valid)


# --- what must not re-seed ----------------------------------------------------------------------

GAPS = ((8, "mixed", 40.0, 2.0), (4, "axes", 40.0, 2.0), (5, "pauses", 50.0, 3.0))
"""(seed, motion, start s, length s) of IMU gaps while the rod moves; each re-seeds once or
twice from the stale tilt without the IMU-gap rule (the filter's POI then 17–287 mm off)."""


def _imu_gap(seed: int, motion: str, t0: float, length: float
             ) -> tuple[SimResult, ImuSamples]:
    s = simulate("pole", seed, motion=motion, duration_s=90.0)
    keep = ~((s.imu.t_s > t0) & (s.imu.t_s < t0 + length))
    return s, ImuSamples(s.imu.t_s[keep], s.imu.gyro_rad_s[keep], s.imu.accel_m_s2[keep])


def test_no_reseed_after_an_imu_gap() -> None:
    o = EskfOptions(mode="pole", pole_reseed=True)
    for case in GAPS:
        s, imu = _imu_gap(*case)
        r = run_eskf_c(imu, s.rts, _po(s), o)
        assert r.counters["imu_time_jump"] == 1, case
        assert r.counters["pole_reseeds"] == 0, case
        assert r.counters["rts_rejected_nis"] > 0, case  # the gap did disturb the filter
    s, imu = _imu_gap(*GAPS[0])
    assert run_eskf(imu, s.rts, _po(s), o).counters == run_eskf_c(imu, s.rts, _po(s), o).counters


def test_wrong_prism_standing_still_is_not_a_new_point() -> None:
    events = RtsErrorModel(dropouts_per_min=3.0, reflection_probability=0.01,
                           wrong_prism_probability=0.8, wrong_prism_s=(2.5, 4.0))
    o = EskfOptions(mode="pole", pole_reseed=True)
    for seed, motion in ((1, "mixed"), (3, "pauses"), (5, "person")):
        s = simulate("pole", seed, motion=motion, rts_errors=events)
        assert s.rts_outlier is not None and s.rts_outlier.sum() >= 10  # 2.5–4 s, > the span
        r = run_eskf_c(s.imu, s.rts, _po(s), o)
        assert r.counters["pole_reseeds"] == 0, (seed, motion)
        assert not np.any((r.rts_columns["eskf_accepted"] == 1.0) & s.rts_outlier)


def test_reseed_tolerance_is_checked() -> None:
    for bad in (0.0, -0.1, math.nan):
        with pytest.raises(ValueError, match="pole_reseed_tolerance_m"):
            EskfOptions(pole_reseed_tolerance_m=bad)


def test_a_dropout_inside_a_run_of_rejections_restarts_its_span() -> None:
    """A wrong prism seen 1 s, a 1.1 s dropout, then 0.1 s more of it: without the gap rule the
    run spans the 2 s and the wrong prism is forced in (the filter then needed forced pulls
    with NIS ~1e4 to come back; held-out tractor s1014 at 20 Hz: mean NIS 36)."""
    s = simulate("pole", 8, motion="mixed", duration_s=90.0, rts_rate_hz=20.0)
    r = s.rts
    t0 = 50.0
    xyz = np.array([polar_to_cartesian(d, h, v) for d, h, v in zip(r.D_m, r.Hz_rad, r.V_rad,
                                                                    strict=True)])
    wrong = (r.t_s >= t0) & (r.t_s < t0 + 1.0) | (r.t_s >= t0 + 2.1) & (r.t_s < t0 + 2.2)
    xyz[wrong] = xyz[np.searchsorted(r.t_s, t0)] + np.array([1.5, -1.0, 0.2])
    keep = ~((r.t_s >= t0 + 1.0) & (r.t_s < t0 + 2.1))
    D, Hz, V = cartesian_to_polar(xyz)
    obs = RtsObservations(r.t_s[keep], D[keep], Hz[keep], V[keep], r.t_arrival_s[keep])
    o = EskfOptions(mode="pole", pole_reseed=False)  # the plain gate, as in vehicle mode
    res = run_eskf_c(s.imu, obs, _po(s), o)
    accepted = res.rts_columns["eskf_accepted"] == 1.0
    assert wrong[keep].sum() >= 20 and not np.any(accepted & wrong[keep])
    assert res.counters == run_eskf(s.imu, obs, _po(s), o).counters
