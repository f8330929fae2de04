"""Offline driver of the ``eskf`` estimator: recorded IMU and RTS streams fed in arrival order
through the same :class:`~prism_ecu.fusion.eskf.ErrorStateKalmanFilter` the live ECU runs.

``run_eskf`` returns the attitude at every IMU sample (the final, delay-corrected estimate; valid
once converged) for the existing pipeline, the RTS observations with their epochs corrected by
the estimated time offset, and per-epoch diagnostics including the filter's own POI.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.attitude import AttitudeSeries
from prism_ecu.fusion.eskf.core import (
    BG_,
    P_,
    Q_,
    TAU_,
    V_,
    cross3,
    output_quat,
    quat_times_exp,
    rot_of_quat,
)
from prism_ecu.fusion.eskf.filter import ErrorStateKalmanFilter, Slot
from prism_ecu.fusion.eskf.heading_init import HeadingSolution
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.pipeline import PipelineOptions
from prism_ecu.fusion.rotation import R_from_quat, euler_zyx_from_R
from prism_ecu.fusion.samples import ImuSamples, RtsObservations
from prism_ecu.fusion.timealign import epochs_from_arrival, rts_epochs_s

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EskfResult:
    """What an offline ``eskf`` run gives the pipeline and the logs."""

    attitude: AttitudeSeries
    """At the IMU times; ``valid`` = converged; extras: σ's, time offset, the filter's POI."""
    rts: RtsObservations
    """The input with ``t_s`` = epoch + estimated time offset (NaN where not used)."""
    rts_columns: dict[str, Array]
    """Per RTS row: accepted, NIS, time offset and σ, attitude and filter POI at the epoch."""
    heading: HeadingSolution | None
    counters: dict[str, int]


def feed_plan(imu: ImuSamples, rts: RtsObservations, pipeline: PipelineOptions
              ) -> tuple[Array, Array, NDArray[np.bool_], NDArray[np.int64], NDArray[np.int64]]:
    """How a batch run feeds the RTS rows, as the live ECU sees them (shared by the Python and
    the C batch): per row its epoch, arrival, whether the epoch came from the arrival, and the
    IMU sample after which it is fed; ``order`` = the rows in feed order."""
    t_epoch = rts_epochs_s(rts.t_s, rts.t_arrival_s, pipeline.epoch_source, pipeline.latency_s)
    from_arrival = epochs_from_arrival(rts.t_s, pipeline.epoch_source)
    t_arr = t_epoch.copy() if rts.t_arrival_s is None else np.asarray(rts.t_arrival_s, float)
    t_arr = np.where(np.isfinite(t_arr), t_arr, t_epoch)
    feed_after = np.searchsorted(imu.t_s, np.where(np.isfinite(t_arr), t_arr, np.inf),
                                 side="right") - 1
    order = np.argsort(feed_after, kind="stable")
    return t_epoch, t_arr, from_arrival, feed_after.astype(np.int64), order.astype(np.int64)


def run_eskf(imu: ImuSamples, rts: RtsObservations, pipeline: PipelineOptions,
             options: EskfOptions | None = None) -> EskfResult:
    """Run the filter over recorded streams; geometry, Helmert and epochs from ``pipeline``.

    RTS rows are fed after the last IMU sample at or before their arrival time (their epoch
    when no arrival is recorded), exactly as the live ECU sees them.
    """
    opts = options or EskfOptions()
    f = ErrorStateKalmanFilter(pipeline.lever_arm_imu_to_prism_m,
                               pipeline.lever_arm_imu_to_poi_m, opts)
    n, m = len(imu), len(rts)
    t_epoch, t_arr, from_arrival, feed_after, order = feed_plan(imu, rts, pipeline)

    quat = np.full((n, 4), np.nan)
    diag_names = ("eskf_heading_sigma_rad", "eskf_tilt_sigma_rad", "eskf_poi_attitude_sigma_m",
                  "eskf_time_offset_s",
                  "eskf_time_offset_sigma_s", "eskf_gyro_bias_sigma_rad_s",
                  "eskf_accel_bias_sigma_m_s2")
    extras = {k: np.full(n, np.nan) for k in (*diag_names, "eskf_poi_x", "eskf_poi_y",
                                                 "eskf_poi_z")}
    poi_rows = np.full((n, 3), np.nan)
    valid = np.zeros(n, bool)
    rc = {k: np.full(m, np.nan) for k in (
        "eskf_accepted", "eskf_nis", "eskf_t_epoch", "eskf_time_offset_s",
        "eskf_time_offset_sigma_s", "eskf_epoch_roll", "eskf_epoch_pitch", "eskf_epoch_yaw",
        "eskf_poi_filter_x", "eskf_poi_filter_y", "eskf_poi_filter_z")}

    def on_final(s: Slot) -> None:
        k, x = s.k, s.x
        quat[k] = output_quat(x, f.layout)
        diag = f.slot_diagnostics(s)
        valid[k] = diag["eskf_valid"] > 0.5
        for name in diag_names:
            extras[name][k] = diag[name]
        L_poi = f.lever_imu(x, f.L_poi)  # in IMU axes
        poi_rows[k] = x[P_] + rot_of_quat(x[Q_]) @ L_poi
        tau = float(x[TAU_])
        for rec in s.rts:
            j = rec.index
            dt = rec.t_given_s + tau - s.t_s
            w = s.gyro - x[BG_]
            x_e = x.copy()
            x_e[Q_] = quat_times_exp(x[Q_], w * dt)
            R_e = rot_of_quat(x_e[Q_])
            poi_e = x[P_] + dt * x[V_] + R_e @ L_poi + dt * (R_e @ cross3(w, L_poi))
            e = euler_zyx_from_R(rot_of_quat(output_quat(x_e, f.layout)))
            for name, v in (("eskf_accepted", 1.0), ("eskf_nis", rec.nis),
                            ("eskf_t_epoch", rec.t_given_s + tau), ("eskf_time_offset_s", tau),
                            ("eskf_time_offset_sigma_s", diag["eskf_time_offset_sigma_s"]),
                            ("eskf_epoch_roll", e[0]), ("eskf_epoch_pitch", e[1]),
                            ("eskf_epoch_yaw", e[2]), ("eskf_poi_filter_x", poi_e[0]),
                            ("eskf_poi_filter_y", poi_e[1]), ("eskf_poi_filter_z", poi_e[2])):
                rc[name][j] = v

    f.on_final = on_final
    helmert = pipeline.helmert
    j = 0
    for i in range(n):
        f.update(float(imu.t_s[i]), imu.gyro_rad_s[i], imu.accel_m_s2[i])
        while j < m and feed_after[order[j]] <= i:
            r = int(order[j])
            f.update_rts(float(t_epoch[r]), float(t_arr[r]), float(rts.D_m[r]),
                         float(rts.Hz_rad[r]), float(rts.V_rad[r]), helmert,
                         epoch_from_arrival=bool(from_arrival[r]))
            j += 1
    f.flush()
    for i, axis in enumerate("xyz"):
        extras[f"eskf_poi_{axis}"] = poi_rows[:, i]

    attitude, corrected = result_series(imu, rts, t_epoch, quat, valid, extras, rc)
    return EskfResult(attitude, corrected, rc, f.heading, dict(f.counters))


def result_series(imu: ImuSamples, rts: RtsObservations, t_epoch: Array, quat: Array,
                  valid: Array, extras: dict[str, Array], rc: dict[str, Array]
                  ) -> tuple[AttitudeSeries, RtsObservations]:
    """The attitude series and the time-offset-corrected RTS epochs of a finished run (shared
    by both backends, so their results are assembled the same way); ``rc`` is normalised in
    place (``eskf_accepted`` as 0/1)."""
    n = len(imu)
    ok = np.isfinite(quat[:, 0])
    e = np.full((n, 3), np.nan)
    if np.any(ok):
        e[ok] = euler_zyx_from_R(R_from_quat(quat[ok]))
    attitude = AttitudeSeries(t_s=imu.t_s.astype(float), roll_rad=e[:, 0], pitch_rad=e[:, 1],
                              yaw_rad=e[:, 2], valid=valid & ok, extras=extras)
    rc["eskf_accepted"] = np.where(np.isfinite(rc["eskf_accepted"]), 1.0, 0.0)
    t_fix = rc["eskf_t_epoch"].copy()
    tau = extras["eskf_time_offset_s"]
    has = np.isfinite(tau)
    if np.any(has):
        tau_at = np.interp(t_epoch, imu.t_s[has], tau[has])
        t_fix = np.where(np.isfinite(t_fix), t_fix, t_epoch + tau_at)
    corrected = dataclasses.replace(rts, t_s=np.where(np.isfinite(t_fix), t_fix, t_epoch))
    return attitude, corrected
