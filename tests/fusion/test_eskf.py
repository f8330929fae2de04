"""The ``eskf`` estimator on short simulated runs: automatic heading, consistency (NEES),
recovery after an RTS outage, a wrong configured latency corrected, delayed updates equal
on-time ones, determinism, validity, and what each constraint mode does."""

import dataclasses
import math

import numpy as np
import pytest

from prism_ecu.fusion.attitude import AttitudeEstimator, run_estimator
from prism_ecu.fusion.eskf.core import ProcessNoise, rot_of_quat
from prism_ecu.fusion.eskf.filter import ErrorStateKalmanFilter, Slot
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.eskf.run import EskfResult, run_eskf
from prism_ecu.fusion.pipeline import PipelineOptions, process_epochs
from prism_ecu.fusion.rotation import R_body_to_nav_zyx_batch
from prism_ecu.fusion.samples import RtsObservations
from prism_ecu.offline.accuracy import interpolate_truth
from prism_ecu.sim import SimResult, simulate
from prism_ecu.sim.imu_model import ImuErrorModel

POLE = {"idle_s": 12.0, "duration_s": 40.0, "end_still_s": 1.0}


def _pipeline(sim: SimResult, **kw) -> PipelineOptions:
    return PipelineOptions(tuple(sim.lever_arm_imu_to_prism_m),  # type: ignore[arg-type]
                           tuple(sim.lever_arm_imu_to_poi_m),  # type: ignore[arg-type]
                           sim.helmert.transform(), **kw)


def _att_err(res: EskfResult, sim: SimResult) -> np.ndarray:
    """Global small-angle attitude error (rad, (n, 3)), NaN where there is no estimate."""
    a = res.attitude
    Re = R_body_to_nav_zyx_batch(a.roll_rad, a.pitch_rad, a.yaw_rad)
    dR = Re @ np.swapaxes(sim.truth.R_body_to_nav, 1, 2)
    return 0.5 * np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0],
                           dR[:, 1, 0] - dR[:, 0, 1]], axis=1)


def _poi_rmse_mm(res: EskfResult, sim: SimResult, po: PipelineOptions,
                 t_from: float = 0.0) -> float:
    cols = process_epochs(res.rts, res.attitude, dataclasses.replace(po, epoch_source="measured"))
    p = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
    ok = (cols["valid"] > 0.5) & (cols["t"] >= t_from)
    e = p[ok] - interpolate_truth(sim.truth.t_s, sim.truth.p_poi_n_m, cols["t"][ok])
    return 1000.0 * float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@pytest.fixture(scope="module")
def pole_runs() -> list[tuple[SimResult, EskfResult]]:
    out = []
    for seed, motion in ((11, "axes"), (12, "diagonal"), (13, "circling")):
        sim = simulate("pole", seed, motion=motion, twist_deg=10.0, **POLE)
        out.append((sim, run_eskf(sim.imu, sim.rts, _pipeline(sim), EskfOptions(mode="pole"))))
    return out


def test_estimator_fits_the_attitude_protocol_and_needs_the_rts():
    sim = simulate("pole", 1, **POLE)
    f = ErrorStateKalmanFilter(sim.lever_arm_imu_to_prism_m, sim.lever_arm_imu_to_poi_m)
    h = sim.helmert.transform()
    assert not f.update_rts(0.0, 0.03, 10.0, 1.0, 1.6, h)  # still calibrating: not used
    est: AttitudeEstimator = f
    series = run_estimator(est, sim.imu)  # IMU alone: calibrated, but no heading, never valid
    assert f.calibrator.done and not series.valid.any() and not f.initialised
    assert f.diagnostics() == {}
    assert f.update_rts(40.0, 40.03, 10.0, 1.0, 1.6, h)  # goes to the heading search
    assert not f.ready and f.counters["rts_for_heading"] == 1


def test_heading_found_from_unknown_start_and_converges(pole_runs):
    for sim, res in pole_runs:
        hs = res.heading
        assert hs is not None and hs.sigma_rad < math.radians(1.0)
        err = _att_err(res, sim)
        first = int(np.flatnonzero(np.isfinite(err[:, 0]))[0])
        # the closed-form ψ₀ is right within its own σ (4σ + 0.1°)
        assert abs(err[first, 2]) < 4.0 * hs.sigma_rad + math.radians(0.1)
        v = res.attitude.valid
        assert v.any() and sim.imu.t_s[v][0] > sim.imu.t_s[first]  # not valid straight away
        late = v & (sim.imu.t_s > sim.imu.t_s[v][0] + 5.0)
        # 1.6 mrad: the mounting-misalignment states (on by default) cost up to 0.1 mrad here,
        # mostly the yaw about the rod axis, which the POI does not see (seed 11: 1.16 → 1.27)
        assert np.sqrt(np.mean(np.sum(err[late] ** 2, axis=1))) < 1.6e-3
        assert res.attitude.extras["eskf_heading_sigma_rad"][late][-1] < math.radians(0.3)
        assert _poi_rmse_mm(res, sim, _pipeline(sim)) < 1.5


def test_validity_flag_waits_for_convergence():
    sim = simulate("pole", 2, motion="axes", **POLE)
    strict = EskfOptions(validity=dataclasses.replace(EskfOptions().validity,
                                                      heading_sigma_rad=1e-9))
    res = run_eskf(sim.imu, sim.rts, _pipeline(sim), strict)
    assert np.isfinite(res.attitude.roll_rad).any() and not res.attitude.valid.any()
    res = run_eskf(sim.imu, sim.rts, _pipeline(sim), EskfOptions())
    v = res.attitude.valid
    t_init = sim.imu.t_s[np.isfinite(res.attitude.roll_rad)][0]
    assert sim.imu.t_s[v][0] >= t_init + EskfOptions().validity.settle_s


def _nees(sim: SimResult, options: EskfOptions) -> np.ndarray:
    """NEES of attitude, IMU position and velocity at every 10th sample once valid."""
    f = ErrorStateKalmanFilter(sim.lever_arm_imu_to_prism_m, sim.lever_arm_imu_to_poi_m,
                               options)
    from prism_ecu.sim.trajectory import imu_position_n

    rows: list[tuple[int, np.ndarray, np.ndarray]] = []

    def keep(s: Slot) -> None:
        if s.k % 10 == 0 and f.slot_valid(s):
            rows.append((s.k, s.x.copy(), s.P[:9, :9].copy()))

    f.on_final = keep
    po = _pipeline(sim)
    order = np.argsort(sim.rts.t_arrival_s)
    j = 0
    for i in range(len(sim.imu)):
        f.update(float(sim.imu.t_s[i]), sim.imu.gyro_rad_s[i], sim.imu.accel_m_s2[i])
        while j < len(order) and sim.rts.t_arrival_s[order[j]] <= sim.imu.t_s[i]:
            r = order[j]
            f.update_rts(float(sim.rts.t_s[r]), float(sim.rts.t_arrival_s[r]),
                         float(sim.rts.D_m[r]), float(sim.rts.Hz_rad[r]),
                         float(sim.rts.V_rad[r]), po.helmert)
            j += 1
    f.flush()
    k = np.array([r[0] for r in rows])
    t = sim.imu.t_s[k]
    L = sim.lever_arm_imu_to_poi_m
    traj = sim.trajectory
    assert traj is not None
    v_true = (imu_position_n(traj, t + 1e-4, L) - imu_position_n(traj, t - 1e-4, L)) / 2e-4
    out = []
    for (kk, x, P), vt in zip(rows, v_true, strict=True):
        dR = sim.truth.R_body_to_nav[kk] @ rot_of_quat(x[0:4]).T
        e = np.concatenate([0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0],
                                            dR[1, 0] - dR[0, 1]]),
                            sim.truth.p_imu_n_m[kk] - x[4:7], vt - x[7:10]])
        out.append(float(e @ np.linalg.solve(P, e)))
    return np.array(out)


def _chi2_quantile(p: float, k: float) -> float:
    """Wilson–Hilferty approximation of the χ² quantile (numpy only)."""
    z = {0.025: -1.959964, 0.975: 1.959964}[p]
    return k * (1.0 - 2.0 / (9.0 * k) + z * math.sqrt(2.0 / (9.0 * k))) ** 3


def test_filter_is_consistent_nees_within_95_percent_bounds():
    """With the simulator's IMU errors matched to the filter's model (white noise and bias
    drift; no scale/misalignment, which the default tuning covers by inflation), the
    normalised estimation error squared of attitude, position and velocity (9 dof), averaged
    over the runs and epochs, lies within its two-sided 95 % χ² bounds."""
    matched = ImuErrorModel(gyro_scale_factor=0.0, gyro_misalignment_deg=0.0,
                            accel_scale_factor=0.0, accel_misalignment_deg=0.0)
    opts = EskfOptions(process=ProcessNoise(
        gyro_noise_rad_s_rthz=math.radians(0.0005), gyro_scale_uncertainty=0.0,
        accel_noise_m_s2_rthz=0.8e-3, gyro_bias_rw_rad_s_rts=5e-7,
        accel_bias_rw_m_s2_rts=1e-5))
    runs = [_nees(simulate("pole", s, motion="mixed", imu_errors=matched, **POLE), opts)
            for s in (21, 22, 23)]
    # one independent sample per run: the time average of a run's NEES is highly correlated,
    # so the bounds are those of a single 9-dof NEES per run averaged over the runs
    per_run = np.array([r.mean() for r in runs])
    m = len(per_run)
    lo, hi = _chi2_quantile(0.025, 9 * m) / m, _chi2_quantile(0.975, 9 * m) / m
    assert lo <= per_run.mean() <= hi, (per_run, lo, hi)


def test_recovers_after_a_5_s_rts_outage():
    sim = simulate("pole", 31, motion="circling", **POLE)
    keep = (sim.rts.t_s < 24.0) | (sim.rts.t_s > 29.0)
    rts = RtsObservations(sim.rts.t_s[keep], sim.rts.D_m[keep], sim.rts.Hz_rad[keep],
                          sim.rts.V_rad[keep], sim.rts.t_arrival_s[keep])
    res = run_eskf(sim.imu, rts, _pipeline(sim), EskfOptions())
    t = sim.imu.t_s
    # the POI σ from the attitude (what validity judges; the IMU-axes tilt σ also carries the
    # mounting-misalignment uncertainty, so it starts higher and grows only 1.2×)
    sig = res.attitude.extras["eskf_poi_attitude_sigma_m"]
    i_before, i_end = np.searchsorted(t, 23.9), np.searchsorted(t, 28.9)
    assert sig[i_end] > 1.5 * sig[i_before]  # the filter knows it is coasting (2.4× measured)
    err = np.linalg.norm(_att_err(res, sim), axis=1)
    after = res.attitude.valid & (t > 31.0)
    assert after.sum() > 500 and float(np.max(err[after])) < 2e-3
    assert res.counters["rts_rejected_nis"] <= 5
    assert _poi_rmse_mm(res, sim, _pipeline(sim), t_from=31.0) < 1.5


def test_wrong_configured_latency_is_estimated_and_corrected():
    sim = simulate("pole", 41, motion="diagonal", **POLE)  # true latency 30 ms ± 10 ms
    wrong = _pipeline(sim, epoch_source="arrival", latency_s=0.0)
    jitter = 0.01 / math.sqrt(3.0)
    res = run_eskf(sim.imu, sim.rts, wrong, EskfOptions(epoch_jitter_s=jitter))
    tau = res.rts_columns["eskf_time_offset_s"]
    sig = res.rts_columns["eskf_time_offset_sigma_s"]
    last = np.flatnonzero(np.isfinite(tau))[-1]
    assert tau[last] == pytest.approx(-0.030, abs=0.003)
    assert sig[last] < 0.003
    err_on = np.abs(res.rts.t_s - sim.rts.t_s)[-20:]
    assert float(np.max(err_on)) < 0.015  # corrected epochs: only the jitter is left
    # pole_reseed off: its samples in a run of rejections would not be valid (58 of them here)
    off = run_eskf(sim.imu, sim.rts, wrong, EskfOptions(estimate_time_offset=False,
                                                        epoch_jitter_s=jitter, pole_reseed=False))
    assert _poi_rmse_mm(res, sim, wrong) < 0.6 * _poi_rmse_mm(off, sim, wrong)


def test_delayed_updates_equal_on_time_updates():
    sim = simulate("pole", 51, motion="axes", **POLE)
    po = _pipeline(sim)
    opts = EskfOptions(estimate_time_offset=False)
    late = run_eskf(sim.imu, sim.rts, po, opts)
    # "on time": one IMU sample after the epoch, so both runs have the samples either side
    on_time = dataclasses.replace(sim.rts, t_arrival_s=sim.rts.t_s + 0.011)
    now = run_eskf(sim.imu, on_time, po, opts)
    ok = np.isfinite(late.attitude.roll_rad)
    assert ok.sum() > 1000
    np.testing.assert_allclose(late.attitude.roll_rad[ok], now.attitude.roll_rad[ok], atol=1e-9)
    np.testing.assert_allclose(late.attitude.yaw_rad[ok], now.attitude.yaw_rad[ok], atol=1e-9)


def test_results_are_deterministic_for_a_seed():
    a_sim, b_sim = (simulate("pole", 61, motion="mixed", **POLE) for _ in range(2))
    a = run_eskf(a_sim.imu, a_sim.rts, _pipeline(a_sim))
    b = run_eskf(b_sim.imu, b_sim.rts, _pipeline(b_sim))
    for name in ("roll_rad", "pitch_rad", "yaw_rad", "valid"):
        np.testing.assert_array_equal(getattr(a.attitude, name), getattr(b.attitude, name))
    for k, v in a.rts_columns.items():
        np.testing.assert_array_equal(v, b.rts_columns[k])
    assert a.counters == b.counters


def test_pole_mode_holds_the_tip_on_one_ground_point(pole_runs):
    sim, res = pole_runs[0]
    v = res.attitude.valid
    poi = np.column_stack([res.attitude.extras[f"eskf_poi_{a}"] for a in "xyz"])[v]
    true = sim.truth.p_poi_n_m[0]
    assert float(np.max(np.linalg.norm(poi - true, axis=1))) < 2e-3
    free = run_eskf(sim.imu, sim.rts, _pipeline(sim), EskfOptions(mode="free"))
    fv = free.attitude.valid
    poi_free = np.column_stack([free.attitude.extras[f"eskf_poi_{a}"] for a in "xyz"])[fv]
    spread_pole = float(np.std(np.linalg.norm(poi - true, axis=1)))
    spread_free = float(np.std(np.linalg.norm(poi_free - true, axis=1)))
    # without the constraint the tip wanders: 0.68 mm against 0.17 mm without the mount states,
    # 0.36 mm with them (the filter's own tip moves with the lever's μ estimate)
    assert spread_free > 1.5 * spread_pole


def test_vehicle_mode_keeps_the_rear_axle_on_track_through_an_outage():
    """The non-holonomic constraint stops the sideways drift of the rear axle while the RTS
    is out (along the track nothing holds it, in either mode)."""
    sim = simulate("tractor", 3, passes=2, duration_s=80.0)
    t_out = (55.0, 60.0)  # during the second pass, after the first turn made it valid
    keep = (sim.rts.t_s < t_out[0]) | (sim.rts.t_s > t_out[1])
    rts = RtsObservations(sim.rts.t_s[keep], sim.rts.D_m[keep], sim.rts.Hz_rad[keep],
                          sim.rts.V_rad[keep], sim.rts.t_arrival_s[keep])
    t = sim.imu.t_s
    i = int(np.searchsorted(t, t_out[1]))
    sideways = {}
    for mode in ("vehicle", "free"):
        res = run_eskf(sim.imu, rts, _pipeline(sim), EskfOptions(mode=mode))
        poi = np.array([res.attitude.extras[f"eskf_poi_{a}"][i] for a in "xyz"])
        err_body = sim.truth.R_body_to_nav[i].T @ (poi - sim.truth.p_poi_n_m[i])
        sideways[mode] = abs(float(err_body[1]))
        if mode == "vehicle":
            assert res.attitude.valid[i - 600]  # valid before the outage …
            assert not res.attitude.valid[(t > 25.0) & (t < 30.0)].any()  # … not before the turn
            assert _poi_rmse_mm(res, sim, _pipeline(sim), t_from=t_out[1] + 3.0) < 10.0
    assert sideways["vehicle"] < 0.6 * sideways["free"], sideways


def test_live_use_in_arrival_order_gives_the_offline_poi():
    """How the online fusion uses it: IMU promptly, each RTS point when it arrives; right after
    ``update_rts`` the attitude at the corrected epoch is final, so the live POI equals the
    offline one."""
    from prism_ecu.fusion.polar import polar_to_cartesian
    from prism_ecu.fusion.rotation import R_from_quat

    sim = simulate("pole", 71, motion="diagonal", **POLE)
    po = _pipeline(sim)
    offline = run_eskf(sim.imu, sim.rts, po)
    cols = process_epochs(offline.rts, offline.attitude,
                          dataclasses.replace(po, epoch_source="measured"))
    f = ErrorStateKalmanFilter(sim.lever_arm_imu_to_prism_m, sim.lever_arm_imu_to_poi_m)
    lever = sim.lever_arm_imu_to_poi_m - sim.lever_arm_imu_to_prism_m
    live = np.full((len(sim.rts), 3), np.nan)
    j = 0
    for i in range(len(sim.imu)):
        f.update(float(sim.imu.t_s[i]), sim.imu.gyro_rad_s[i], sim.imu.accel_m_s2[i])
        while j < len(sim.rts) and sim.rts.t_arrival_s[j] <= sim.imu.t_s[i]:
            r = sim.rts
            used = f.update_rts(float(r.t_s[j]), float(r.t_arrival_s[j]), float(r.D_m[j]),
                                float(r.Hz_rad[j]), float(r.V_rad[j]), po.helmert)
            q = f.attitude_at(float(r.t_s[j]) + f.time_offset_s)
            if used and f.ready and q is not None:
                p = po.helmert.apply(polar_to_cartesian(r.D_m[j], r.Hz_rad[j], r.V_rad[j]))
                live[j] = p + R_from_quat(q) @ lever
            j += 1
    both = np.isfinite(live[:, 0]) & (cols["valid"] > 0.5)
    # with the mounting-misalignment states this diagonal run becomes valid 5.5 s after the
    # start instead of 2 s (the rod's tilt is no longer taken from gravity alone)
    assert both.sum() > 50
    off = np.column_stack([cols["poi_x"], cols["poi_y"], cols["poi_z"]])
    # equal up to the τ that the live query uses (newest) and the offline row (at the epoch)
    np.testing.assert_allclose(live[both], off[both], atol=2e-5)


def test_reset_yaw_is_an_override_that_keeps_the_tilt():
    sim = simulate("pole", 81, motion="axes", **POLE)
    f = ErrorStateKalmanFilter(sim.lever_arm_imu_to_prism_m, sim.lever_arm_imu_to_poi_m)
    f.reset_yaw(1.0)  # before the start: nothing to reset, no error
    j = 0
    for i in range(len(sim.imu)):
        f.update(float(sim.imu.t_s[i]), sim.imu.gyro_rad_s[i], sim.imu.accel_m_s2[i])
        while j < len(sim.rts) and sim.rts.t_arrival_s[j] <= sim.imu.t_s[i]:
            r = sim.rts
            f.update_rts(float(r.t_s[j]), float(r.t_arrival_s[j]), float(r.D_m[j]),
                         float(r.Hz_rad[j]), float(r.V_rad[j]), sim.helmert.transform())
            j += 1
        if sim.imu.t_s[i] > 30.0:
            break
    roll, pitch, _ = f.attitude_rad()
    f.reset_yaw(0.7)
    r2, p2, y2 = f.attitude_rad()
    assert y2 == pytest.approx(0.7, abs=1e-12)
    assert (r2, p2) == pytest.approx((roll, pitch), abs=1e-12)
    assert f.diagnostics()["eskf_heading_sigma_rad"] == pytest.approx(math.radians(0.5))


def test_the_arrival_jitter_is_modelled_for_every_epoch_derived_from_arrival():
    """Real links (GSI, GeoCOM) give no epoch: with ``epoch = "measured"`` each falls back to
    arrival − latency and must carry the jitter exactly as with ``epoch = "arrival"``; a
    measured epoch never does."""
    sim = simulate("pole", 43, motion="axes", **POLE)  # arrival jitter ±10 ms
    jitter = EskfOptions(epoch_jitter_s=0.01 / math.sqrt(3.0))
    none = dataclasses.replace(sim.rts, t_s=np.full(len(sim.rts), np.nan))
    measured = _pipeline(sim, epoch_source="measured", latency_s=0.030)
    arrival = _pipeline(sim, epoch_source="arrival", latency_s=0.030)
    fallback = run_eskf(sim.imu, none, measured, jitter)
    same = run_eskf(sim.imu, sim.rts, arrival, jitter)
    np.testing.assert_array_equal(fallback.attitude.roll_rad, same.attitude.roll_rad)
    np.testing.assert_array_equal(fallback.rts_columns["eskf_nis"],
                                  same.rts_columns["eskf_nis"])
    ignored = run_eskf(sim.imu, none, measured, EskfOptions(pole_reseed=False))  # all scored
    assert _poi_rmse_mm(fallback, sim, measured) < 0.8 * _poi_rmse_mm(ignored, sim, measured)
    # measured epochs: the jitter setting changes nothing
    exact = run_eskf(sim.imu, sim.rts, measured, jitter)
    plain = run_eskf(sim.imu, sim.rts, measured, EskfOptions())
    np.testing.assert_array_equal(exact.rts_columns["eskf_nis"], plain.rts_columns["eskf_nis"])
