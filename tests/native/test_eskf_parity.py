"""The C ESKF against the Python reference on every simulator scenario: the batch call
(run_eskf_c) and the per-call class (CErrorStateKalmanFilter) give the reference's attitude
within 1e-9 rad and POI within 1e-6 m at every epoch, with identical validity flags, counters
and RTS decisions. No looser bound was needed: the two differ by float reordering only
(≈1e-13 rad after 80 s), far below the tolerance."""

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from prism_ecu.fusion.eskf import ErrorStateKalmanFilter
from prism_ecu.fusion.eskf.options import EskfOptions, ValidityThresholds
from prism_ecu.fusion.eskf.run import EskfResult, run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.native.eskf import CErrorStateKalmanFilter, run_eskf_c
from prism_ecu.sim import SimResult, simulate
from prism_ecu.sim.imu_model import ImuErrorModel

ATT_TOL_RAD = 1e-9
POI_TOL_M = 1e-6
POLE = {"idle_s": 12.0, "duration_s": 40.0, "end_still_s": 1.0}
TRACTOR = {"passes": 2, "duration_s": 80.0}
# (scenario, motion, seed, mode); pole data also through the unconstrained "free" mode
SCENARIOS = [("pole", m, s, "pole") for m in ("axes", "diagonal", "circling") for s in (1, 2)]
SCENARIOS += [("pole", "mixed", 1, "pole"), ("pole", "circling", 3, "free")]
SCENARIOS += [("tractor", None, s, "vehicle") for s in (1, 2)]


@cache
def sim(scenario: str, motion: str | None, seed: int) -> SimResult:
    if scenario == "pole":
        return simulate("pole", seed, motion=motion, twist_deg=10.0, **POLE)
    return simulate("tractor", seed, **TRACTOR)


def pipeline(s: SimResult, **kw) -> PipelineOptions:
    return PipelineOptions(tuple(s.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                           tuple(s.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                           s.helmert.transform(), **kw)


def angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.arctan2(np.sin(a - b), np.cos(a - b)))


def assert_same_result(ref: EskfResult, got: EskfResult, po: PipelineOptions) -> None:
    ra, ga = ref.attitude, got.attitude
    assert np.array_equal(ra.valid, ga.valid)
    assert ra.valid.sum() > 500
    has = np.isfinite(ra.roll_rad)
    assert np.array_equal(has, np.isfinite(ga.roll_rad))
    for name in ("roll_rad", "pitch_rad", "yaw_rad"):
        d = angle_diff(getattr(ra, name)[has], getattr(ga, name)[has])
        assert np.max(d) <= ATT_TOL_RAD, name
    for name, r in ra.extras.items():
        g = ga.extras[name]
        assert np.array_equal(np.isfinite(r), np.isfinite(g)), name
        ok = np.isfinite(r)
        tol = POI_TOL_M if name.startswith("eskf_poi") else ATT_TOL_RAD
        assert np.max(np.abs(r[ok] - g[ok]), initial=0.0) <= tol, name
    assert ref.counters == got.counters
    assert np.array_equal(ref.rts_columns["eskf_accepted"], got.rts_columns["eskf_accepted"])
    for name, r in ref.rts_columns.items():
        g = got.rts_columns[name]
        ok = np.isfinite(r)
        assert np.array_equal(ok, np.isfinite(g)), name
        scale = max(1.0, float(np.max(np.abs(r[ok]), initial=0.0))) if name == "eskf_nis" else 1.0
        assert np.max(np.abs(r[ok] - g[ok]), initial=0.0) <= ATT_TOL_RAD * scale, name
    assert ref.heading is not None and got.heading is not None
    assert abs(ref.heading.psi_rad - got.heading.psi_rad) <= ATT_TOL_RAD
    assert ref.heading.n_epochs == got.heading.n_epochs
    # the POI the pipeline reports, at every RTS epoch
    po_m = dataclasses.replace(po, epoch_source="measured")
    cr = process_epochs(ref.rts, ref.attitude, po_m)
    cg = process_epochs(got.rts, got.attitude, po_m)
    assert np.array_equal(cr["valid"], cg["valid"])
    ok = cr["valid"] > 0.5
    assert ok.sum() > 20
    for axis in "xyz":
        assert np.max(np.abs(cr[f"poi_{axis}"][ok] - cg[f"poi_{axis}"][ok])) <= POI_TOL_M


@pytest.mark.parametrize(("scenario", "motion", "seed", "mode"), SCENARIOS)
def test_batch_c_equals_python(sp_core, scenario, motion, seed, mode):
    s = sim(scenario, motion, seed)
    po = pipeline(s)
    opts = EskfOptions(mode=mode)
    assert_same_result(run_eskf(s.imu, s.rts, po, opts), run_eskf_c(s.imu, s.rts, po, opts), po)


def test_batch_equal_with_vehicle_mount_states(sp_core):
    """Vehicle mode with the mount's pitch/yaw states (the NHC in the configured axes)."""
    s = simulate("tractor", 5, **TRACTOR, imu_errors=dataclasses.replace(
        ImuErrorModel(), mount_misalignment_deg=0.6))
    po = pipeline(s)
    opts = EskfOptions(mode="vehicle", vehicle_mount_states=True,
                       validity=ValidityThresholds(poi_sigma_m=0.02))
    ref, got = run_eskf(s.imu, s.rts, po, opts), run_eskf_c(s.imu, s.rts, po, opts)
    assert_same_result(ref, got, po)
    assert abs(got.attitude.pitch_rad[-1] - ref.attitude.pitch_rad[-1]) <= ATT_TOL_RAD


def test_batch_equal_with_a_configured_mount(sp_core):
    """Vehicle mode with a configured IMU mount (the samples turned into the configured axes),
    with and without the mount states; and the C core refuses what the reference refuses."""
    s = simulate("tractor", 5, **TRACTOR, imu_errors=dataclasses.replace(
        ImuErrorModel(), mount_misalignment_deg=0.6))
    po = pipeline(s)
    rpy = (0.02, -0.011, 0.004)
    for states, tilt in ((False, (0.0, 0.0)), (True, (0.0, 0.0)), (False, (-0.003, 0.004))):
        opts = EskfOptions(mode="vehicle", vehicle_mount_states=states, vehicle_mount_rpy_rad=rpy,
                           vehicle_gyro_tilt_rad=tilt,
                           validity=ValidityThresholds(poi_sigma_m=0.02))
        ref, got = run_eskf(s.imu, s.rts, po, opts), run_eskf_c(s.imu, s.rts, po, opts)
        assert_same_result(ref, got, po)
    plain = run_eskf_c(s.imu, s.rts, po, EskfOptions(mode="vehicle"))
    assert abs(got.attitude.roll_rad[-1] - plain.attitude.roll_rad[-1]) > 0.01  # it is used
    bad = EskfOptions(mode="vehicle")
    object.__setattr__(bad, "vehicle_mount_rpy_rad", (0.1, 0.0, 0.0))  # past the Python check
    with pytest.raises(ValueError):
        CErrorStateKalmanFilter(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, bad)


def test_batch_equal_with_arrival_epochs_and_jitter(sp_core):
    """Epochs from arrival − a wrong latency: τ and the epoch-jitter noise path in both."""
    s = sim("pole", "diagonal", 1)
    po = pipeline(s, epoch_source="arrival", latency_s=0.0)
    opts = EskfOptions(mode="pole", epoch_jitter_s=0.01 / math.sqrt(3.0))
    ref, got = run_eskf(s.imu, s.rts, po, opts), run_eskf_c(s.imu, s.rts, po, opts)
    assert_same_result(ref, got, po)
    assert got.attitude.extras["eskf_time_offset_s"][-1] < -0.02  # the 30 ms latency found


def test_batch_equal_with_some_epochs_from_arrival(sp_core):
    """``epoch = "measured"`` with every third epoch missing: the jitter applies to those
    rows only (``sp_eskf_run``'s per-row flags), in both."""
    s = sim("pole", "diagonal", 1)
    t = s.rts.t_s.copy()
    t[::3] = np.nan
    rts = dataclasses.replace(s.rts, t_s=t)
    po = pipeline(s, epoch_source="measured", latency_s=0.03)
    opts = EskfOptions(mode="pole", epoch_jitter_s=0.01 / math.sqrt(3.0))
    ref, got = run_eskf(s.imu, rts, po, opts), run_eskf_c(s.imu, rts, po, opts)
    assert_same_result(ref, got, po)
    flat = run_eskf_c(s.imu, rts, po, dataclasses.replace(opts, epoch_jitter_s=0.0))
    nis, nis_flat = got.rts_columns["eskf_nis"], flat.rts_columns["eskf_nis"]
    assert not np.allclose(nis[::3], nis_flat[::3], equal_nan=True)  # the flagged rows differ


@pytest.mark.parametrize(("scenario", "motion", "seed", "mode"),
                         [SCENARIOS[0], SCENARIOS[7], SCENARIOS[8]])
def test_per_call_c_equals_python(sp_core, scenario, motion, seed, mode):
    """Both classes fed sample by sample in arrival order, compared after every call:
    attitude, validity, diagnostics, τ, the filter POI and attitude_at at each RTS epoch."""
    s = sim(scenario, motion, seed)
    opts = EskfOptions(mode=mode)
    py = ErrorStateKalmanFilter(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, opts)
    c = CErrorStateKalmanFilter(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, opts)
    h = s.helmert.transform()
    order = np.argsort(s.rts.t_arrival_s, kind="stable")
    j, n_ready, n_at = 0, 0, 0
    for i in range(len(s.imu)):
        t = float(s.imu.t_s[i])
        py.update(t, s.imu.gyro_rad_s[i], s.imu.accel_m_s2[i])
        c.update(t, s.imu.gyro_rad_s[i], s.imu.accel_m_s2[i])
        while j < len(order) and s.rts.t_arrival_s[order[j]] <= t:
            r = int(order[j])
            args = (float(s.rts.t_s[r]), float(s.rts.t_arrival_s[r]), float(s.rts.D_m[r]),
                    float(s.rts.Hz_rad[r]), float(s.rts.V_rad[r]), h)
            assert py.update_rts(*args) == c.update_rts(*args)
            t_ep = args[0] + py.time_offset_s
            qp, qc = py.attitude_at(t_ep), c.attitude_at(t_ep)
            assert (qp is None) == (qc is None)
            if qp is not None:
                assert np.max(np.abs(qp - qc)) <= ATT_TOL_RAD
                n_at += 1
            j += 1
        assert py.initialised == c.initialised and py.ready == c.ready, i
        n_ready += py.ready
        if py.initialised:
            d = angle_diff(np.array(py.attitude_rad()), np.array(c.attitude_rad()))
            assert np.max(d) <= ATT_TOL_RAD, i
            dp, dc = py.diagnostics(), c.diagnostics()
            assert dp.keys() == dc.keys()
            for k in dp:
                assert abs(dp[k] - dc[k]) <= ATT_TOL_RAD, (i, k)
            assert abs(py.time_offset_s - c.time_offset_s) <= ATT_TOL_RAD
            assert np.max(np.abs(py.poi_n_m() - c.poi_n_m())) <= POI_TOL_M
        else:
            assert c.diagnostics() == py.diagnostics() == {}
            assert all(math.isnan(v) for v in c.attitude_rad())
    assert n_ready > 500 and n_at > 50
    assert py.counters == c.counters
    xp, Pp = py.state()
    xc, Pc = c.state()
    assert np.max(np.abs(xp - xc)) <= POI_TOL_M
    assert np.max(np.abs(Pp - Pc)) <= 1e-12
    # yaw reset: same state afterwards
    py.reset_yaw(0.7)
    c.reset_yaw(0.7)
    assert np.max(angle_diff(np.array(py.attitude_rad()), np.array(c.attitude_rad()))) <= 1e-12
    assert py.diagnostics() == pytest.approx(c.diagnostics(), abs=1e-12)


def test_above_100_hz_the_fixed_history_is_shorter_counted_and_still_equal(sp_core):
    """At 200 Hz the 51-slot ring holds 0.25 s instead of history_s = 0.5 s: the early exits
    are counted, and as long as the RTS latency (30 ± 10 ms) fits, the result is the same."""
    s = simulate("pole", 6, motion="circling", twist_deg=10.0, imu_rate_hz=200.0, idle_s=12.0,
                 duration_s=24.0, end_still_s=1.0)
    po = pipeline(s)
    opts = EskfOptions(mode="pole")
    ref = run_eskf(s.imu, s.rts, po, opts)
    assert_same_result(ref, run_eskf_c(s.imu, s.rts, po, opts), po)
    c = CErrorStateKalmanFilter(s.lever_arm_imu_to_prism_m, s.lever_arm_imu_to_poi_m, opts)
    h = s.helmert.transform()
    order = np.argsort(s.rts.t_arrival_s, kind="stable")
    j = 0
    for i in range(len(s.imu)):
        c.update(float(s.imu.t_s[i]), s.imu.gyro_rad_s[i], s.imu.accel_m_s2[i])
        while j < len(order) and s.rts.t_arrival_s[order[j]] <= s.imu.t_s[i]:
            r = int(order[j])
            c.update_rts(float(s.rts.t_s[r]), float(s.rts.t_arrival_s[r]), float(s.rts.D_m[r]),
                         float(s.rts.Hz_rad[r]), float(s.rts.V_rad[r]), h)
            j += 1
    assert c.c_counters["history_overflow"] > 1000 and c.c_counters["rts_overflow"] == 0
    assert c.counters == ref.counters and c.ready
