"""The C core's ESKF (firmware/core sp_eskf) behind the interface of
:class:`prism_ecu.fusion.eskf.ErrorStateKalmanFilter` (the reference it is tested against), and
:func:`run_eskf_c`, the offline driver of :func:`prism_ecu.fusion.eskf.run.run_eskf` as one
batch call into C (arrays in, arrays out, no Python call per sample)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.acf import (
    SAMPLE_NAN,
    SAMPLE_OK,
    SAMPLE_SATURATED,
    SAMPLE_TIME_BACKWARDS,
    SAMPLE_TIME_JUMP,
)
from prism_ecu.fusion.eskf.core import NX, ErrorLayout
from prism_ecu.fusion.eskf.heading_init import HeadingSolution
from prism_ecu.fusion.eskf.options import EskfOptions
from prism_ecu.fusion.eskf.run import EskfResult, feed_plan, result_series
from prism_ecu.fusion.helmert import Helmert
from prism_ecu.fusion.pipeline import PipelineOptions
from prism_ecu.fusion.samples import ImuSamples, RtsObservations
from prism_ecu.native import core

Array = NDArray[np.float64]

MODES = {"pole": 0, "vehicle": 1, "free": 2}
DIAG_NAMES = ("eskf_heading_sigma_rad", "eskf_tilt_sigma_rad", "eskf_poi_attitude_sigma_m",
              "eskf_time_offset_s", "eskf_time_offset_sigma_s", "eskf_gyro_bias_sigma_rad_s",
              "eskf_accel_bias_sigma_m_s2")
RTS_COLUMNS = ("eskf_accepted", "eskf_nis", "eskf_t_epoch", "eskf_time_offset_s",
               "eskf_time_offset_sigma_s", "eskf_epoch_roll", "eskf_epoch_pitch",
               "eskf_epoch_yaw", "eskf_poi_filter_x", "eskf_poi_filter_y", "eskf_poi_filter_z")
COUNTERS = ("rts_accepted", "rts_rejected_nis", "rts_too_old", "rts_for_heading", "rts_ignored",
            "imu_nonfinite", "imu_time_backwards", "imu_time_jump", "imu_saturated",
            "pole_reseeds")
C_ONLY_COUNTERS = ("history_overflow", "rts_overflow", "numeric_failures",
                   "calibration_restarts")


def settings_from_options(ffi: Any, lib: Any, o: EskfOptions) -> Any:
    """``sp_eskf_settings_t`` filled from :class:`EskfOptions` (every field, same names)."""
    s = ffi.new("sp_eskf_settings_t *")
    lib.sp_eskf_default_settings(s)
    s.mode = MODES[o.mode]
    s.gravity_m_s2 = o.gravity_m_s2
    for group, value in (("calibration", o.calibration), ("rts_noise", o.rts_noise),
                         ("process", o.process), ("constraints", o.constraints),
                         ("initial", o.initial), ("validity", o.validity),
                         ("heading_init", o.heading_init)):
        target = getattr(s, group)
        for f in dataclasses.fields(value):
            setattr(target, f.name, getattr(value, f.name))
    s.estimate_time_offset = int(o.estimate_time_offset)
    s.estimate_mount_misalignment = int(o.estimate_mount_misalignment)
    s.epoch_jitter_s = o.epoch_jitter_s
    s.history_s = o.history_s
    s.gate_nis = o.gate_nis
    s.max_consecutive_rejections = o.max_consecutive_rejections
    s.rejection_span_s = o.rejection_span_s
    s.pole_reseed = int(o.pole_reseed)
    s.pole_reseed_tolerance_m = o.pole_reseed_tolerance_m
    s.vehicle_mount_states = int(o.vehicle_mount_states)
    for i, angle in enumerate(o.vehicle_mount_rpy_rad):
        s.vehicle_mount_rpy_rad[i] = angle
    for i, angle in enumerate(o.vehicle_gyro_tilt_rad):
        s.vehicle_gyro_tilt_rad[i] = angle
    s.max_dt_s = o.limits.max_dt_s
    s.gyro_full_scale_rad_s = o.limits.gyro_full_scale_rad_s
    s.accel_full_scale_m_s2 = o.limits.accel_full_scale_m_s2
    return s


def _dbuf(ffi: Any, a: Array) -> Any:
    return ffi.cast("double *", ffi.from_buffer(a))


def _floats3(v: Any) -> list[float]:
    """Three floats from an array row or a sequence (``tolist`` is 4× cheaper than a loop)."""
    x = v.tolist() if isinstance(v, np.ndarray) else [float(e) for e in v]
    if len(x) != 3:
        raise ValueError(f"expected 3 values, got {len(x)}")
    return x


def _new_filter(lever_arm_imu_to_prism_m: Any, lever_arm_imu_to_poi_m: Any,
                options: EskfOptions) -> tuple[Any, Any, Any, Array, Array]:
    ffi, lib = core()
    L_prism = np.ascontiguousarray(np.asarray(lever_arm_imu_to_prism_m, float).reshape(3))
    L_poi = np.ascontiguousarray(np.asarray(lever_arm_imu_to_poi_m, float).reshape(3))
    f = ffi.new("sp_eskf_t *")
    st = lib.sp_eskf_init(f, settings_from_options(ffi, lib, options), _dbuf(ffi, L_prism),
                          _dbuf(ffi, L_poi))
    if st != lib.SP_OK:
        name = ffi.string(lib.sp_status_name(st)).decode()
        raise ValueError(f"sp_eskf_init refused the settings: {name}")
    return ffi, lib, f, L_prism, L_poi


class CErrorStateKalmanFilter:
    """The ESKF computed by the C core; same constructor, methods and edge rules as
    :class:`~prism_ecu.fusion.eskf.ErrorStateKalmanFilter`. ``on_final`` is not offered (the
    batch :func:`run_eskf_c` collects finalised samples inside C)."""

    def __init__(self, lever_arm_imu_to_prism_m: tuple[float, float, float] | Array,
                 lever_arm_imu_to_poi_m: tuple[float, float, float] | Array,
                 options: EskfOptions | None = None) -> None:
        """Lever arms in the body frame (m); see docs/frames.md."""
        self.options = options or EskfOptions()
        self._ffi, self._lib, self._f, self.L_prism, self.L_poi = _new_filter(
            lever_arm_imu_to_prism_m, lever_arm_imu_to_poi_m, self.options)
        self.layout = ErrorLayout(pole=self.options.mode == "pole",
                                  time_offset=self.options.estimate_time_offset,
                                  mount=(self.options.estimate_mount_misalignment
                                         and (self.options.mode == "pole"
                                              or (self.options.mode == "vehicle"
                                                  and self.options.vehicle_mount_states))))
        ffi, lib = self._ffi, self._lib
        self._g = ffi.new("double[3]")
        self._a = ffi.new("double[3]")
        self._v3 = ffi.new("double[3]")
        self._q = ffi.new("double[4]")
        self._hR = ffi.new("double[9]")
        self._ht = ffi.new("double[3]")
        self._diag = ffi.new("sp_eskf_diag_t *")
        self._helmert: Helmert | None = None
        self._update_imu = lib.sp_eskf_update_imu
        self._status = {lib.SP_OK: SAMPLE_OK, lib.SP_E_NAN: SAMPLE_NAN,
                        lib.SP_E_SATURATED: SAMPLE_SATURATED,
                        lib.SP_E_TIME_BACKWARDS: SAMPLE_TIME_BACKWARDS,
                        lib.SP_E_TIME_JUMP: SAMPLE_TIME_JUMP}
        self.last_status = SAMPLE_OK
        self.last_rts_status = "SP_OK"

    @property
    def initialised(self) -> bool:
        """True once the heading is found and the filter runs (the output may not be valid)."""
        return bool(self._lib.sp_eskf_initialised(self._f))

    @property
    def ready(self) -> bool:
        """True once heading, biases and the attitude part of the POI σ have converged."""
        return bool(self._lib.sp_eskf_ready(self._f))

    def update(self, t_s: float, gyro_rad_s: Array, accel_m_s2: Array) -> None:
        """Consume one IMU sample (body frame, rad/s and m/s²) taken at ``t_s``."""
        g, a = self._g, self._a
        g[0], g[1], g[2] = _floats3(gyro_rad_s)
        a[0], a[1], a[2] = _floats3(accel_m_s2)
        st = self._update_imu(self._f, float(t_s), g, a)
        self.last_status = self._status.get(st, SAMPLE_OK)

    def attitude_rad(self) -> tuple[float, float, float]:
        """Current ``(roll, pitch, yaw)`` in rad (ZYX, B→N); NaN before initialisation."""
        self._lib.sp_eskf_attitude_rad(self._f, self._v3)
        return float(self._v3[0]), float(self._v3[1]), float(self._v3[2])

    def reset_yaw(self, yaw_rad: float = 0.0) -> None:
        """Operator override: heading set to ``yaw_rad`` (tilt kept), history dropped."""
        self._lib.sp_eskf_reset_yaw(self._f, float(yaw_rad))

    def update_heading(self, yaw_rad: float, sigma_rad: float) -> bool:
        """A heading observation with its 1-σ: a prior before the filter runs, a Kalman update
        while it runs (``ErrorStateKalmanFilter.update_heading``); False: nothing changed."""
        return bool(self._lib.sp_eskf_update_heading(self._f, float(yaw_rad), float(sigma_rad))
                    == self._lib.SP_OK)

    def restart(self, lever_arm_imu_to_prism_m: Array, lever_arm_imu_to_poi_m: Array) -> None:
        """Configuration change: heading searched again with the new lever arms (see the
        reference's ``restart``)."""
        L_prism = np.asarray(lever_arm_imu_to_prism_m, float).reshape(3)
        L_poi = np.asarray(lever_arm_imu_to_poi_m, float).reshape(3)
        a = self._ffi.new("double[3]", [float(v) for v in L_prism])
        b = self._ffi.new("double[3]", [float(v) for v in L_poi])
        if self._lib.sp_eskf_restart(self._f, a, b) != self._lib.SP_OK:
            raise ValueError("restart: lever arms must be finite")
        self.L_prism, self.L_poi = L_prism, L_poi

    def diagnostics(self) -> dict[str, float]:
        """σ's, time offset and validity at the newest sample (empty before the start)."""
        if self._lib.sp_eskf_diagnostics(self._f, self._diag) != self._lib.SP_OK:
            return {}
        d = self._diag
        out = {name: float(getattr(d, name[len("eskf_"):])) for name in DIAG_NAMES}
        out["eskf_valid"] = float(d.valid)
        return out

    def update_rts(self, t_epoch_s: float, t_arrival_s: float, D_m: float, Hz_rad: float,
                   V_rad: float, helmert: Helmert, *, epoch_from_arrival: bool = False) -> bool:
        """Feed one RTS observation when it arrives; returns True if it was used."""
        ffi, lib = self._ffi, self._lib
        if helmert is not self._helmert:
            for i, v in enumerate(np.asarray(helmert.R, float).reshape(9)):
                self._hR[i] = float(v)
            for i, v in enumerate(np.asarray(helmert.t_m, float)):
                self._ht[i] = float(v)
            self._helmert = helmert
        st = lib.sp_eskf_update_rts(self._f, float(t_epoch_s), float(t_arrival_s), float(D_m),
                                    float(Hz_rad), float(V_rad), float(helmert.scale),
                                    self._hR, self._ht, int(bool(epoch_from_arrival)))
        self.last_rts_status = ffi.string(lib.sp_status_name(st)).decode()
        return bool(st == lib.SP_OK)

    def attitude_at(self, t_s: float) -> Array | None:
        """Quaternion B→N at ``t_s`` from the history; None outside it."""
        if self._lib.sp_eskf_attitude_at(self._f, float(t_s), self._q) != self._lib.SP_OK:
            return None
        return np.array([self._q[0], self._q[1], self._q[2], self._q[3]])

    @property
    def time_offset_s(self) -> float:
        """Estimated RTS time offset τ (s): true epoch = given epoch + τ (0 before the start)."""
        return float(self._lib.sp_eskf_time_offset_s(self._f))

    @property
    def time_offset_sigma_s(self) -> float:
        """1-σ of τ (s); NaN before the start or when τ is not estimated."""
        return float(self._lib.sp_eskf_time_offset_sigma_s(self._f))

    def poi_n_m(self) -> Array | None:
        """The filter's own POI ``p + R·L_poi`` at the newest sample (None before start)."""
        if self._lib.sp_eskf_poi_n_m(self._f, self._v3) != self._lib.SP_OK:
            return None
        return np.array([self._v3[0], self._v3[1], self._v3[2]])

    def state(self) -> tuple[Array, Array] | None:
        """Copies of the newest nominal state (NX) and the error covariance P (n × n)."""
        n = self.layout.n
        x = np.empty(NX)
        P = np.empty((n, n))
        if self._lib.sp_eskf_state(self._f, _dbuf(self._ffi, x),
                                   _dbuf(self._ffi, P)) != self._lib.SP_OK:
            return None
        return x, P

    @property
    def heading(self) -> HeadingSolution | None:
        """The closed-form initial heading the filter started with (None before)."""
        f = self._f
        if not f.has_heading:
            return None
        h = f.heading
        return HeadingSolution(float(h.psi_rad), float(h.sigma_rad),
                               np.array([h.offset_n_m[i] for i in range(3)]),
                               int(h.n_epochs), float(h.spread_m))

    @property
    def counters(self) -> dict[str, int]:
        """The reference's counters (same keys) from the C diagnostics."""
        c = self._f.counters
        return {k: int(getattr(c, k)) for k in COUNTERS}

    @property
    def c_counters(self) -> dict[str, int]:
        """Counters only the C core has (fixed buffers, numerics, calibration restarts)."""
        c = self._f.counters
        return {k: int(getattr(c, k)) for k in C_ONLY_COUNTERS}

    @property
    def calibrated(self) -> bool:
        """True once the gyro bias calibration is done."""
        return bool(self._f.calibrated)

    def flush(self) -> None:
        """Nothing to hand out per call (finalised samples only go to a batch sink)."""


def run_eskf_c(imu: ImuSamples, rts: RtsObservations, pipeline: PipelineOptions,
               options: EskfOptions | None = None) -> EskfResult:
    """:func:`~prism_ecu.fusion.eskf.run.run_eskf` computed by the C core in one call."""
    opts = options or EskfOptions()
    ffi, lib, f, _, _ = _new_filter(pipeline.lever_arm_imu_to_prism_m,
                                        pipeline.lever_arm_imu_to_poi_m, opts)
    n, m = len(imu), len(rts)
    t_epoch, t_arr, from_arrival, feed_after, order = feed_plan(imu, rts, pipeline)

    def col(a: Any) -> Array:
        return np.ascontiguousarray(np.asarray(a, float))

    t_s, gyro, accel = col(imu.t_s), col(imu.gyro_rad_s), col(imu.accel_m_s2)
    r_ep, r_arr = col(t_epoch[order]), col(t_arr[order])
    r_D, r_Hz, r_V = col(rts.D_m[order]), col(rts.Hz_rad[order]), col(rts.V_rad[order])
    r_feed = np.ascontiguousarray(feed_after[order].astype(np.int64))
    r_from_arrival = np.ascontiguousarray(from_arrival[order].astype(np.int32))
    helmert = pipeline.helmert
    hR, ht = col(helmert.R).reshape(9).copy(), col(helmert.t_m).copy()

    quat = np.full((n, 4), np.nan)
    diag = np.full((n, len(DIAG_NAMES)), np.nan)
    poi_rows = np.full((n, 3), np.nan)
    valid_u8 = np.zeros(n, np.uint8)
    rts_cols = np.full((m, len(RTS_COLUMNS)), np.nan)
    sink = ffi.new("sp_eskf_sink_t *")
    sink.n_samples = n
    sink.quat, sink.diag, sink.poi = _dbuf(ffi, quat), _dbuf(ffi, diag), _dbuf(ffi, poi_rows)
    sink.valid = ffi.cast("uint8_t *", ffi.from_buffer(valid_u8))
    sink.n_rts = m
    sink.rts_cols = _dbuf(ffi, rts_cols)
    st = lib.sp_eskf_run(f, n, _dbuf(ffi, t_s), _dbuf(ffi, gyro), _dbuf(ffi, accel), m,
                         _dbuf(ffi, r_ep), _dbuf(ffi, r_arr), _dbuf(ffi, r_D), _dbuf(ffi, r_Hz),
                         _dbuf(ffi, r_V), ffi.cast("int64_t *", ffi.from_buffer(r_feed)),
                         ffi.cast("int32_t *", ffi.from_buffer(r_from_arrival)),
                         float(helmert.scale), _dbuf(ffi, hR), _dbuf(ffi, ht), sink)
    if st != lib.SP_OK:
        raise ValueError("sp_eskf_run refused its input")

    extras = {name: diag[:, i].copy() for i, name in enumerate(DIAG_NAMES)}
    for i, axis in enumerate("xyz"):
        extras[f"eskf_poi_{axis}"] = poi_rows[:, i]
    valid = valid_u8.astype(bool)
    rc = {name: rts_cols[:, i].copy() for i, name in enumerate(RTS_COLUMNS)}

    attitude, corrected = result_series(imu, rts, t_epoch, quat, valid, extras, rc)
    heading = None
    if f.has_heading:
        h = f.heading
        heading = HeadingSolution(float(h.psi_rad), float(h.sigma_rad),
                                  np.array([h.offset_n_m[i] for i in range(3)]),
                                  int(h.n_epochs), float(h.spread_m))
    counters = {k: int(getattr(f.counters, k)) for k in COUNTERS}
    return EskfResult(attitude, corrected, rc, heading, counters)


__all__ = ["CErrorStateKalmanFilter", "run_eskf_c", "settings_from_options"]
