"""Settings of the error-state Kalman filter ``eskf``: mode, noise models, constraints, initial
uncertainty and the validity thresholds. Defaults and the reasons for them: docs/eskf.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.acf import STANDARD_GRAVITY_M_S2, BiasCalibrationParams, ImuInputLimits
from prism_ecu.fusion.choices import EskfMode
from prism_ecu.fusion.eskf.core import ErrorLayout, ProcessNoise
from prism_ecu.fusion.eskf.heading_init import HeadingInitOptions

Mode = EskfMode
MODES: tuple[str, ...] = ("pole", "vehicle", "free")
ARCSEC_RAD = math.pi / (180.0 * 3600.0)
VEHICLE_MOUNT_LIMIT_RAD = math.radians(5.0)
"""Largest configured mount angle: beyond it the small-angle mount model does not hold."""
Array = NDArray[np.float64]


@dataclass(frozen=True)
class RtsNoiseModel:
    """RTS datasheet accuracy: σ_D = a + b·D along the line of sight, σ_angle on Hz and on V."""

    distance_sigma_m: float = 1e-3
    distance_sigma_ppm: float = 1.5
    angle_sigma_rad: float = ARCSEC_RAD

    def distance_sigma(self, D_m: float) -> float:
        """σ_D (m) at slant distance ``D_m``."""
        return self.distance_sigma_m + 1e-6 * self.distance_sigma_ppm * D_m


@dataclass(frozen=True)
class ConstraintNoise:
    """Pseudo-measurement σ of the scenario constraints and how often they are applied.

    pole: tip position (m) and tip velocity (m/s), both zero; vehicle: sideways and vertical
    body velocity of the rear axle (m/s). Applied every ``interval_samples`` IMU samples.
    """

    pole_position_m: float = 5e-4
    pole_velocity_m_s: float = 5e-3
    vehicle_lateral_m_s: float = 0.02
    vehicle_vertical_m_s: float = 0.3
    interval_samples: int = 5


@dataclass(frozen=True)
class InitialUncertainty:
    """1-σ of the error state when the filter starts (after the heading is found)."""

    tilt_rad: float = 2e-3
    heading_factor: float = 2.0
    """The closed-form heading σ is inflated by this factor …"""
    heading_floor_rad: float = math.radians(0.5)
    """… and never taken below this."""
    position_m: float = 0.02
    velocity_m_s: float = 0.05
    gyro_bias_rad_s: float = 1e-5
    accel_bias_m_s2: float = 0.03
    poi_m: float = 0.005
    time_offset_s: float = 0.05
    mount_rad: float = math.radians(0.25)
    """IMU mounting misalignment against the lever-arm axes, per axis: 0.5° (the pessimistic
    unit) was as good on the tuning set (pole median 1.00 vs 1.01, max 2.02 vs 2.08 × floor)
    but delays the first valid output more (a 36 s pole run: 28.7 s vs 23.1 s, 19.9 s
    without the states). In vehicle mode (``vehicle_mount_states``) this is the prior of the
    mount's pitch and yaw."""
    vehicle_mount_roll_rad: float = math.radians(0.01)
    """Vehicle mode: prior σ of the mount's roll about the forward axis, which nothing on the
    vehicle observes (docs/eskf.md, Accuracy): it is held at the configured value (a levelled
    installation), this σ only keeps the state well conditioned."""

    def variances(self, layout: ErrorLayout, heading_sigma_rad: float) -> Array:
        """Diagonal of the initial error covariance for ``layout``; the heading σ is the
        closed-form one, inflated and floored."""
        d = np.empty(layout.n)
        d[0:2] = self.tilt_rad ** 2
        d[2] = max(self.heading_factor * heading_sigma_rad, self.heading_floor_rad) ** 2
        d[3:6] = self.position_m ** 2
        d[6:9] = self.velocity_m_s ** 2
        d[9:12] = self.gyro_bias_rad_s ** 2
        d[12:15] = self.accel_bias_m_s2 ** 2
        if layout.pole:
            d[layout.c] = self.poi_m ** 2
        if layout.time_offset:
            d[layout.tau] = self.time_offset_s ** 2
        if layout.mount:
            d[layout.mu] = self.mount_rad ** 2
            if not layout.pole:  # vehicle: the roll of the mount is not observable
                d[layout.mu.start] = self.vehicle_mount_roll_rad ** 2
        return d


@dataclass(frozen=True)
class ValidityThresholds:
    """The output is valid once every σ is below its limit and the filter has settled.

    ``poi_sigma_m`` bounds the 3-D POI uncertainty that the attitude uncertainty alone causes
    through the prism → POI lever arm (``√tr([R·L]× P_θθ [R·L]×ᵀ)``), so the tilt limit scales
    with the lever: 1 m rod or 3 m mast, same POI quality.
    """

    heading_sigma_rad: float = math.radians(0.5)
    poi_sigma_m: float = 3e-3
    gyro_bias_sigma_rad_s: float = 3e-5
    accel_bias_sigma_m_s2: float = 0.02
    settle_s: float = 2.0


@dataclass(frozen=True)
class EskfOptions:
    """Everything the ``eskf`` estimator needs besides geometry and data."""

    mode: Mode = "pole"
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    calibration: BiasCalibrationParams = field(default_factory=BiasCalibrationParams)
    rts_noise: RtsNoiseModel = field(default_factory=RtsNoiseModel)
    process: ProcessNoise = field(default_factory=ProcessNoise)
    constraints: ConstraintNoise = field(default_factory=ConstraintNoise)
    initial: InitialUncertainty = field(default_factory=InitialUncertainty)
    validity: ValidityThresholds = field(default_factory=ValidityThresholds)
    heading_init: HeadingInitOptions = field(default_factory=HeadingInitOptions)
    estimate_time_offset: bool = True
    estimate_mount_misalignment: bool = True
    """Pole mode: three states for the IMU mounted crooked against the configured lever-arm
    axes, observable there through the lever arms and the static tip (docs/eskf.md, States).
    Not used in the other modes: on the tractor the mount's roll is not separable from the
    vehicle's (same gravity, a short IMU→prism lever) and the tuning runs got worse."""
    vehicle_mount_states: bool = False
    """Vehicle mode: the mount's pitch and yaw as states (with ``estimate_mount_misalignment``),
    observable through the non-holonomic constraint (yaw on the straights, pitch in the turns,
    where the rear axle's sideways velocity depends on where the POI sits along the body); the
    roll is held (``InitialUncertainty.vehicle_mount_roll_rad``). Off by default: the POI σ then
    includes the mount's pitch, which three headland turns bring to ≈ 4–5 mm only, above the
    3 mm validity limit (docs/eskf.md, Accuracy)."""
    vehicle_mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Vehicle mode: a known IMU mount, the IMU axes' rotation against the configured vehicle
    axes as ZYX ``(roll, pitch, yaw)``: ``R_mount = Rz(yaw)·Ry(pitch)·Rx(roll)`` maps configured
    → IMU axes (``v_imu = R_mountᵀ·v_cfg``), the convention of the mount states (``R_mount =
    Exp(μ)``, μ ≈ (roll, pitch, yaw) for small angles). Every IMU sample is turned into the
    configured axes with it (``v_cfg = R_mount·v_imu``) before use, so it is the mount's mean:
    the mount states, when on, estimate what is left around it. Why: the mount's roll is not
    observable on a vehicle; an installation calibration gives it (docs/eskf.md)."""
    vehicle_gyro_tilt_rad: tuple[float, float] = (0.0, 0.0)
    """Vehicle mode: the gyro triad's own roll and pitch on top of ``vehicle_mount_rpy_rad``
    (``R_gyro = R_mount·Ry(pitch)·Rx(roll)``; the gyro samples are turned with ``R_gyro``, the
    accelerometer's with ``R_mount``): the two triads are not aligned with each other (their
    cross-axis terms), and in the headland turns a gyro z axis tilted against the vehicle's
    leaks the yaw rate into roll and pitch. The turn of the two-way calibration measures it."""
    epoch_jitter_s: float = 0.0
    """1-σ of each given epoch (e.g. latency jitter / √3 when epochs come from arrival times)."""
    history_s: float = 0.3
    """States kept for delayed RTS updates; older epochs are rejected. 0.3 s is 4× the
    largest simulated latency (60 ms + jitter) and fits the C core's ring on the M7."""
    gate_nis: float = 16.27
    """RTS innovations above this NIS (χ²₃ at 0.1 %) are rejected …"""
    max_consecutive_rejections: int = 5
    """… but never more than this many in a row (a filter that is off must be pulled back) …"""
    rejection_span_s: float = 2.0
    """… and only once that run of rejections spans this long (measurement time) without an
    RTS gap of more than half of it (after such a gap the span counts again): a wrong prism
    or a reflection tracked for a few seconds is not forced into the filter, nor one seen
    1 s before and 0.1 s after a dropout."""
    pole_reseed: bool = True
    """Pole mode: when the operator carries the pole to a new point, search the heading and
    tip again (``restart``) instead of pulling the old tip over (pulled, the fix stayed valid
    0.4–1.3 m off). The trigger is specific to a moved tip: the rejected RTS innovations agree
    on one displacement (within ``pole_reseed_tolerance_m``) of ≥ 3 tolerances for ≥ 3
    rejections over half of ``rejection_span_s`` while their RTS points moved (a wrong prism
    stands still), and no IMU gap since the last update within the gate (a gap converges back
    through forced updates). Rejections that large are not forced in while the tip may be
    carried (≤ 5 spans), and samples in a run of rejections are not valid. Measured
    (benchmarks/pole_reseed.py, docs/eskf.md Validity flag): walks of 1/3/5 m on five pole
    runs re-seed once, 0.93–1.44 mm RMS from 20 s after the move (off: 426–1263 mm), valid
    again 6.8–18 s after the walk began; on the tuning and held-out pole sets (no moves) it never
    fires and no run is worse by more than 0.005 mm; the earlier trigger (any 2 s run of
    rejections) fired on an ESKF without mount states and made 3 of 4 such runs worse
    (e.g. 5.5 → 10.2 mm); this one does not fire there (not forcing the large rejections
    and their invalid samples change those runs by −1.5 to +0.4 mm)."""
    pole_reseed_tolerance_m: float = 0.1
    """``pole_reseed``: rejected innovations within this of each other are one displacement."""
    limits: ImuInputLimits = field(default_factory=ImuInputLimits)
    """Bad IMU samples (NaN/inf, saturated, time not increasing) are refused and counted; a gap
    above ``max_dt_s`` is not integrated (see ``ErrorStateKalmanFilter.update``)."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.history_s <= 0.0 or self.constraints.interval_samples < 1:
            raise ValueError("history_s must be > 0 and interval_samples ≥ 1")
        if self.epoch_jitter_s < 0.0:
            raise ValueError("epoch_jitter_s must be ≥ 0")
        if not self.rejection_span_s >= 0.0:
            raise ValueError("rejection_span_s must be ≥ 0")
        if not (math.isfinite(self.pole_reseed_tolerance_m)
                and self.pole_reseed_tolerance_m > 0.0):
            raise ValueError("pole_reseed_tolerance_m must be > 0")
        rpy = self.vehicle_mount_rpy_rad
        if len(rpy) != 3 or not all(math.isfinite(c) and abs(c) <= VEHICLE_MOUNT_LIMIT_RAD
                                    for c in rpy):
            raise ValueError("vehicle_mount_rpy_rad must be three finite angles within ±5°, "
                             f"got {rpy!r}")
        tilt = self.vehicle_gyro_tilt_rad
        if len(tilt) != 2 or not all(math.isfinite(c) and abs(c) <= VEHICLE_MOUNT_LIMIT_RAD
                                     for c in tilt):
            raise ValueError("vehicle_gyro_tilt_rad must be two finite angles within ±5°, "
                             f"got {tilt!r}")
        if any(c != 0.0 for c in (*rpy, *tilt)) and self.mode != "vehicle":
            raise ValueError("vehicle_mount_rpy_rad / vehicle_gyro_tilt_rad are for mode "
                             f"'vehicle', got {self.mode!r}")
