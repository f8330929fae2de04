"""IMU sensor model (Murata SCH16T-K01-like): ideal outputs plus realistic errors.

Measured = C·ideal + bias + white noise per sensor, with ``C = I + diag(scale errors) +
misalignment`` (small off-diagonal, non-orthogonal) drawn once per run. The gyro bias is a
turn-on offset (constant; removed by the estimator's idle calibration) plus a first-order
Gauss–Markov bias instability; white noise has the datasheet density, per-sample
σ = density·√fs.

Wider error sources, all zero in the default :class:`ImuErrorModel` so that the default
streams stay bit-identical (tests pin them), switched on by :data:`SCH16T_DATASHEET` and
:data:`PESSIMISTIC` or any other model: per-axis 1-σ vectors, accelerometer bias instability,
gyro g-sensitivity (rate error proportional to the specific force), a temperature ramp during
the run driving linear bias drifts, and a rotation of the whole IMU against the configured
lever-arm axes (the board mounted a little crooked on the pole). They are drawn from their own
random stream (``extra_rng``), so switching them on never changes the legacy draws.
Not modelled: Earth rotation, quantisation.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from prism_ecu.fusion.samples import ImuSamples
from prism_ecu.sim.trajectory import (
    Trajectory,
    angular_rate_body,
    imu_acceleration_n,
    specific_force_body,
)

Array = NDArray[np.float64]
DEG = np.pi / 180.0
ALLAN_GM_PEAK = 0.6184
"""Peak Allan deviation of a first-order Gauss–Markov process, in units of its σ."""


@dataclass(frozen=True)
class ImuErrorModel:
    """1-σ magnitudes of the IMU errors (datasheet-like units, see each name)."""

    gyro_noise_density_dps_rthz: float = 0.0005
    gyro_bias_instability_dph: float = 0.3
    """Allan-deviation floor; the Gauss–Markov σ is this / 0.6184."""
    gyro_bias_correlation_s: float = 100.0
    gyro_turn_on_bias_dps: float = 0.05
    gyro_turn_on_bias_limit_dps: float = 0.15
    """Turn-on biases are clipped here: far below motion-detection thresholds."""
    gyro_scale_factor: float = 1e-3
    gyro_misalignment_deg: float = 0.05
    accel_noise_density_m_s2_rthz: float = 0.8e-3
    accel_bias_m_s2: float = 2e-3
    accel_scale_factor: float = 5e-4
    accel_misalignment_deg: float = 0.05
    # --- wider error sources (all off by default) -------------------------------------------
    gyro_noise_axis_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Per-axis factor on the gyro noise density (x, y, z)."""
    accel_noise_axis_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Per-axis factor on the accelerometer noise density (x, y, z)."""
    accel_bias_instability_m_s2: float = 0.0
    """Allan floor of a Gauss–Markov accelerometer bias (σ = this / 0.6184)."""
    accel_bias_correlation_s: float = 100.0
    gyro_g_sensitivity_dps_per_g: float = 0.0
    """1-σ of each element of the 3×3 matrix G: extra rate ``G·f/g`` (°/s per g)."""
    temperature_ramp_k: float = 0.0
    """Temperature rise over the run (K), as a board warming up: ``ΔT(t) = ramp·(1 − e^{−t/τ})``."""
    temperature_time_constant_s: float = 120.0
    gyro_bias_tempco_dps_per_k: float = 0.0
    """1-σ per axis of the gyro bias temperature coefficient (°/s per K)."""
    accel_bias_tempco_m_s2_per_k: float = 0.0
    """1-σ per axis of the accelerometer bias temperature coefficient (m/s² per K)."""
    mount_misalignment_deg: float = 0.0
    """1-σ per axis of the small rotation of the IMU frame against the lever-arm axes (°)."""
    mount_axis_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Factor on each drawn component (roll, pitch, yaw) of that rotation: ``(0, 1, 1)`` is an
    installation whose roll was levelled, every other draw unchanged."""


SCH16T_DATASHEET = ImuErrorModel(
    gyro_noise_density_dps_rthz=0.0005, gyro_bias_instability_dph=0.3,
    gyro_turn_on_bias_dps=0.05, gyro_scale_factor=1e-3, gyro_misalignment_deg=0.06,
    accel_noise_density_m_s2_rthz=0.8e-3, accel_bias_m_s2=2e-3, accel_scale_factor=5e-4,
    accel_misalignment_deg=0.06, gyro_noise_axis_scale=(1.0, 1.0, 1.2),
    accel_noise_axis_scale=(1.0, 1.0, 1.1), accel_bias_instability_m_s2=5e-5,
    gyro_g_sensitivity_dps_per_g=0.002, temperature_ramp_k=3.0,
    gyro_bias_tempco_dps_per_k=2e-4, accel_bias_tempco_m_s2_per_k=1e-4,
    mount_misalignment_deg=0.1)
"""Typical SCH16T-K01 class figures (Murata SCH16T data sheet, Doc. 11624: noise densities, bias
instability, sensitivity and cross-axis errors); g-sensitivity, temperature coefficients, the
warm-up ramp and the mounting error are assumptions of the same order, not data-sheet values."""

PESSIMISTIC = ImuErrorModel(
    gyro_noise_density_dps_rthz=0.0008, gyro_bias_instability_dph=1.5,
    gyro_bias_correlation_s=60.0, gyro_turn_on_bias_dps=0.1, gyro_scale_factor=3e-3,
    gyro_misalignment_deg=0.2, accel_noise_density_m_s2_rthz=1.2e-3, accel_bias_m_s2=8e-3,
    accel_scale_factor=2e-3, accel_misalignment_deg=0.2, gyro_noise_axis_scale=(1.0, 1.2, 1.4),
    accel_noise_axis_scale=(1.0, 1.1, 1.25), accel_bias_instability_m_s2=3e-4,
    accel_bias_correlation_s=60.0, gyro_g_sensitivity_dps_per_g=0.01, temperature_ramp_k=10.0,
    temperature_time_constant_s=60.0, gyro_bias_tempco_dps_per_k=1e-3,
    accel_bias_tempco_m_s2_per_k=5e-4, mount_misalignment_deg=0.5)
"""A pessimistic unit: 1.5–5 × the typical figures (noise densities 1.5–1.6 ×: at 2.5 × the
accelerometer noise alone trips the idle calibration's 0.1 m/s² motion test every few
seconds, so the calibration never completes and nothing is ever valid)."""


@dataclass(frozen=True)
class ImuErrors:
    """One realisation of the IMU errors, kept so tests and analyses can see the truth."""

    gyro_turn_on_bias_rad_s: Array
    """(3,) constant gyro offset."""
    gyro_bias_drift_rad_s: Array
    """(n, 3) Gauss–Markov bias instability at each sample."""
    gyro_matrix: Array
    """(3, 3) ``I + scale + misalignment`` applied to the true rate."""
    gyro_noise_sigma_rad_s: float
    accel_bias_m_s2: Array
    accel_matrix: Array
    accel_noise_sigma_m_s2: float
    gyro_noise_axis_scale: Array = field(default_factory=lambda: np.ones(3))
    accel_noise_axis_scale: Array = field(default_factory=lambda: np.ones(3))
    accel_bias_drift_m_s2: Array | None = None
    """(n, 3) Gauss–Markov accelerometer bias instability plus temperature drift (or None)."""
    gyro_g_matrix_rad_s_per_m_s2: Array | None = None
    """(3, 3) gyro g-sensitivity ``G``: extra rate ``G·f`` (or None)."""
    gyro_temperature_drift_rad_s: Array | None = None
    """(n, 3) gyro bias change with the temperature ramp (or None)."""
    R_mount: Array | None = None
    """(3, 3) rotation of the true IMU frame against the configured one: measured vectors are
    ``R_mountᵀ·v`` of the configured-frame truth (or None for none)."""


def ideal_imu(traj: Trajectory, t_s: Array, lever_arm_imu_to_poi_m: Array,
              g_m_s2: float) -> ImuSamples:
    """Exact gyro ``ω_B`` and specific force ``f_B = Rᵀ(a − g)`` at the IMU point at ``t_s``."""
    omega = angular_rate_body(traj, t_s)
    R, _ = traj.pose(t_s)
    f = specific_force_body(R, imu_acceleration_n(traj, t_s, lever_arm_imu_to_poi_m), g_m_s2)
    return ImuSamples(t_s=np.asarray(t_s, dtype=float), gyro_rad_s=omega, accel_m_s2=f)


def _matrix(rng: np.random.Generator, scale_sigma: float, misalign_rad: float) -> Array:
    M = rng.normal(0.0, misalign_rad, size=(3, 3))
    np.fill_diagonal(M, rng.normal(0.0, scale_sigma, size=3))
    return np.eye(3) + M


def _gauss_markov(rng: np.random.Generator, sigma: float, corr_s: float, n: int,
                  rate_hz: float) -> Array:
    """(n, 3) stationary first-order Gauss–Markov sequence of standard deviation ``sigma``."""
    phi = np.exp(-1.0 / (rate_hz * corr_s))
    drive = rng.normal(0.0, sigma * np.sqrt(1.0 - phi * phi), size=(n, 3))
    out = np.empty((n, 3))
    out[0] = rng.normal(0.0, sigma, size=3)
    for k in range(1, n):
        out[k] = phi * out[k - 1] + drive[k]
    return out


def _rot_small(rotvec_rad: Array) -> Array:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    th = float(np.linalg.norm(rotvec_rad))
    K = np.array([[0.0, -rotvec_rad[2], rotvec_rad[1]], [rotvec_rad[2], 0.0, -rotvec_rad[0]],
                  [-rotvec_rad[1], rotvec_rad[0], 0.0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / th**2 * (K @ K)


def draw_imu_errors(rng: np.random.Generator, model: ImuErrorModel, n: int,
                    rate_hz: float, extra_rng: np.random.Generator | None = None) -> ImuErrors:
    """Draw a realisation of ``model`` for ``n`` samples at ``rate_hz``.

    The legacy error sources come from ``rng`` in their historical order; the wider ones (see
    the module docstring) from ``extra_rng`` (a fresh stream is derived if it is None and any
    of them is on), so default models reproduce the old streams bit for bit.
    """
    base = _draw_legacy(rng, model, n, rate_hz)
    wide = (model.accel_bias_instability_m_s2 > 0.0 or model.gyro_g_sensitivity_dps_per_g > 0.0
            or model.temperature_ramp_k != 0.0 or model.mount_misalignment_deg > 0.0)
    gyro_axis = np.asarray(model.gyro_noise_axis_scale, dtype=float)
    accel_axis = np.asarray(model.accel_noise_axis_scale, dtype=float)
    if not wide:
        return replace(base, gyro_noise_axis_scale=gyro_axis, accel_noise_axis_scale=accel_axis)
    x = extra_rng if extra_rng is not None else np.random.default_rng(rng.integers(2**63))
    t = np.arange(n) / rate_hz
    dT = model.temperature_ramp_k * (1.0 - np.exp(-t / model.temperature_time_constant_s))
    g_tc = x.normal(0.0, model.gyro_bias_tempco_dps_per_k * DEG, size=3)
    a_tc = x.normal(0.0, model.accel_bias_tempco_m_s2_per_k, size=3)
    acc_drift = dT[:, None] * a_tc
    if model.accel_bias_instability_m_s2 > 0.0:
        acc_drift = acc_drift + _gauss_markov(
            x, model.accel_bias_instability_m_s2 / ALLAN_GM_PEAK,
            model.accel_bias_correlation_s, n, rate_hz)
    G = x.normal(0.0, model.gyro_g_sensitivity_dps_per_g * DEG / 9.80665, size=(3, 3))
    R_mount = _rot_small(x.normal(0.0, model.mount_misalignment_deg * DEG, size=3)
                         * np.asarray(model.mount_axis_scale, dtype=float))
    return replace(base, gyro_noise_axis_scale=gyro_axis, accel_noise_axis_scale=accel_axis,
                   accel_bias_drift_m_s2=acc_drift,
                   gyro_g_matrix_rad_s_per_m_s2=G,
                   gyro_temperature_drift_rad_s=dT[:, None] * g_tc, R_mount=R_mount)


def _draw_legacy(rng: np.random.Generator, model: ImuErrorModel, n: int,
                 rate_hz: float) -> ImuErrors:
    """The historical error draws (order and values unchanged)."""
    lim = model.gyro_turn_on_bias_limit_dps * DEG
    b_on = np.clip(rng.normal(0.0, model.gyro_turn_on_bias_dps * DEG, size=3), -lim, lim)
    sigma_gm = model.gyro_bias_instability_dph * DEG / 3600.0 / ALLAN_GM_PEAK
    phi = np.exp(-1.0 / (rate_hz * model.gyro_bias_correlation_s))
    drive = rng.normal(0.0, sigma_gm * np.sqrt(1.0 - phi * phi), size=(n, 3))
    drift = np.empty((n, 3))
    drift[0] = rng.normal(0.0, sigma_gm, size=3)  # stationary from the start
    for k in range(1, n):  # first-order Gauss–Markov
        drift[k] = phi * drift[k - 1] + drive[k]
    gyro_C = _matrix(rng, model.gyro_scale_factor, model.gyro_misalignment_deg * DEG)
    accel_b = rng.normal(0.0, model.accel_bias_m_s2, size=3)
    accel_C = _matrix(rng, model.accel_scale_factor, model.accel_misalignment_deg * DEG)
    sqrt_fs = np.sqrt(rate_hz)
    return ImuErrors(b_on, drift, gyro_C, model.gyro_noise_density_dps_rthz * DEG * sqrt_fs,
                     accel_b, accel_C, model.accel_noise_density_m_s2_rthz * sqrt_fs)


def corrupt_imu(ideal: ImuSamples, errors: ImuErrors, rng: np.random.Generator) -> ImuSamples:
    """Apply ``errors`` and fresh white noise to ideal samples."""
    n = len(ideal)
    omega, f = ideal.gyro_rad_s, ideal.accel_m_s2
    if errors.R_mount is not None:  # the sensor axes are rotated against the configured ones
        omega, f = omega @ errors.R_mount, f @ errors.R_mount
    gyro = (omega @ errors.gyro_matrix.T + errors.gyro_turn_on_bias_rad_s
            + errors.gyro_bias_drift_rad_s
            + rng.normal(0.0, errors.gyro_noise_sigma_rad_s, size=(n, 3))
            * errors.gyro_noise_axis_scale)
    accel = (f @ errors.accel_matrix.T + errors.accel_bias_m_s2
             + rng.normal(0.0, errors.accel_noise_sigma_m_s2, size=(n, 3))
             * errors.accel_noise_axis_scale)
    if errors.gyro_g_matrix_rad_s_per_m_s2 is not None:
        gyro = gyro + f @ errors.gyro_g_matrix_rad_s_per_m_s2.T
    if errors.gyro_temperature_drift_rad_s is not None:
        gyro = gyro + errors.gyro_temperature_drift_rad_s
    if errors.accel_bias_drift_m_s2 is not None:
        accel = accel + errors.accel_bias_drift_m_s2
    return ImuSamples(t_s=ideal.t_s.copy(), gyro_rad_s=gyro, accel_m_s2=accel)
